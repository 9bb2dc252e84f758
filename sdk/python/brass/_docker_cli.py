"""Docker images of services: ``brass_build_docker``, reading a manifest back from an image,
and ``brass logs``.

    brass_build_docker NS/NAME FILE.docker [--context DIR] [--version V] [--tag TAG]
    brass logs NS/NAME [--version V] [--tail N]

A service image is built in two steps through the Docker Engine API (the ``docker``
package, ``brass[docker]``): the implementer's Dockerfile, then a one-line image on top of
it whose labels hold the service manifest. The manifest is read by importing the service
*inside* the first image (``python -m brass._docker_cli manifest``, no network, read-only),
so it describes exactly the code the image ships, whatever the host has installed. The
Dockerfile names its service with ``LABEL brass.entry="package.module:Class"``.

Builds see the host's package configuration: proxies and http(s) package indexes pass as
build arguments, and the host's CA bundle is put in the build context as ``pip-ca.crt``
(``PIP_CERT`` of the base image points at a copy that Debian's ``ca-certificates`` never
rewrites).
"""

from __future__ import annotations

import argparse
import hashlib
import io
import os
import re
import subprocess
import sys
import tarfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ._exceptions import BadRequest, DeclarationError, ServiceUnavailable
from ._references import ServiceRef

if TYPE_CHECKING:
    from ._manifest import ServiceManifest

LABEL_MANIFEST = "brass.manifest"
LABEL_ENTRY = "brass.entry"
LABEL_CONTENT_HASH = "brass.content-hash"
IMAGE_PREFIX = "brass/"
PROXY_VARIABLES = ("HTTP_PROXY", "HTTPS_PROXY", "NO_PROXY", "http_proxy", "https_proxy",
                   "no_proxy")
_REPO_COMPONENT = re.compile(r"^[a-z0-9]+(?:(?:[._]|__|-+)[a-z0-9]+)*$")
CONTEXT_EXCLUDES = ("__pycache__", ".git", ".mypy_cache", ".ruff_cache", ".pytest_cache",
                    ".venv")


class DockerUnavailable(ServiceUnavailable):
    """No Docker engine answers (or the ``docker`` package is missing)."""


class ImageBuildError(BadRequest):
    """A Dockerfile step failed, or the image does not describe a Brass service."""


def docker_client() -> Any:
    """A client of the engine at ``DOCKER_HOST`` (default: the local socket)."""
    try:
        from docker.client import DockerClient
    except ImportError:
        raise DockerUnavailable("Docker support needs the 'docker' package: pip install "
                                "'brass[docker]'") from None
    try:
        client = DockerClient.from_env(timeout=300)
        client.ping()
    except Exception as exc:
        where = os.environ.get("DOCKER_HOST", "unix:///var/run/docker.sock")
        raise DockerUnavailable(f"no Docker engine answers at {where} ({exc}); start one "
                                "(dockerd &, or apt-get install docker.io) or set "
                                "DOCKER_HOST") from None
    return client


def image_tag(ref: ServiceRef, version: str) -> str:
    """``brass/<ns>-<name>:<version>``, lowercased as Docker requires."""
    repository = f"{ref.namespace}-{ref.name}".lower()
    if not _REPO_COMPONENT.match(repository):
        raise BadRequest(f"{ref.qualified_name} does not make a Docker repository name "
                         f"({IMAGE_PREFIX}{repository}); give --tag explicitly")
    return f"{IMAGE_PREFIX}{repository}:{version}"


# -- what builds inherit from the host
def host_ca_bundle() -> Path:
    """The CA bundle the host's pip trusts (``PIP_CERT``, pip's ``cert``, or Debian's)."""
    configured = os.environ.get("PIP_CERT") or _pip_config().get("cert")
    for candidate in (configured, "/etc/ssl/certs/ca-certificates.crt"):
        if candidate and Path(candidate).is_file():
            return Path(candidate)
    raise ImageBuildError("no CA bundle for pip inside the build: set PIP_CERT to a PEM file "
                          "or install Debian's ca-certificates on the host")


def _pip_config() -> dict[str, str]:
    """``pip config list`` of the host, keys without their section (``index-url``)."""
    try:
        listed = subprocess.run([sys.executable, "-m", "pip", "config", "list"],
                                capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.TimeoutExpired):
        return {}
    config = {}
    for line in listed.splitlines():
        key, sep, value = line.partition("=")
        if sep and not key.startswith(":env:"):
            config[key.split(".", 1)[-1]] = value.strip().strip("'\"")
    return config


def host_build_args() -> dict[str, str]:
    """Proxies and the http(s) package indexes of the host, as build arguments.

    ``PIP_OPTIONS`` carries the indexes (local ``file://`` indexes of the host cannot be
    seen from a build and are left out); ``APT_PROXY`` the proxy apt uses here, if any."""
    args = {name: os.environ[name] for name in PROXY_VARIABLES if os.environ.get(name)}
    config = _pip_config()
    options: list[str] = []
    index = os.environ.get("PIP_INDEX_URL") or config.get("index-url")
    if index and index.startswith(("http://", "https://")):
        options += ["--index-url", index]
    extra = os.environ.get("PIP_EXTRA_INDEX_URL") or config.get("extra-index-url") or ""
    for url in extra.split():
        if url.startswith(("http://", "https://")):
            options += ["--extra-index-url", url]
    for host in (os.environ.get("PIP_TRUSTED_HOST") or config.get("trusted-host") or
                 "").split():
        options += ["--trusted-host", host]
    timeout = os.environ.get("PIP_DEFAULT_TIMEOUT") or config.get("timeout")
    if timeout:
        options += ["--timeout", timeout]
    args["PIP_OPTIONS"] = " ".join(options)
    proxy = _apt_proxy()
    if proxy:
        args["APT_PROXY"] = proxy
    return args


def _apt_proxy() -> str | None:
    try:
        dump = subprocess.run(["apt-config", "dump"], capture_output=True, text=True,
                              timeout=30).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None
    match = re.search(r'^Acquire::http::Proxy "([^"]+)";', dump, re.MULTILINE | re.IGNORECASE)
    return match.group(1) if match else None


# -- build contexts
@dataclass(frozen=True)
class ContextFile:
    """One file of a build context: its path in the context and where its bytes come from."""

    name: str
    source: Path | None = None
    data: bytes | None = None

    def read(self) -> bytes:
        if self.data is not None:
            return self.data
        assert self.source is not None
        return self.source.read_bytes()


def tree(root: Path, prefix: str = "") -> Iterator[ContextFile]:
    """Every file under ``root`` (caches and VCS folders left out), as ``prefix/rel``."""
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if any(part in CONTEXT_EXCLUDES or part.endswith(".egg-info") for part in rel.parts):
            continue
        if path.is_file():
            yield ContextFile(f"{prefix}{rel.as_posix()}", source=path)


def context_tar(files: Iterable[ContextFile]) -> tuple[io.BytesIO, str]:
    """The build context as a tar in memory, and a hash of its contents."""
    digest = hashlib.sha256()
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as archive:
        for item in sorted(files, key=lambda f: f.name):
            data = item.read()
            digest.update(item.name.encode() + b"\0" + hashlib.sha256(data).digest())
            info = tarfile.TarInfo(item.name)
            info.size = len(data)
            info.mode = 0o755 if item.source and os.access(item.source, os.X_OK) else 0o644
            archive.addfile(info, io.BytesIO(data))
    buffer.seek(0)
    return buffer, digest.hexdigest()


def build_image(client: Any, context: io.BytesIO, tag: str | None, build_args: dict[str, str],
                dockerfile: str = "Dockerfile", labels: dict[str, str] | None = None,
                verbose: bool = False, target: str | None = None) -> str:
    """Build ``context`` and tag it; the image id. Steps are printed as they start; the
    output of a failing step is in the error."""
    tail: list[str] = []
    image_id = None
    for chunk in client.api.build(fileobj=context, custom_context=True, tag=tag,
                                  dockerfile=dockerfile, buildargs=build_args, labels=labels,
                                  rm=True, forcerm=True, decode=True, pull=False,
                                  target=target):
        if "error" in chunk:
            raise ImageBuildError(f"building {tag or 'the image'} failed: "
                                  f"{chunk['error'].strip()}\n"
                                  + "".join(tail[-30:]))
        text = chunk.get("stream", "")
        if text:
            tail.append(text)
            if verbose:
                print(text, end="", file=sys.stderr, flush=True)
            elif text.startswith("Step "):
                line = text.rstrip()
                print(line if len(line) <= 100 else line[:97] + "...", file=sys.stderr,
                      flush=True)
        image_id = chunk.get("aux", {}).get("ID", image_id)
    if image_id is None:
        raise ImageBuildError(f"building {tag or 'the image'} gave no image id:\n"
                              + "".join(tail[-30:]))
    return str(image_id)


def image_labels(client: Any, tag: str) -> dict[str, str] | None:
    """The labels of local image ``tag``, or None when there is no such image."""
    from docker.errors import ImageNotFound

    try:
        image = client.images.get(tag)
    except ImageNotFound:
        return None
    return dict(image.labels or {})


# -- service images
def manifest_of_image(client: Any, tag: str) -> ServiceManifest:
    """The service manifest stored in the labels of image ``tag``."""
    from ._manifest import ServiceManifest

    labels = image_labels(client, tag)
    if labels is None:
        raise ImageBuildError(f"no local image {tag}; build it with brass_build_docker")
    if LABEL_MANIFEST not in labels:
        raise ImageBuildError(f"image {tag} carries no {LABEL_MANIFEST} label: it was not "
                              "built by brass_build_docker")
    return ServiceManifest.from_json(labels[LABEL_MANIFEST])


def newest_service_image(client: Any, ref: ServiceRef) -> str:
    """The tag of the newest local version of ``ref``'s image (``brass/<ns>-<name>:*``)."""
    from ._references import Version

    repository = image_tag(ref, "0.0.0").rpartition(":")[0]
    versions = []
    for image in client.images.list(name=repository):
        for tag in image.tags:
            try:
                versions.append(Version.parse(tag.rpartition(":")[2]))
            except BadRequest:
                continue
    if not versions:
        raise ImageBuildError(f"no local image of {ref.qualified_name} ({repository}:*); "
                              "build one with brass_build_docker or give --image")
    return f"{repository}:{max(versions)}"


def image_manifest_for(ref: ServiceRef, image: str | None,
                       version: str | None) -> ServiceManifest:
    """What ``brass_load_service NS/NAME [--image TAG] [--version V]`` registers: the
    manifest in the labels of ``image`` (default: ``ref``'s image of ``version``, or its
    newest), checked against ``ref`` and ``version``."""
    client = docker_client()
    tag = image or (image_tag(ref, version) if version else newest_service_image(client, ref))
    manifest = manifest_of_image(client, tag)
    if manifest.qualified_name != ref.qualified_name:
        raise ImageBuildError(f"image {tag} holds {manifest.qualified_name}, not "
                              f"{ref.qualified_name}")
    if version and manifest.version != version:
        raise ImageBuildError(f"image {tag} holds version {manifest.version}, not {version}")
    return manifest


def read_manifest_in_image(client: Any, image_id: str, ref: ServiceRef,
                           version: str | None) -> ServiceManifest:
    """Import the service inside ``image_id`` (no network, read-only) and return its
    manifest, runtime not yet filled in."""
    from ._manifest import ServiceManifest

    labels = client.images.get(image_id).labels or {}
    entry = labels.get(LABEL_ENTRY)
    if not entry:
        raise ImageBuildError(f'the Dockerfile must name its service: LABEL {LABEL_ENTRY}='
                              '"package.module:Class"')
    command = ["python", "-m", "brass._docker_cli", "manifest", str(ref), "--entry", entry]
    if version:
        command += ["--version", version]
    container = client.containers.create(image_id, command=command, network_mode="none",
                                         read_only=True, tmpfs={"/tmp": "size=64m"},
                                         environment={"PYTHONDONTWRITEBYTECODE": "1"},
                                         labels={"brass.role": "manifest-probe"})
    try:
        container.start()
        status = container.wait(timeout=120)
        output = container.logs(stdout=True, stderr=False).decode()
        errors = container.logs(stdout=False, stderr=True).decode()
    finally:
        container.remove(force=True)
    if status.get("StatusCode") != 0:
        raise ImageBuildError(f"importing {entry} inside the image failed:\n{errors[-3000:]}")
    return ServiceManifest.from_json(output.strip().splitlines()[-1])


def build_service_image(ref: ServiceRef, dockerfile: Path, context: Path | None = None,
                        version: str | None = None, tag: str | None = None,
                        verbose: bool = False) -> ServiceManifest:
    """``brass_build_docker``: build, read the manifest inside, label and tag the image."""
    from ._manifest import Runtime, RuntimeKind

    if not dockerfile.is_file():
        raise ImageBuildError(f"no Dockerfile {dockerfile}")
    context = context or dockerfile.parent
    client = docker_client()
    files = [f for f in tree(context) if f.name != ".brass-dockerfile"]
    files.append(ContextFile(".brass-dockerfile", data=dockerfile.read_bytes()))
    files.append(ContextFile("pip-ca.crt", source=host_ca_bundle()))
    tar, _ = context_tar(files)
    first = build_image(client, tar, None, host_build_args(), ".brass-dockerfile",
                        verbose=verbose)
    manifest = read_manifest_in_image(client, first, ref, version)
    final_tag = tag or image_tag(ref, manifest.version)
    entry = manifest.runtime.entry
    manifest = manifest.model_copy(update={"runtime": Runtime(
        kind=RuntimeKind.DOCKER, image=final_tag, entry=entry)})
    labelled, _ = context_tar([ContextFile("Dockerfile", data=f"FROM {first}\n".encode())])
    build_image(client, labelled, final_tag, {}, labels={LABEL_MANIFEST: manifest.to_json()})
    return manifest


def print_manifest_main(argv: list[str]) -> int:
    """Inside an image: print the manifest of the service class (the build's probe)."""
    from ._instances import load_service_class
    from ._manifest import Runtime, RuntimeKind
    from ._service import build_manifest

    parser = argparse.ArgumentParser(prog="python -m brass._docker_cli manifest")
    parser.add_argument("service", help="ns/name")
    parser.add_argument("--entry", required=True)
    parser.add_argument("--version")
    args = parser.parse_args(argv)
    ref = ServiceRef.parse(args.service)
    try:
        cls = load_service_class(args.entry)
        manifest = build_manifest(cls, ref.namespace, ref.name, args.version,
                                  Runtime(kind=RuntimeKind.DOCKER, image="pending",
                                          entry=args.entry))
    except (ImportError, AttributeError, TypeError, ValueError, DeclarationError) as exc:
        print(f"error: cannot load {args.entry!r}: {exc}", file=sys.stderr)
        return 2
    print(manifest.to_json())
    return 0


def build_docker_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="brass_build_docker",
        description="Build a service's Docker image (tagged brass/<ns>-<name>:<version>) with "
                    "its manifest in the image labels; then brass_load_service NS/NAME.")
    parser.add_argument("service", help="ns/name")
    parser.add_argument("dockerfile", type=Path, help="the Dockerfile (e.g. service.docker); "
                        'it must say LABEL brass.entry="package.module:Class"')
    parser.add_argument("--context", type=Path, help="build context (default: the "
                        "Dockerfile's folder)")
    parser.add_argument("--version", help="semantic version (default: the class's 'version')")
    parser.add_argument("--tag", help="image tag (default: brass/<ns>-<name>:<version>)")
    parser.add_argument("--verbose", "-v", action="store_true", help="print build output")
    args = parser.parse_args(argv)
    try:
        manifest = build_service_image(ServiceRef.parse(args.service), args.dockerfile,
                                       args.context, args.version, args.tag, args.verbose)
    except (ImageBuildError, DockerUnavailable, BadRequest) as exc:
        print(f"error: {exc.message}", file=sys.stderr)
        return 1
    print(f"built {manifest.runtime.image} ({manifest.qualified_name}@{manifest.version})")
    for method in manifest.methods:
        print(f"  {method.signature()}")
    return 0


# -- logs
def logs_main(args: argparse.Namespace) -> int:
    """``brass logs NS/NAME``: the logs of its replicas, containers (``docker logs``) and
    local processes alike, each line prefixed with its replica."""
    from ._config import BrassHome

    ref = ServiceRef.parse(args.service)
    home = BrassHome.from_env()
    shown = 0
    for path in sorted(home.logs.glob(f"{ref.namespace}.{ref.name}-*.log")):
        shown += _print_tail(path.stem.partition(".")[2], path.read_bytes(), args.tail)
    try:
        client = docker_client()
    except DockerUnavailable:
        client = None
    if client is not None:
        label = f"brass.service={ref.qualified_name}@" + (args.version or "")
        for container in client.containers.list(all=True, filters={"label": "brass.replica"}):
            service = container.labels.get("brass.service", "")
            if service.startswith(label) or (not args.version and
                                             service.partition("@")[0] == ref.qualified_name):
                shown += _print_tail(container.labels["brass.replica"],
                                     container.logs(tail=args.tail or "all"), args.tail)
    if not shown:
        print(f"no logs of {ref.qualified_name} under {home.logs} or in Docker",
              file=sys.stderr)
        return 1
    return 0


def _print_tail(replica: str, data: bytes, tail: int | None) -> int:
    lines = data.decode(errors="replace").splitlines()
    for line in lines[-tail:] if tail else lines:
        print(f"{replica} | {line}")
    return 1


def add_logs_parser(sub: Any) -> None:
    logs = sub.add_parser("logs", help="logs of a service's replicas (processes and "
                          "containers)")
    logs.add_argument("service", help="ns/name")
    logs.add_argument("--version", help="only this exact version")
    logs.add_argument("--tail", type=int, default=None, help="last N lines per replica")
    logs.set_defaults(func=logs_main)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["manifest"]:
        return print_manifest_main(argv[1:])
    return build_docker_main(argv)


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["DockerUnavailable", "ImageBuildError", "build_service_image", "docker_client",
           "image_manifest_for", "image_tag", "manifest_of_image", "newest_service_image"]
