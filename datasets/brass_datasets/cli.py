"""``brass ycb ...`` and ``brass bench ...`` (the ``brass`` command delegates here).

    brass ycb ls [--category tools]
    brass ycb show ID|LABEL
    brass ycb export MESH_FOLDER OUT [--object ID|LABEL | --mass-kg M] [--grid-resolution N]
    brass bench run --service NS/NAME[@V] --dataset NS/BENCH[@V] [--metric M ...]
    brass bench leaderboard TASK [--metric M]
    brass bench protocols [NAME]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from brass import BrassError

from . import ycb


def cmd_ycb_ls(args: argparse.Namespace) -> int:
    objects = ycb.by_category(args.category) if args.category else list(ycb.ycb_objects())
    print(f"{'id':10s} {'name':22s} {'category':8s} {'mass (g)':>14s}  dimensions (mm)")
    for obj in objects:
        print(f"{obj.id_text:10s} {obj.name:22s} {obj.category.value:8s} "
              f"{obj.mass_text:>14s}  {obj.dimensions_text}")
    return 0


def cmd_ycb_show(args: argparse.Namespace) -> int:
    obj = ycb.find(args.object)
    print(json.dumps({"id": obj.id_text, "label": obj.folder_name, "name": obj.name,
                      "category": obj.category.value, "mass_g": list(obj.mass_g),
                      "dimensions_mm": [list(d) for d in obj.dimensions_mm],
                      "table": {"mass": obj.mass_text, "dimensions": obj.dimensions_text}},
                     indent=2))
    return 0


def cmd_ycb_export(args: argparse.Namespace) -> int:
    from .models import ModelOptions, export_models

    mass_kg = args.mass_kg
    if mass_kg is None:
        obj = ycb.find(args.object or Path(args.mesh_folder).resolve().name)
        mass_kg = obj.mass_kg
    exported = export_models(Path(args.mesh_folder), Path(args.out),
                             ModelOptions(mass_kg=mass_kg, name=args.name,
                                          grid_resolution=args.grid_resolution))
    for kind, path in exported.files.items():
        print(f"{kind.value:8s} {path}")
    return 0


def _add_ycb(sub: Any) -> None:
    ycb_parser = sub.add_parser("ycb", help="the YCB object set (Table 5.1) and model export")
    verbs = ycb_parser.add_subparsers(dest="verb", required=True)
    ls = verbs.add_parser("ls", help="list the objects of Table 5.1")
    ls.add_argument("--category", choices=[c.value for c in ycb.YcbCategory])
    ls.set_defaults(func=cmd_ycb_ls)
    show = verbs.add_parser("show", help="one object, as JSON")
    show.add_argument("object", help="id (11), label (011_banana) or slug (banana)")
    show.set_defaults(func=cmd_ycb_show)
    export = verbs.add_parser("export", help="URDF, SDF, KinBody and a signed distance "
                              "field from an object's mesh folder")
    export.add_argument("mesh_folder", help="a YCB object folder (google_16k/ or poisson/) "
                        "or a folder holding textured.obj")
    export.add_argument("out", help="folder to write the models to")
    export.add_argument("--object", help="YCB id or label for the mass (default: the "
                        "folder's name)")
    export.add_argument("--mass-kg", type=float, help="mass, instead of the table's")
    export.add_argument("--name", help="model name (default: the folder's name)")
    export.add_argument("--grid-resolution", type=int, default=32,
                        help="signed distance field cells along the longest side")
    export.set_defaults(func=cmd_ycb_export)


def cmd_protocols(args: argparse.Namespace) -> int:
    from .protocol import bundled_protocols, find_protocol

    if args.name:
        print(find_protocol(args.name).model_dump_json(indent=2))
        return 0
    for protocol in bundled_protocols().values():
        metrics = ", ".join(m.name for m in protocol.scoring_rule.metrics)
        print(f"{protocol.name:30s} {protocol.version:7s} {protocol.title}  [{metrics}]")
    return 0


def cmd_bench_run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from brass import Client

    from .runner import BenchmarkRunner, RunOptions

    options = RunOptions(service=args.service, dataset=args.dataset, metrics=args.metric or None,
                         concurrency=args.concurrency, timeout_s=args.timeout,
                         resume=not args.fresh, retry_failed=args.retry_failed,
                         submit=not args.no_submit)
    with Client(args.url, timeout_s=args.timeout) as client, \
            tqdm(unit="case", desc="bench", file=sys.stderr, disable=args.quiet) as bar:
        def show(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.refresh()

        report = BenchmarkRunner(client, options, show).run()
    record = report.record
    print(f"{record.task}: {record.service}@{record.service_version} on "
          f"{record.dataset}@{record.dataset_version}: {record.cases} cases, "
          f"{record.failed} failed" + (f", {report.resumed} resumed" if report.resumed else ""))
    for name, value in record.metrics.items():
        print(f"  {name:24s} {value:.6g}")
    if record.latency:
        lat = record.latency
        print(f"  latency ms: p50 {lat.p50_ms:.1f}  p90 {lat.p90_ms:.1f}  p99 {lat.p99_ms:.1f}"
              f"  max {lat.max_ms:.1f}")
    for outcome in record.outcomes:
        if not outcome.ok and outcome.error:
            print(f"  case {outcome.case} failed: {outcome.error.type} "
                  f"({outcome.error.status}): {outcome.error.message[:160]}")
    if report.stored:
        print(f"stored as {report.stored['id']} in {report.stored['results_dataset']}; rank "
              f"{report.stored['rank']} by {report.stored['metric']}")
    return 0


def cmd_bench_leaderboard(args: argparse.Namespace) -> int:
    from brass import Client

    query = f"?metric={args.metric}" if args.metric else ""
    with Client(args.url) as client:
        if not args.task:
            for task in client.get_json("/v1/leaderboards")["tasks"]:
                print(task)
            return 0
        board = client.get_json(f"/v1/leaderboards/{args.task}{query}")
    print(f"{board['task']}: ranked by {board['metric']} ({board['direction']} is better); "
          f"page: {client.url}/leaderboards/{board['task']}")
    for entry in board["entries"]:
        print(f"  {entry['rank']:3d}. {entry['value']:<12.6g} {entry['submitter']:36s} "
              f"{entry['dataset']:32s} {entry['cases']} cases, {entry['failed']} failed")
    if not board["entries"]:
        print("  no results yet")
    return 0


def _add_bench(sub: Any) -> None:
    bench = sub.add_parser("bench", help="benchmarks: run, leaderboards, task protocols")
    verbs = bench.add_subparsers(dest="verb", required=True)
    protocols = verbs.add_parser("protocols", help="the task protocols (Section 5.4)")
    protocols.add_argument("name", nargs="?", help="show one protocol as JSON")
    protocols.set_defaults(func=cmd_protocols)
    run = verbs.add_parser("run", help="run a service on a benchmark dataset and submit the "
                           "result (resumable)")
    run.add_argument("--service", required=True, metavar="NS/NAME[@V]")
    run.add_argument("--dataset", required=True, metavar="NS/BENCH[@V]")
    run.add_argument("--metric", action="append", default=[], help="a metric of the task "
                     "(repeat; default: all)")
    run.add_argument("--concurrency", type=int, default=4, help="calls in flight")
    run.add_argument("--timeout", type=float, default=60.0, help="seconds per call")
    run.add_argument("--fresh", action="store_true", help="ignore an interrupted run's journal")
    run.add_argument("--retry-failed", action="store_true",
                     help="call again the cases that failed in the interrupted run")
    run.add_argument("--no-submit", action="store_true", help="score only; store nothing")
    run.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    run.set_defaults(func=cmd_bench_run)
    board = verbs.add_parser("leaderboard", help="a task's leaderboard (or the tasks)")
    board.add_argument("task", nargs="?")
    board.add_argument("--metric", help="rank by this metric (default: the primary)")
    board.set_defaults(func=cmd_bench_leaderboard)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="brass", description="Brass benchmarks and the "
                                     "YCB object set.")
    parser.add_argument("--url", default=None, help="gateway URL")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_ycb(sub)
    _add_bench(sub)
    return parser


def main(argv: list[str] | None = None, url: str | None = None) -> int:
    args = build_parser().parse_args(argv)
    if url and not args.url:
        args.url = url
    try:
        return int(args.func(args))
    except BrassError as exc:
        print(f"error ({type(exc).__name__}, {exc.status}): {exc.message}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
