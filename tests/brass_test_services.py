"""Services that the integration tests load into a running platform. Workers import this
module, so the platform fixture puts ``tests/`` on their PYTHONPATH."""

from __future__ import annotations

import os
import secrets
import time
from pathlib import Path

import numpy as np

from brass import (
    Bytes,
    Float,
    Int,
    Json,
    Matrix,
    PointCloud,
    Pose,
    Service,
    String,
    Vector,
    data_resource,
    input,
    output,
    startup,
)


class Echo(Service):
    """Returns what it is given."""

    version = "1.0.0"

    @input(PointCloud, "point_cloud")
    @input(String, "note")
    @output(PointCloud, "point_cloud")
    @output(String, "note")
    @output(Int, "points")
    def echo_cloud(self, point_cloud: PointCloud, note: str) -> tuple[PointCloud, str, int]:
        return point_cloud, note, len(point_cloud)

    @input(Json, "value")
    @output(Json, "value")
    @output(String, "worker_pid")
    def echo(self, value: object) -> tuple[object, str]:
        return value, str(os.getpid())

    @input(Pose[...], "poses")
    @input(Matrix, "matrix")
    @input(Vector, "vector")
    @input(Bytes, "blob")
    @input(Float, "scale")
    @output(Pose[...], "poses")
    @output(Matrix, "matrix")
    @output(Vector, "vector")
    @output(Bytes, "blob")
    def scale(self, poses: list[Pose], matrix: np.ndarray, vector: np.ndarray, blob: bytes,
              scale: float) -> tuple[list[Pose], np.ndarray, np.ndarray, bytes]:
        scaled = [Pose(p.position * scale, p.orientation, p.frame) for p in poses]
        return scaled, matrix * scale, vector * scale, blob[::-1]


class Failing(Service):
    version = "1.0.0"

    @input(String, "secret")
    @output(String, "never")
    def explode(self, secret: str) -> str:
        raise RuntimeError(f"internal detail {secret}")

    @output(Int, "count")
    def wrong_output(self) -> str:
        return "not an int"  # type: ignore[return-value]


class Stateful(Service):
    version = "1.0.0"

    @startup
    def prepare(self) -> None:
        self.calls = 0
        self.instance_id = secrets.token_hex(4)

    @output(Int, "calls")
    def count(self) -> int:
        self.calls += 1  # rebinding an attribute: forbidden
        return self.calls

    @output(String, "instance")
    def instance(self) -> str:
        return self.instance_id


class Slow(Service):
    """Sleeps in steps, reporting progress; writes its pid where the test can find it."""

    version = "1.0.0"

    @input(Float, "seconds")
    @input(String, "pid_file")
    @output(String, "worker_pid")
    def sleep(self, seconds: float, pid_file: str) -> str:
        if pid_file:
            Path(pid_file).write_text(str(os.getpid()))
        steps = max(1, int(seconds / 0.05))
        for step in range(steps):
            time.sleep(seconds / steps)
            self.progress((step + 1) / steps, f"step {step + 1}/{steps}")
        return str(os.getpid())


@data_resource("models", type="binary")
class StartupCounter(Service):
    """Startup runs once per worker and read-only mapping: each instance reports its id."""

    version = "1.0.0"

    @startup
    def load(self) -> None:
        self.instance_id = secrets.token_hex(4)
        self.labels = self.data_resources["models"].listdir("/objects")

    @output(String, "instance")
    @output(String[...], "labels")
    def describe(self) -> tuple[str, list[str]]:
        return self.instance_id, self.labels

    @input(String, "path")
    @output(String, "text")
    def read(self, path: str) -> str:
        with self.data_resources["models"].open(path, "r") as f:
            return f.read()


@data_resource("log", type="binary", writable=True)
class Recorder(Service):
    """Appends one line per call to a writable dataset: side effects happen once per call."""

    version = "1.0.0"

    @input(String, "record")
    @input(Float, "delay")
    @input(String, "pid_file")
    @output(Int, "lines_seen")
    def append(self, record: str, delay: float, pid_file: str) -> int:
        if pid_file:
            Path(pid_file).write_text(str(os.getpid()))
        time.sleep(delay)
        resource = self.data_resources["log"]
        seen = 0
        if resource.exists("records.txt"):
            with resource.open("records.txt", "r") as f:
                seen = len(f.read().splitlines())
        with resource.open("records.txt", "a") as f:
            f.write(record + "\n")
        return seen

    @input(String, "record")
    @input(String, "gate")
    @input(String, "pid_file")
    @output(Int, "lines_seen")
    def append_when_opened(self, record: str, gate: str, pid_file: str) -> int:
        """``append``, once the file ``gate`` exists: a test decides when the record goes
        in, so it can stop the worker at a chosen point after that."""
        Path(pid_file).write_text(str(os.getpid()))
        deadline = time.monotonic() + 60
        while not Path(gate).exists():
            if time.monotonic() > deadline:
                raise TimeoutError(f"the gate {gate} was not opened within 60 s")
            time.sleep(0.02)
        return self.append(record, 0.0, "")

    @input(String, "text")
    @output(Int, "size")
    def overwrite(self, text: str) -> int:
        with self.data_resources["log"].open("summary.txt", "w") as f:
            f.write(text)
        return len(text)

    @input(Int, "steps")
    @output(Int, "version")
    def checkpointed_then_fail(self, steps: int) -> int:
        resource = self.data_resources["log"]
        for step in range(steps):
            with resource.open("records.txt", "a") as f:
                f.write(f"step {step}\n")
            resource.checkpoint()
        raise RuntimeError("failing after checkpoints")

    @output(Int, "size")
    def fail_after_write(self) -> int:
        with self.data_resources["log"].open("records.txt", "a") as f:
            f.write("must not be committed\n")
        raise RuntimeError("failing after a write")


class Relay(Service):
    """Calls other services from inside its methods (service-to-service calls)."""

    version = "1.0.0"

    @input(PointCloud, "point_cloud")
    @output(Int, "removed")
    @output(String, "caller")
    def crop_remotely(self, point_cloud: PointCloud) -> tuple[int, str]:
        _, removed = self.call("brass/pointcloud_filter@1", "crop", point_cloud,
                               [-1, -1, -1], [1, 1, 1], False)
        return removed, self.caller

    @output(String, "caller")
    def whoami(self) -> str:
        return self.caller

    @output(String, "never")
    def loop(self) -> str:
        return str(self.call("test/relay", "loop"))

    @output(String, "caller")
    def ask_whoami(self) -> str:
        return str(self.call("test/whoami", "whoami"))
