"""``brass dataset``: push, pull, ls, versions, diff and tag. Push and pull are
``_dataset_transfer.DatasetTransfer``'s."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from ._client import Client
from ._dataset_transfer import DatasetTransfer, human
from ._local_transfer import MODES, TRANSFER_ENV
from ._references import DatasetRef
from ._resources import clean_path


def _client(args: argparse.Namespace) -> Client:
    return Client(args.url, timeout_s=3600)


def cmd_push(args: argparse.Namespace) -> int:
    with _client(args) as client:
        report = DatasetTransfer(client, not args.quiet, args.transfer).push(
            Path(args.directory), args.dataset, args.message,
            False if args.private else None)
        if args.tag:
            _tag(client, f"{report.dataset}@{report.version}", args.tag, force=True)
    print(f"{report.dataset}@{report.version}: {report.files} files, {human(report.bytes)}; "
          f"uploaded {report.uploaded_blobs} blobs ({human(report.uploaded_bytes)}), "
          f"{report.skipped_blobs} already stored")
    return 0


def cmd_pull(args: argparse.Namespace) -> int:
    with _client(args) as client:
        report = DatasetTransfer(client, not args.quiet, args.transfer).pull(
            args.dataset, Path(args.directory))
    print(f"{report.dataset}@{report.version} -> {args.directory}: {report.files} files, "
          f"{human(report.bytes)}; downloaded {report.downloaded_blobs} blobs "
          f"({human(report.downloaded_bytes)}), {report.skipped_files} files already there")
    return 0


def cmd_ls(args: argparse.Namespace) -> int:
    with _client(args) as client:
        if not args.dataset:
            for entry in client.get_json("/v1/datasets")["datasets"]:
                tags = ", ".join(f"{t}@{v}" for t, v in sorted(entry["tags"].items()))
                visibility = "public" if entry["public"] else "private"
                print(f"{entry['dataset']:40s} @{entry['head']:<6d} {visibility:8s} {tags}")
            return 0
        ref = DatasetRef.parse(args.dataset)
        found = client.get_json(f"/v1/datasets/{ref.namespace}/{ref.name}/{ref.selector}")
    prefix = clean_path(args.path or "")
    shown = {p: e for p, e in found["files"].items()
             if not prefix or p == prefix or p.startswith(prefix + "/")}
    if prefix and not shown:
        raise SystemExit(f"{found['dataset']}@{found['version']} has nothing under {prefix!r}")
    print(f"{found['dataset']}@{found['version']}: {len(shown)} files, "
          f"{human(sum(e['size'] for e in shown.values()))}")
    for path, entry in sorted(shown.items()):
        print(f"  {entry['size']:>12d}  {path}")
    return 0


def cmd_versions(args: argparse.Namespace) -> int:
    ref = DatasetRef.parse(args.dataset)
    with _client(args) as client:
        info = client.get_json(f"/v1/datasets/{ref.namespace}/{ref.name}?limit={args.limit}")
    tags: dict[int, list[str]] = {}
    for tag, version in info["tags"].items():
        tags.setdefault(version, []).append(tag)
    print(f"{info['dataset']} ({'public' if info['public'] else 'private'}), head "
          f"@{info['head']}")
    for v in info["versions"]:
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(v["created"]))
        named = f" [{', '.join(sorted(tags[v['version']]))}]" if v["version"] in tags else ""
        print(f"  @{v['version']:<6d} {when}  {v['files']:>7d} files {human(v['size']):>9s}  "
              f"{v['author'] or '-'}{named}  {v['message']}")
    return 0


def cmd_diff(args: argparse.Namespace) -> int:
    old = DatasetRef.parse(args.old)
    new_text = args.new or "latest"
    new = (DatasetRef.parse(new_text) if "/" in new_text else
           DatasetRef.parse(f"{old.qualified_name}@{new_text}"))
    if new.qualified_name != old.qualified_name:
        raise SystemExit(f"diff compares versions of one dataset; got {old.qualified_name} "
                         f"and {new.qualified_name}")
    with _client(args) as client:
        diff = client.get_json(f"/v1/datasets/{old.namespace}/{old.name}/{old.selector}/diff/"
                               f"{new.selector}")
    print(f"{diff['from']} -> {diff['to']}: {len(diff['added'])} added, "
          f"{len(diff['removed'])} removed, {len(diff['changed'])} changed")
    for path, size in sorted(diff["added"].items()):
        print(f"  + {path} ({human(size)})")
    for path, size in sorted(diff["removed"].items()):
        print(f"  - {path} ({human(size)})")
    for path, (before, after) in sorted(diff["changed"].items()):
        print(f"  ~ {path} ({human(before)} -> {human(after)})")
    return 0


def _tag(client: Client, target: str, tag: str, force: bool) -> dict[str, Any]:
    ref = DatasetRef.parse(target)
    return dict(client.put_json(f"/v1/datasets/{ref.namespace}/{ref.name}/tags/{tag}",
                                {"version": ref.selector, "force": force}))


def cmd_tag(args: argparse.Namespace) -> int:
    with _client(args) as client:
        done = _tag(client, args.dataset, args.tag, args.force)
    print(f"{done['dataset']}@{done['version']} is tagged {done['tag']!r}")
    return 0


def _transfer_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--transfer", choices=MODES, default=None,
                        help="how the bytes travel: 'local' passes file descriptors to a "
                             "gateway on this machine, 'http' sends them; 'auto' (the "
                             f"default, or ${TRANSFER_ENV}) is local when it can be")


def add_dataset_parser(sub: Any) -> None:
    """``brass dataset ...`` on the ``brass`` command's subparsers."""
    dataset = sub.add_parser("dataset", help="push, pull and inspect datasets")
    verbs = dataset.add_subparsers(dest="verb", required=True)

    push = verbs.add_parser("push", help="upload a folder as a new version (resumable)")
    push.add_argument("directory")
    push.add_argument("dataset", metavar="NS/NAME")
    push.add_argument("--message", "-m", default="", help="what this version is")
    push.add_argument("--tag", "-t", help="also tag the new version (moving the tag there)")
    push.add_argument("--private", action="store_true",
                      help="only the namespace's owners may read it (new datasets)")
    push.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    _transfer_option(push)
    push.set_defaults(func=cmd_push)

    pull = verbs.add_parser("pull", help="download a version into a folder (resumable)")
    pull.add_argument("dataset", metavar="NS/NAME[@VERSION]")
    pull.add_argument("directory")
    pull.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    _transfer_option(pull)
    pull.set_defaults(func=cmd_pull)

    ls = verbs.add_parser("ls", help="list datasets, or the files of a version")
    ls.add_argument("dataset", nargs="?", metavar="NS/NAME[@VERSION]")
    ls.add_argument("path", nargs="?", help="only files under this folder")
    ls.set_defaults(func=cmd_ls)

    versions = verbs.add_parser("versions", help="a dataset's versions, newest first")
    versions.add_argument("dataset", metavar="NS/NAME")
    versions.add_argument("--limit", type=int, default=50)
    versions.set_defaults(func=cmd_versions)

    diff = verbs.add_parser("diff", help="what changed between two versions")
    diff.add_argument("old", metavar="NS/NAME@VERSION")
    diff.add_argument("new", nargs="?", metavar="[NS/NAME@]VERSION",
                      help="default: latest")
    diff.set_defaults(func=cmd_diff)

    tag = verbs.add_parser("tag", help="name a version")
    tag.add_argument("dataset", metavar="NS/NAME@VERSION")
    tag.add_argument("tag")
    tag.add_argument("--force", action="store_true", help="move an existing tag")
    tag.set_defaults(func=cmd_tag)

