"""``brass ros ...``: the ROS commands of the command line.

    brass ros replay BAG --topic TOPIC --service NS/NAME[@V] --method METHOD
                     [-o OUT] [-i NAME=JSON ...] [-m RES=DATASET ...] [--input-name NAME]
                     [--prefix /brass/METHOD] [--concurrency 4] [--limit N] [--with-input]
"""

from __future__ import annotations

import argparse
import sys

from .._exceptions import BrassError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="brass ros", description="ROS interop: replay "
                                     "recorded ROS 1 or ROS 2 bags through a Brass service.")
    sub = parser.add_subparsers(dest="command", required=True)
    replay = sub.add_parser("replay", help="call a service for each message of a bag topic "
                            "and write the results to a new bag")
    replay.add_argument("bag", help="a ROS 1 .bag file or a ROS 2 bag directory")
    replay.add_argument("--topic", required=True, help="the topic whose messages are sent")
    replay.add_argument("--service", required=True, help="ns/name[@version]")
    replay.add_argument("--method", required=True)
    replay.add_argument("--output", "-o", default=None,
                        help="the new bag (default: NAME.brass.bag or NAME.brass beside BAG)")
    replay.add_argument("--input", "-i", action="append", default=[], metavar="NAME=JSON",
                        help="another input of the method, as JSON (or NAME=@file.json)")
    replay.add_argument("--map", "-m", action="append", default=[],
                        metavar="RESOURCE=DATASET", help="map a data resource to a dataset")
    replay.add_argument("--input-name", default=None,
                        help="the input the messages feed (default: the one that fits)")
    replay.add_argument("--prefix", default=None,
                        help="output topics are PREFIX/OUTPUT (default: /brass/METHOD)")
    replay.add_argument("--concurrency", type=int, default=4, help="calls in flight")
    replay.add_argument("--limit", type=int, default=None, help="stop after N messages")
    replay.add_argument("--with-input", action="store_true",
                        help="copy the input messages into the new bag too")
    replay.add_argument("--timeout", type=float, default=60.0, help="seconds per call")
    replay.add_argument("--no-progress", action="store_true", help="no progress bar")
    replay.set_defaults(func=cmd_replay)
    return parser


def cmd_replay(args: argparse.Namespace, url: str | None) -> int:
    from .._cli import _pairs, _parse_value
    from ._bags import replay_bag

    report = replay_bag(
        args.bag, args.topic, args.service, args.method, args.output,
        inputs={k: _parse_value(v) for k, v in _pairs(args.input, "--input").items()},
        input_name=args.input_name, data_mapping=_pairs(args.map, "--map") or None,
        prefix=args.prefix, concurrency=args.concurrency, limit=args.limit,
        with_input=args.with_input, gateway=url, timeout_s=args.timeout,
        progress=not args.no_progress)
    print(report.summary())
    return 1 if report.failed else 0


def main(argv: list[str], url: str | None = None) -> int:
    """Run ``brass ros ARGV`` against the gateway at ``url`` (default: as for every command)."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args, url))
    except BrassError as exc:
        print(f"error ({type(exc).__name__}, {exc.status}): {exc.message}", file=sys.stderr)
        return 1
