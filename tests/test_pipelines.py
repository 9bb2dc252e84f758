"""Pipelines run server-side, and services call services."""

from __future__ import annotations

import numpy as np
import pytest
from brass_test_services import Failing, Relay, Slow

import brass
from brass import Pipeline, PointCloud, String


@pytest.fixture(scope="module")
def services(platform):
    from example_service import InstanceRecognition

    platform.load(Slow, "test/slow_steps", replicas=2)
    platform.load(Failing, "test/failing_steps")
    platform.load(InstanceRecognition, "test/recognition", version="1.0.0")
    return platform


def mug_dataset(platform):
    import io
    import tarfile

    rng = np.random.default_rng(5)
    mug = rng.uniform([0, 0, 1], [0.05, 0.05, 1.05], size=(40, 3)).astype(np.float32)
    data = io.BytesIO()
    np.save(data, mug)
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as archive:
        info = tarfile.TarInfo("objects/mug.npy")
        info.size = len(data.getvalue())
        archive.addfile(info, io.BytesIO(data.getvalue()))
    with platform.http() as http:
        version = http.put("/v1/datasets/test/mugs", content=buffer.getvalue()).json()["version"]
    return mug, f"test/mugs@{version}"


def filter_then_detect(version="1.0.0") -> brass.PipelineSpec:
    p = Pipeline("test/filter_then_detect", version)
    cloud = p.input("point_cloud", PointCloud)
    kept = p.step("filter", "brass/pointcloud_filter@1.0", "crop", point_cloud=cloud,
                  box_min=p.const([-2, -2, 0.5]), box_max=p.const([2, 2, 2]),
                  organized=p.const(True))
    found = p.step("detect", "test/recognition@1", "detect_objects",
                   point_cloud=kept["point_cloud"])
    p.output("poses", found["poses"])
    p.output("labels", found["labels"])
    return p.spec()


def test_two_step_pipeline_is_called_like_a_service(services):
    mug, kitchen = mug_dataset(services)
    with services.client() as client:
        loaded = client.load_pipeline(filter_then_detect())
    assert loaded["steps"] == {"filter": "brass/pointcloud_filter@1.0.0",
                               "detect": "test/recognition@1.0.0"}
    rng = np.random.default_rng(1)
    clutter = rng.uniform(-1, 1, size=(480 * 640 - 40, 3)).astype(np.float32)
    clutter[:, 2] = 0.2  # below the crop box: the filter removes it
    xyz = np.vstack([mug, clutter]).reshape(480, 640, 3)
    pipeline = services.connect("brass://test/filter_then_detect",
                                data_mapping={"candidate_objects": kitchen})
    result = pipeline.run.call(PointCloud(xyz=xyz, frame="camera"))
    assert result.outputs["labels"] == ["mug"]
    assert np.allclose(result.outputs["poses"][0].position, mug.mean(axis=0), atol=1e-5)
    assert set(result.meta["steps"]) == {"filter", "detect"}


def test_intermediate_cloud_moves_worker_to_worker(services):
    mug, kitchen = mug_dataset(services)
    with services.client() as client:
        client.load_pipeline(filter_then_detect("1.0.1"))
    xyz = np.vstack([mug, np.zeros((480 * 640 - 40, 3), np.float32)]).reshape(480, 640, 3)
    pipeline = services.connect("brass://test/filter_then_detect@1.0.1",
                                data_mapping={"candidate_objects": kitchen})
    with services.redis_commands() as commands:
        assert pipeline.run(PointCloud(xyz=xyz))[1] == ["mug"]
    detect = [c for c in commands if c.startswith("XADD brass:stream:test/recognition")]
    assert detect and "$ref" in detect[-1] and len(detect[-1]) < 3000


def test_independent_steps_run_in_parallel(services):
    p = Pipeline("test/parallel", "1.0.0")
    seconds = p.input("seconds", brass.Float)
    none = p.const("")
    a = p.step("a", "test/slow_steps", "sleep", seconds=seconds, pid_file=none)
    b = p.step("b", "test/slow_steps", "sleep", seconds=seconds, pid_file=none)
    p.output("a", a["worker_pid"])
    p.output("b", b["worker_pid"])
    with services.client() as client:
        client.load_pipeline(p.spec())
    result = services.connect("brass://test/parallel").run.call(1.0)
    steps = result.meta["steps"]
    first, second = sorted(steps.values(), key=lambda s: s["start_ms"])
    assert second["start_ms"] < first["start_ms"] + first["duration_ms"]  # they overlapped
    assert result.outputs["a"] != result.outputs["b"]  # on two replicas


def test_wire_type_mismatch_names_both_ends(services):
    p = Pipeline("test/mismatched", "1.0.0")
    note = p.input("note", String)
    p.step("filter", "brass/pointcloud_filter", "voxel_downsample", point_cloud=note,
           voxel_size=p.const(0.1))
    p.output("x", "filter.point_cloud")
    with services.client() as client, pytest.raises(
            brass.ValidationError, match="step 'filter' input 'point_cloud' \\(PointCloud\\): "
            "wire 'inputs.note' carries String"):
        client.load_pipeline(p.spec())


def test_failing_step_fails_the_pipeline_with_its_name(services):
    p = Pipeline("test/failing_pipeline", "1.0.0")
    p.step("boom", "test/failing_steps", "explode", secret=p.input("secret", String))
    p.output("never", "boom.never")
    with services.client() as client:
        client.load_pipeline(p.spec())
    with pytest.raises(brass.InternalError, match="pipeline step 'boom'"):
        services.connect("brass://test/failing_pipeline").run("x")


def test_step_timeout_cancels_its_dependents(services):
    p = Pipeline("test/timeout_pipeline", "1.0.0")
    none = p.const("")
    slow = p.step("slow", "test/slow_steps", "sleep", seconds=p.const(5.0), pid_file=none,
                  timeout_s=0.5)
    after = p.step("after", "test/slow_steps", "sleep", seconds=p.const(0.0),
                   pid_file=slow["worker_pid"])
    p.output("pid", after["worker_pid"])
    with services.client() as client:
        client.load_pipeline(p.spec())
    with pytest.raises(brass.DeadlineExceeded, match="pipeline step 'slow'") as failure:
        services.connect("brass://test/timeout_pipeline").run()
    assert failure.value.details["step"] == "slow"


def test_service_to_service_call_carries_the_callers_identity(services):
    services.load(Relay, "test/relay")
    services.load(Relay, "test/whoami")
    relay = services.connect("brass://test/relay")
    removed, caller = relay.crop_remotely(PointCloud(xyz=[[0, 0, 0], [5, 5, 5]]))
    assert removed == 1 and caller == "local-admin"
    assert relay.ask_whoami() == "local-admin"  # the end-user, not the relaying service


def test_call_cycles_are_refused(services):
    services.load(Relay, "test/relay")
    with pytest.raises(brass.BrassError, match="call cycle refused"):
        services.connect("brass://test/relay").loop()
