"""Dataset benchmark: push, pull, attach and commit, each against a baseline measured in the
same run, on one disk.

The script makes a tree of 10,000 files, 1 GB in all (object folders with files of
log-normally spread sizes, every file's content distinct), in a temporary directory, and
starts an embedded Brass platform (``brass up --no-bundled``) whose ``BRASS_HOME`` is in the
same directory, so that every copy below goes to the same disk. It then measures:

* ``cp -r`` of the tree (the baseline, run before each push and each pull; the median is
  used) against
  ``brass dataset push`` of it and ``brass dataset pull`` of the version into a new folder,
  both run through the CLI, as users run them, in each of the two ways the bytes travel:
  - the default on the gateway's machine, its transfer socket (file descriptors passed;
    the gateway hashes and stores each file once, and copies verified blobs on pull);
  - HTTP (``--transfer http``), what a client on another machine uses, here on loopback
    (hash, upload in tar batches, store each blob once; pull downloads and checks every
    file's hash).
  Each way is run three times (once with ``--quick``), every push into an empty object
  store, and the medians are reported with their range; a second push of the unchanged
  tree shows the resumable path (every blob is already stored);
* attaching the 1 GB version as a read-only resource: the first call with the mapping (the
  worker materialises the version: hash-checks every blob and hard-links it into its
  cache), then warm calls with the mapping against warm calls without any mapping to the
  same worker (p50 of each, interleaved); their difference is the attach cost;
* commits/s of small writable appends (one 40-byte line per commit): 8 writer processes
  committing straight to a dataset store (compare-and-swap head, rebase on conflict)
  against 8 processes appending to one plain file under ``flock`` (what a mutable file
  costs); and 8 concurrent callers of a service whose 8 replicas append to one writable
  resource, against one caller.

It prints one markdown table and writes it, with the date, machine and versions, to
``bench/results/datasets.md`` (``datasets-quick.md`` with ``--quick``: 1,000 files of
100 MB in all, fewer calls). The exit status is 1 when a target is missed. Every process it
starts is stopped at the end (``bench_procs``).
"""

from __future__ import annotations

import argparse
import datetime
import fcntl
import importlib.metadata
import multiprocessing
import os
import platform
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from bench_procs import brass_up, wait_for

import brass
from brass import Int, Service, String, data_resource, input, output
from brass._manifest import Runtime
from brass._resources import Change, ChangeKind

HERE = Path(__file__).resolve().parent
DATASET = "bench/tree"


@data_resource("tree", type="binary")
class AttachProbe(Service):
    """Counts the entries of a folder of the mapped tree (0 without a mapping)."""

    version = "1.0.0"

    @input(String, "path")
    @output(Int, "entries")
    def entries(self, path: str) -> int:
        tree = self.data_resources.get("tree")
        return len(tree.listdir(path)) if tree is not None else 0


@data_resource("log", type="binary", writable=True)
class AppendProbe(Service):
    """Appends one line to a writable resource per call."""

    version = "1.0.0"

    @input(String, "record")
    @output(Int, "size")
    def append(self, record: str) -> int:
        with self.data_resources["log"].open("log.txt", "a") as f:
            f.write(record + "\n")
        return len(record)


@dataclass
class Sizes:
    files: int
    total: int
    calls: int        # warm attach calls of each kind
    commits: int      # per writer process, straight to the store
    appends: int      # per caller, through the platform


def make_tree(root: Path, sizes: Sizes) -> int:
    """The benchmark tree; returns its size in bytes."""
    rng = np.random.default_rng(7)
    spread = rng.lognormal(0.0, 0.8, sizes.files)
    lengths = np.maximum(1024, spread / spread.sum() * sizes.total).astype(np.int64)
    pool = rng.integers(0, 256, int(lengths.max()) + (64 << 20), dtype=np.uint8).tobytes()
    kinds = ("clouds", "images", "masks", "poses")
    for i, length in enumerate(lengths):
        folder = root / "objects" / f"object_{i // 100:03d}" / kinds[i % len(kinds)]
        folder.mkdir(parents=True, exist_ok=True)
        start = int(rng.integers(0, len(pool) - int(length)))
        (folder / f"view_{i:05d}.bin").write_bytes(i.to_bytes(8, "little")
                                                   + pool[start:start + int(length) - 8])
    return int(lengths.sum())


def timed(cmd: list[str], env: dict[str, str]) -> float:
    """Seconds ``cmd`` takes, starting with no dirty pages waiting for the disk (so that no
    measurement pays for the writes of the one before)."""
    os.sync()
    started = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stdout}\n{done.stderr}")
    return elapsed


def load(url: str, token: str, cls: type, name: str, replicas: int) -> None:
    manifest = brass.build_manifest(cls, "bench", name, runtime=Runtime(
        entry=f"datasets:{cls.__name__}", path=str(HERE)))
    service = f"bench/{name}@{manifest.version}"
    with brass.Client(url, token=token) as client:
        client.load(manifest, replicas)
        wait_for(lambda: len(client.get_json("/v1/workers")["workers"].get(service, []))
                 == replicas, 120, f"{replicas} worker(s) of {service}")


def transfer_rows(tmp: Path, tree: Path, size: int, env: dict[str, str],
                  blobs: Path, runs: int) -> dict[str, Any]:
    """Medians of ``runs`` pushes and pulls each way, every push into an empty object
    store, with ``cp -r`` before each push and each pull (its median is the baseline)."""
    cli = [sys.executable, "-m", "brass._cli", "dataset"]
    copies: list[float] = []
    out: dict[str, Any] = {"bytes": float(size)}
    original = sorted(p.relative_to(tree) for p in tree.rglob("*") if p.is_file())
    for mode in ("local", "http"):
        pushes, pulls = [], []
        for run in range(runs):
            shutil.rmtree(blobs, ignore_errors=True)  # each push starts from an empty store
            copies.append(timed(["cp", "-r", str(tree), str(tmp / "copy")], env))
            shutil.rmtree(tmp / "copy")
            dataset, flags = f"{DATASET}_{mode}_{run}", ["-q", "--transfer", mode]
            pushes.append(timed([*cli, "push", str(tree), dataset, *flags], env))
            if run == 0:
                out[f"repush_{mode}"] = timed([*cli, "push", str(tree), dataset, *flags], env)
            copies.append(timed(["cp", "-r", str(tree), str(tmp / "copy")], env))
            shutil.rmtree(tmp / "copy")
            pulls.append(timed([*cli, "pull", f"{dataset}@1", str(tmp / "pulled"), *flags],
                               env))
            pulled = sorted(p.relative_to(tmp / "pulled")
                            for p in (tmp / "pulled").rglob("*") if p.is_file())
            if pulled != original or any((tmp / "pulled" / rel).read_bytes()
                                         != (tree / rel).read_bytes() for rel in original[::97]):
                raise RuntimeError(f"the tree pulled over {mode} differs from the pushed one")
            shutil.rmtree(tmp / "pulled")
        out[f"push_{mode}"], out[f"pull_{mode}"] = statistics.median(pushes), \
            statistics.median(pulls)
        out[f"push_{mode}_range"] = f"{min(pushes):.2f}–{max(pushes):.2f} s"
        out[f"pull_{mode}_range"] = f"{min(pulls):.2f}–{max(pulls):.2f} s"
    out["cp"] = statistics.median(copies)
    out["cp_min"], out["cp_max"] = min(copies), max(copies)
    out["stored"] = f"{DATASET}_http_{runs - 1}"  # the version whose blobs the store holds
    return out


def attach_rows(url: str, token: str, sizes: Sizes, dataset: str) -> dict[str, float]:
    load(url, token, AttachProbe, "attach", 1)
    plain = brass.connect("brass://bench/attach", gateway=url, token=token)
    mapped = brass.connect("brass://bench/attach", gateway=url, token=token,
                           data_mapping={"tree": f"{dataset}@1"})

    def call_ms(service: Any, path: str) -> float:
        started = time.perf_counter()
        service.entries(path)
        return (time.perf_counter() - started) * 1000

    for _ in range(5):
        call_ms(plain, "")
    first = call_ms(mapped, "objects")
    with_map, without = [], []
    for _ in range(sizes.calls):
        with_map.append(call_ms(mapped, "objects"))
        without.append(call_ms(plain, ""))
    return {"first_ms": first, "warm_ms": statistics.median(with_map),
            "plain_ms": statistics.median(without)}


def _store_writer(root: str, writer: int, records: int, ready: Any, start: Any,
                  done: Any) -> None:
    from brass_registry.datasets import FilesystemDatasetStore

    store = FilesystemDatasetStore(root)
    scratch = Path(root) / f"scratch-{writer}"
    scratch.mkdir()
    ready.release()
    start.wait()
    for record in range(records):
        source = scratch / str(record)
        source.write_text(f"writer {writer} record {record:06d} {'x' * 12}\n")
        store.commit("bench/log", store.head("bench/log"),
                     [Change(ChangeKind.APPEND, "log.txt", source)])
    done.release()


def _file_writer(path: str, writer: int, records: int, ready: Any, start: Any,
                 done: Any) -> None:
    ready.release()
    start.wait()
    for record in range(records):
        with open(path, "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            f.write(f"writer {writer} record {record:06d} {'x' * 12}\n")
            fcntl.flock(f, fcntl.LOCK_UN)
    done.release()


def _processes(target: Any, arg: str, records: int) -> float:
    """Appends per second of 8 processes running ``target``, timed from when all 8 have
    started up to when the last one is done (start-up and exit are not counted)."""
    context = multiprocessing.get_context("spawn")
    ready, start, done = context.Semaphore(0), context.Event(), context.Semaphore(0)
    procs = [context.Process(target=target, args=(arg, w, records, ready, start, done))
             for w in range(8)]
    for proc in procs:
        proc.start()
    for _ in procs:
        if not ready.acquire(timeout=120):
            raise RuntimeError(f"a writer process of {target.__name__} did not start")
    started = time.perf_counter()
    start.set()
    for _ in procs:
        if not done.acquire(timeout=600):
            raise RuntimeError(f"a writer process of {target.__name__} did not finish")
    elapsed = time.perf_counter() - started
    for proc in procs:
        proc.join()
    if any(p.exitcode for p in procs):
        raise RuntimeError(f"a writer process of {target.__name__} failed")
    return 8 * records / elapsed


def commit_rows(tmp: Path, url: str, token: str, env: dict[str, str],
                sizes: Sizes) -> dict[str, float]:
    from brass_registry.datasets import FilesystemDatasetStore

    root = tmp / "commit-store"
    store = FilesystemDatasetStore(root)
    (tmp / "log-seed").mkdir()
    (tmp / "log-seed" / "log.txt").write_text("")
    store.push_directory(tmp / "log-seed", "bench/log")
    out = {"store": _processes(_store_writer, str(root), sizes.commits)}
    lines = store.blob_path(store.resolve(brass.DatasetRef.parse("bench/log")).files[
        "log.txt"].blob).read_text().count("\n")
    if lines != 8 * sizes.commits:
        raise RuntimeError(f"lost appends: {lines} of {8 * sizes.commits}")
    out["rebased"] = sum(v.rebased for v in store.history("bench/log", 10 ** 6))
    out["file"] = _processes(_file_writer, str(tmp / "plain.log"), sizes.commits)
    timed([sys.executable, "-m", "brass._cli", "dataset", "push", str(tmp / "log-seed"),
           "bench/calls", "-q"], env)
    load(url, token, AppendProbe, "append", 8)
    services = [brass.connect("brass://bench/append", gateway=url, token=token,
                              data_mapping={"log": "bench/calls"}) for _ in range(8)]
    warmed: set[str] = set()
    for _ in range(400):  # until every replica has served a call (and imported what it needs)
        warmed.add(services[0].append.call("warm-up").meta["worker"])
        if len(warmed) == 8:
            break
    out["one_caller"] = _callers(services[:1], sizes.appends)
    out["eight_callers"] = _callers(services, sizes.appends)
    return out


def _callers(services: list[Any], calls: int) -> float:
    errors: list[BaseException] = []

    def caller(n: int) -> None:
        try:
            for i in range(calls):
                services[n].append(f"caller {n} record {i:06d}")
        except BaseException as exc:
            errors.append(exc)

    callers = len(services)
    threads = [threading.Thread(target=caller, args=(n,)) for n in range(callers)]
    started = time.perf_counter()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if errors:
        raise RuntimeError(f"a caller failed: {errors[0]!r}")
    return callers * calls / (time.perf_counter() - started)


def table(t: dict[str, Any], a: dict[str, float], c: dict[str, float], sizes: Sizes) -> str:
    gb = t["bytes"] / 1e9
    cp = t["cp"]
    tree = f"{gb:.2f} GB, {sizes.files:,} files"

    def mbps(seconds: float) -> str:
        return f"{t['bytes'] / seconds / 1e6:,.0f} MB/s ({seconds:.2f} s)"

    def verdict(ok: bool) -> str:
        return "pass" if ok else "**FAIL**"

    attach = a["warm_ms"] - a["plain_ms"]
    baseline = f"cp -r: {mbps(cp)}, runs {t['cp_min']:.2f}–{t['cp_max']:.2f} s"
    rows = [
        "| measure | baseline | Brass | ratio | target | result |",
        "|---|---|---|---|---|---|",
    ]
    for mode, how, target in (("local", "same host (transfer socket, the default)", True),
                              ("http", "over HTTP (--transfer http, loopback)", False)):
        push, pull = t[f"push_{mode}"], t[f"pull_{mode}"]
        rows += [
            f"| push {tree}, {how} | {baseline} | {mbps(push)}, runs {t[f'push_{mode}_range']} "
            f"| {cp / push:.2f}× | "
            + (f"≥ 0.5× cp | {verdict(cp / push >= 0.5)} |" if target else "| |"),
            f"| push again, unchanged, {how} | | {t[f'repush_{mode}']:.2f} s | | | |",
            f"| pull {tree}, {how} | {baseline} | {mbps(pull)}, runs {t[f'pull_{mode}_range']} "
            f"| {cp / pull:.2f}× | "
            + (f"≥ 0.5× cp | {verdict(cp / pull >= 0.5)} |" if target else "| |"),
        ]
    rows += [
        f"| attach the {gb:.2f} GB version, first call (materialise) | call without mapping: "
        f"{a['plain_ms']:.1f} ms | {a['first_ms']:,.0f} ms | | | |",
        f"| attach it to a warm worker (p50 of call with − without mapping) | call without "
        f"mapping: {a['plain_ms']:.1f} ms | +{attach:.1f} ms ({a['warm_ms']:.1f} ms) | | "
        f"< 50 ms | {verdict(attach < 50)} |",
        f"| small appends, 8 writer processes, straight to the store | plain file + flock: "
        f"{c['file']:,.0f}/s | {c['store']:,.0f} commits/s ({c['rebased']:.0f} rebases) | "
        f"{c['store'] / c['file']:.3f}× | | |",
        f"| small appends, 8 concurrent callers → 8 replicas | 1 caller: "
        f"{c['one_caller']:,.0f} commits/s | {c['eight_callers']:,.0f} commits/s | "
        f"{c['eight_callers'] / c['one_caller']:.2f}× | | |",
    ]
    return "\n".join(rows)


def git(*args: str) -> str:
    out = subprocess.run(["git", *args], cwd=HERE.parent, capture_output=True, text=True)
    return out.stdout.strip()


def environment(load_avg: str, sizes: Sizes, tmp: Path) -> str:
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text()
                .splitlines() if line.startswith("model name")), platform.processor())
    names = ["brass", "brass-registry", "fastapi", "uvicorn", "httpx", "numpy"]
    versions = ", ".join(f"{n} {importlib.metadata.version(n)}" for n in names)
    disk = subprocess.run(["df", "-h", "--output=source,fstype", str(tmp)], capture_output=True,
                          text=True).stdout.splitlines()[-1].split()
    return (f"- date: {datetime.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}\n"
            f"- machine: {os.cpu_count()} CPUs, {cpu}, {platform.platform()}; tree, copies "
            f"and BRASS_HOME on one disk ({' '.join(disk)})\n"
            f"- versions: Python {platform.python_version()}, {versions}\n"
            f"- load average (1/5/15 min) before the run: {load_avg}\n"
            f"- code: commit {git('rev-parse', '--short', 'HEAD') or '?'}, "
            f"{len(git('status', '--porcelain', '--', '.', ':!bench').splitlines())} files "
            "changed outside bench/ and not committed\n"
            f"- runs: push and pull through the CLI, each way three times (one with --quick), "
            f"every push into an empty object store, the medians reported; cp -r before "
            f"each push and each pull, its median the baseline; "
            f"page cache warm for all reads, `sync` before each timed step; "
            f"{sizes.calls} warm calls each with and without mapping; "
            f"{sizes.commits} commits per writer process, {sizes.appends} calls per caller")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: 1,000 files of 100 MB, fewer calls "
                             "(writes datasets-quick.md)")
    parser.add_argument("--tmp", default=None,
                        help="where the temporary directory goes (default: the system's)")
    args = parser.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the clean-up on SIGTERM too
    sizes = (Sizes(1_000, 100_000_000, 30, 25, 10) if args.quick
             else Sizes(10_000, 1_000_000_000, 100, 100, 40))
    load_avg = " ".join(f"{x:.2f}" for x in os.getloadavg())
    with ExitStack() as stack:
        tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(
            prefix="brass-bench-datasets-", dir=args.tmp)))
        print(f"making a tree of {sizes.files:,} files in {tmp} ...", file=sys.stderr)
        size = make_tree(tmp / "tree", sizes)
        up = stack.enter_context(brass_up(tmp, "--no-bundled"))
        url, token, env = up.url, up.token, up.env
        print("push, pull and cp -r ...", file=sys.stderr)
        transfers = transfer_rows(tmp, tmp / "tree", size, env,
                                  up.home / "datasets" / "blobs", 1 if args.quick else 3)
        print("attach ...", file=sys.stderr)
        attach = attach_rows(url, token, sizes, transfers["stored"])
        print("commits ...", file=sys.stderr)
        commits = commit_rows(tmp, url, token, env, sizes)
        info = environment(load_avg, sizes, tmp)
    result = table(transfers, attach, commits, sizes)
    print(result)
    name = "datasets-quick.md" if args.quick else "datasets.md"
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / name).write_text(f"# Dataset benchmark\n\n{info}\n\n{result}\n")
    print(f"written to {HERE / 'results' / name}", file=sys.stderr)
    return 0 if "FAIL" not in result else 1


if __name__ == "__main__":
    raise SystemExit(main())
