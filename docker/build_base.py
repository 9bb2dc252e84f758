"""``make base-image``: the images every Brass service builds on, from Debian packages
alone (no image can be pulled on these machines).

    brass/debian:bookworm   debootstrap --variant=minbase bookworm, then docker import
    brass/base              + python3, a venv at /opt/brass with the brass SDK (worker)
    brass/base-sci          + numpy, scipy, opencv-python-headless, open3d-cpu, libusb-1.0-0

Python packages come from a wheel cache on the host (``BRASS_WHEEL_CACHE``, default
``~/.cache/brass/wheels``): the first build fills it with the host's pip (its indexes, its
CA bundle), later builds install from it with ``--no-index``, so they are offline and give
the same versions. Each image is labelled with a hash of everything that went into it (its
Dockerfile, context files, build arguments and parent image); an image whose label matches
is kept, so a second ``make base-image`` (and CI on an engine that kept its images) takes
seconds.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from brass._docker_cli import (
    LABEL_CONTENT_HASH,
    ContextFile,
    ImageBuildError,
    build_image,
    context_tar,
    docker_client,
    host_build_args,
    host_ca_bundle,
    image_labels,
    tree,
)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SUITE = "bookworm"
DEBIAN_IMAGE = f"brass/debian:{SUITE}"
BASE_IMAGE = "brass/base:latest"
SCI_IMAGE = "brass/base-sci:latest"
# Bump when the root file system recipe below changes.
ROOTFS_RECIPE = "minbase-nodoc-2"
NODOC = """path-exclude /usr/share/doc/*
path-include /usr/share/doc/*/copyright
path-exclude /usr/share/man/*
path-exclude /usr/share/info/*
path-exclude /usr/share/locale/*
path-include /usr/share/locale/locale.alias
"""


@dataclass
class Stage:
    image: str
    seconds: float
    built: bool


def wheel_cache() -> Path:
    return Path(os.environ.get("BRASS_WHEEL_CACHE") or
                Path.home() / ".cache" / "brass" / "wheels").expanduser()


def debian_mirror() -> str:
    """The host's Debian mirror (sources.list or a deb822 .sources file)."""
    sources = Path("/etc/apt/sources.list")
    if sources.is_file():
        for line in sources.read_text().splitlines():
            fields = line.split()
            if len(fields) >= 3 and fields[0] == "deb" and "security" not in fields[1]:
                return fields[-3] if fields[1].startswith("[") else fields[1]
    for path in sorted(Path("/etc/apt/sources.list.d").glob("*.sources")):
        for block in path.read_text().split("\n\n"):
            uris = re.search(r"^URIs:\s*(\S+)", block, re.MULTILINE)
            suites = re.search(r"^Suites:(.*)$", block, re.MULTILINE)
            if uris and suites and SUITE in suites.group(1).split():
                return uris.group(1)
    return "http://deb.debian.org/debian"


def _unchanged(client: Any, tag: str, content_hash: str) -> bool:
    labels = image_labels(client, tag)
    return labels is not None and labels.get(LABEL_CONTENT_HASH) == content_hash


def build_debian(client: Any, force: bool) -> Stage:
    started = time.monotonic()
    mirror = debian_mirror()
    content_hash = hashlib.sha256(f"{SUITE} {mirror} {ROOTFS_RECIPE} {NODOC}".encode()
                                  ).hexdigest()
    if not force and _unchanged(client, DEBIAN_IMAGE, content_hash):
        return Stage(DEBIAN_IMAGE, time.monotonic() - started, False)
    if shutil.which("debootstrap") is None:
        raise ImageBuildError("debootstrap is not installed: apt-get install debootstrap")
    with tempfile.TemporaryDirectory(prefix="brass-rootfs-") as work:
        rootfs = Path(work) / "rootfs"
        print(f"debootstrap --variant=minbase {SUITE} from {mirror}", file=sys.stderr)
        subprocess.run(["debootstrap", "--variant=minbase", SUITE, str(rootfs), mirror],
                       check=True, stdout=subprocess.DEVNULL)
        _trim_rootfs(rootfs, mirror)
        archive = Path(work) / "rootfs.tar"
        subprocess.run(["tar", "--numeric-owner", "-C", str(rootfs), "-cf", str(archive),
                        "--exclude=./dev/*", "--exclude=./proc/*", "--exclude=./sys/*", "."],
                       check=True)
        client.api.import_image_from_file(
            str(archive), repository=DEBIAN_IMAGE.split(":")[0], tag=SUITE,
            changes=[f"LABEL {LABEL_CONTENT_HASH}={content_hash}", "ENV LANG=C.UTF-8",
                     'CMD ["/bin/bash"]'])
    return Stage(DEBIAN_IMAGE, time.monotonic() - started, True)


def _trim_rootfs(rootfs: Path, mirror: str) -> None:
    """What Docker images of Debian do: no daemons started by package installs, no docs,
    no package caches."""
    (rootfs / "etc/apt/sources.list").write_text(f"deb {mirror} {SUITE} main\n")
    policy = rootfs / "usr/sbin/policy-rc.d"
    policy.write_text("#!/bin/sh\nexit 101\n")
    policy.chmod(0o755)
    (rootfs / "etc/dpkg/dpkg.cfg.d/01-brass-nodoc").write_text(NODOC)
    (rootfs / "etc/apt/apt.conf.d/01-brass-clean").write_text(
        'APT::Install-Recommends "false";\nAcquire::Languages "none";\n')
    for folder in ("var/cache/apt/archives", "var/lib/apt/lists", "usr/share/doc",
                   "usr/share/man", "usr/share/locale"):
        for path in (rootfs / folder).glob("*"):
            if path.is_file() and path.name not in ("lock", "locale.alias"):
                path.unlink()
            elif path.is_dir() and path.name != "partial":
                shutil.rmtree(path, ignore_errors=True)


def fill_wheels(folder: Path, *requirements: Path) -> list[ContextFile]:
    """Wheels for ``requirements`` in ``folder``: from the folder alone when it has them
    all, else downloaded once with the host's pip."""
    folder.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, "-m", "pip", "wheel", "-q", "--find-links", str(folder),
               "-w", str(folder)]
    for path in requirements:
        command += ["-r", str(path)]
    offline = subprocess.run([*command, "--no-index"], capture_output=True, text=True)
    if offline.returncode != 0:
        print(f"filling the wheel cache {folder} (first build)", file=sys.stderr)
        subprocess.run(command, check=True)
    return list(tree(folder, f"wheels/{folder.name}/"))


def base_context() -> list[ContextFile]:
    """One context for both images: wheels, requirements, the brass sources, the CA."""
    base, sci = HERE / "requirements-base.txt", HERE / "requirements-sci.txt"
    sources = [*tree(ROOT / "sdk/python", "src/sdk/"), *tree(ROOT / "registry", "src/registry/")]
    return [*fill_wheels(wheel_cache() / "base", base),
            *fill_wheels(wheel_cache() / "sci", base, sci),
            *[f for f in sources if "/tests/" not in f.name and "/build/" not in f.name],
            ContextFile("requirements-base.txt", source=base),
            ContextFile("requirements-sci.txt", source=sci),
            ContextFile("Dockerfile", source=HERE / "base.Dockerfile"),
            ContextFile("pip-ca.crt", source=host_ca_bundle())]


def build_targets(client: Any, targets: list[tuple[str, str]], force: bool,
                  verbose: bool) -> list[Stage]:
    """Build each ``(target, tag)`` of base.Dockerfile unless its content hash matches."""
    build_args = host_build_args()
    tar, digest = context_tar(base_context())
    parent_id = client.images.get(DEBIAN_IMAGE).id
    hashed = sorted((k, v) for k, v in build_args.items() if "PROXY" not in k.upper())
    stages = []
    for target, tag in targets:
        started = time.monotonic()
        content_hash = hashlib.sha256(f"{digest} {parent_id} {target} {hashed}".encode()
                                      ).hexdigest()
        built = force or not _unchanged(client, tag, content_hash)
        if built:
            tar.seek(0)
            build_image(client, tar, tag, build_args, labels={LABEL_CONTENT_HASH: content_hash},
                        verbose=verbose, target=target)
        stages.append(Stage(tag, time.monotonic() - started, built))
    return stages


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="docker/build_base.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--force", action="store_true", help="rebuild even when unchanged")
    parser.add_argument("--no-sci", action="store_true", help="only brass/debian and "
                        "brass/base")
    parser.add_argument("--verbose", "-v", action="store_true")
    args = parser.parse_args(argv)
    try:
        client = docker_client()
        stages = [build_debian(client, args.force)]
        targets = [("base", BASE_IMAGE)] + ([] if args.no_sci else [("base-sci", SCI_IMAGE)])
        stages += build_targets(client, targets, args.force, args.verbose)
    except (ImageBuildError, subprocess.CalledProcessError) as exc:
        print(f"error: {getattr(exc, 'message', exc)}", file=sys.stderr)
        return 1
    for stage in stages:
        size = client.images.get(stage.image).attrs["Size"] / 1e6
        state = "built" if stage.built else "unchanged"
        print(f"{stage.image:28s} {state:9s} {stage.seconds:6.1f} s  {size:6.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
