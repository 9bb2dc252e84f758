"""The dataset routes of the HTTP API: browse, push, pull, tag.

Push, as ``brass dataset push`` does it (resumable: every blob is stored as it arrives, so
a push that is interrupted and run again uploads only what is still missing):

1. ``POST /v1/datasets/{ns}/{name}/blobs/missing`` ``{"blobs": [digest, ...]}`` answers
   ``{"missing": [...]}``, the blobs the object store lacks (a digest names its content:
   ``b3-`` and its BLAKE3 hash, or its SHA-256 for blobs made before, ``brass._digest``);
2. ``POST /v1/blobs`` with a tar whose members are named by their digests (small files, in
   batches) or ``PUT /v1/blobs/{digest}`` with the raw content (large ones); each blob is
   checked against its name before it is stored;
3. ``POST /v1/datasets/{ns}/{name}/versions`` ``{"files": {path: {"blob", "size"}},
   "message", "public"}`` creates the version.

Pull: ``GET /v1/datasets/{ns}/{name}/{version}`` (the manifest), then
``POST .../{version}/blobs`` ``{"blobs": [...]}`` (a tar of those blobs) or
``GET .../{version}/files/{path}`` (one file; a folder's listing for a folder). Every blob
served is checked against its hash first: a corrupt one is a 500 naming it, never served.
``PUT /v1/datasets/{ns}/{name}`` takes a whole tree as one tar, for curl.
"""

from __future__ import annotations

import mimetypes
import os
import tarfile
import tempfile
from collections import OrderedDict
from pathlib import Path, PurePosixPath
from typing import IO, Any, Literal

from fastapi import APIRouter, Request, Response
from fastapi.responses import FileResponse, JSONResponse
from pydantic import BaseModel, Field
from starlette.background import BackgroundTask
from starlette.concurrency import run_in_threadpool

from brass._exceptions import BadRequest, NotFound, PayloadTooLarge, ValidationError
from brass._references import DatasetRef
from brass._resources import clean_path
from brass._tar import NotAFile, TarFormatError, tar_members, tar_parts
from brass_gateway.calls import read_body

from .blobs import BlobStore, Data, check_digest, missing, put_chunks
from .dataset_access import DatasetAccess, NamespaceOwners
from .datasets import (
    MAX_MESSAGE_CHARS,
    DatasetVersion,
    FileEntry,
    FilesystemDatasetStore,
    diff_versions,
)
from .identity import Action, Identity, authorize
from .local_transfer import Grant

BATCH_LIMIT = 256 * 1024 * 1024          # one tar of blobs, either way
BLOB_LIMIT = 64 * 1024 * 1024 * 1024     # one blob
TREE_UPLOAD_LIMIT = 8 * 1024 * 1024 * 1024
SPOOL_BYTES = 64 * 1024 * 1024
INLINE_FILE_BYTES = 64 * 1024 * 1024     # files served from memory when not on this disk


class BlobList(BaseModel):
    blobs: list[str] = Field(max_length=200_000)


class LocalTicketRequest(BaseModel):
    mode: Literal["push", "pull"]
    version: int | None = Field(default=None, description="pull: the version (default: "
                                "latest)")


class ManifestFile(BaseModel):
    blob: str
    size: int = Field(ge=0)


class NewVersion(BaseModel):
    files: dict[str, ManifestFile]
    message: str = Field("", max_length=MAX_MESSAGE_CHARS)
    public: bool | None = None


class TagRequest(BaseModel):
    version: int | str
    force: bool = False


class DatasetSettings(BaseModel):
    public: bool


def _ref(ns: str, name: str, version: str | None = None) -> DatasetRef:
    return DatasetRef.parse(f"{ns}/{name}" + (f"@{version}" if version else ""))


def _manifest(version: DatasetVersion) -> dict[str, Any]:
    return {"dataset": version.qualified_name, **version.summary(),
            "files": {p: vars(e) for p, e in version.files.items()}}


def _listing(version: DatasetVersion, folder: str) -> list[dict[str, Any]] | None:
    """The entries directly inside ``folder`` ('' is the root), or None if it is none."""
    prefix = f"{folder}/" if folder else ""
    entries: dict[str, dict[str, Any]] = {}
    for path, entry in version.files.items():
        if not path.startswith(prefix):
            continue
        head, sep, _ = path[len(prefix):].partition("/")
        if sep:
            entries.setdefault(head, {"name": head, "type": "folder"})
        else:
            entries[head] = {"name": head, "type": "file", "size": entry.size,
                             "blob": entry.blob}
    if not entries and folder:
        return None
    return [entries[k] for k in sorted(entries)]


async def _spool(request: Request, limit: int) -> IO[bytes]:
    """The request body in a temporary file (in memory up to SPOOL_BYTES)."""
    body: IO[bytes] = tempfile.SpooledTemporaryFile(max_size=SPOOL_BYTES)  # noqa: SIM115
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            body.close()
            raise PayloadTooLarge(f"upload over {limit} bytes: send it in parts")
        body.write(chunk)
    body.seek(0)
    return body


def _store_tar(blobs: BlobStore, body: bytes) -> dict[str, int]:
    """Store each member of a tar of blobs named by their digests, each checked against its
    name. Member data is sliced out of the body, not copied."""
    stored, size = 0, 0
    try:
        members = list(tar_members(memoryview(body)))
    except NotAFile as exc:
        raise ValidationError(f"blob upload: {exc}") from None
    except TarFormatError as exc:
        raise BadRequest(f"blob upload: {exc}") from None
    for name, data in members:
        put_chunks(blobs, check_digest(name), [data])
        stored += 1
        size += len(data)
    return {"stored": stored, "bytes": size}


def _tar_of_blobs(blobs: BlobStore, digests: list[str], where: str) -> list[Data]:
    return tar_parts(((d, blobs.read(d, f"{where}: blob {d[:12]}")) for d in digests),
                     mode=0o444)


def _untar(body: IO[bytes], target: Path) -> None:
    """Extract regular files and folders only, refusing paths that leave ``target``."""
    try:
        archive = tarfile.open(fileobj=body, mode="r:*")  # noqa: SIM115
    except tarfile.TarError as exc:
        raise BadRequest(f"dataset upload: not a tar archive ({exc})") from None
    with archive:
        for member in archive.getmembers():
            path = PurePosixPath(member.name)
            if path.is_absolute() or ".." in path.parts:
                raise ValidationError(f"dataset upload: path {member.name!r} leaves the "
                                      "dataset root")
            if not (member.isfile() or member.isdir()):
                raise ValidationError(f"dataset upload: {member.name!r} is a link or device;"
                                      " only files and folders may be uploaded")
        archive.extractall(target, filter="data")


def dataset_router(store: FilesystemDatasetStore) -> APIRouter:
    router = APIRouter(tags=["datasets"])

    def gateway(request: Request) -> Any:
        return request.app.state.brass

    async def who(request: Request) -> Identity | None:
        identity: Identity | None = await gateway(request).identify(
            request.headers.get("authorization"))
        return identity

    def access(request: Request) -> DatasetAccess:
        return DatasetAccess(store, NamespaceOwners(gateway(request).redis))

    sizes_of: OrderedDict[str, dict[str, int]] = OrderedDict()

    def blob_sizes(version: DatasetVersion) -> dict[str, int]:
        """Blob -> size of a version (a pull asks for every batch of it)."""
        key = str(version)
        if key not in sizes_of:
            sizes_of[key] = {e.blob: e.size for e in version.files.values()}
            while len(sizes_of) > 8:
                sizes_of.popitem(last=False)
        return sizes_of[key]

    async def readable(request: Request, ref: DatasetRef) -> DatasetVersion:
        await access(request).read(await who(request), str(ref))
        return store.resolve(ref)

    @router.get("/v1/datasets", summary="List the datasets you may read")
    async def list_datasets(request: Request) -> dict[str, Any]:
        names = await access(request).readable(await who(request), store.list_datasets())
        return {"datasets": [vars(store.info(d)) for d in names]}

    @router.get("/v1/datasets/{ns}/{name}", summary="A dataset's head, tags and versions")
    async def dataset(ns: str, name: str, request: Request, limit: int = 100) -> dict[str, Any]:
        ref = _ref(ns, name)
        await access(request).read(await who(request), str(ref))
        info = store.info(ref.qualified_name)
        return {**vars(info), "versions": [v.summary() for v in
                                           store.history(ref.qualified_name, limit)]}

    @router.patch("/v1/datasets/{ns}/{name}", summary="Change a dataset's settings (public)")
    async def settings(ns: str, name: str, body: DatasetSettings,
                       request: Request) -> dict[str, Any]:
        ref = _ref(ns, name)
        await access(request).write(await who(request), str(ref))
        store.info(ref.qualified_name)  # 404 for an unknown dataset
        store.set_public(ref.qualified_name, body.public)
        return vars(store.info(ref.qualified_name))

    @router.put("/v1/datasets/{ns}/{name}", summary="Upload a tar of files as a new version")
    async def push_tar(ns: str, name: str, request: Request) -> dict[str, Any]:
        ref = _ref(ns, name)
        identity = await access(request).write(await who(request), str(ref), claim=True)
        body = await _spool(request, TREE_UPLOAD_LIMIT)
        message = request.headers.get("x-brass-message", "")

        def push() -> DatasetVersion:
            with tempfile.TemporaryDirectory() as tmp, body:
                _untar(body, Path(tmp))
                return store.push_directory(Path(tmp), ref.qualified_name, message,
                                            identity.name)

        version = await run_in_threadpool(push)
        return {"dataset": version.qualified_name, "version": version.version,
                "files": len(version.files)}

    @router.post("/v1/datasets/{ns}/{name}/blobs/missing",
                 summary="Which of these blobs the object store lacks (push, step 1)")
    async def missing_blobs(ns: str, name: str, body: BlobList,
                            request: Request) -> dict[str, Any]:
        ref = _ref(ns, name)
        await access(request).write(await who(request), str(ref), claim=True)
        return {"missing": await run_in_threadpool(missing, store.blobs, body.blobs)}

    @router.put("/v1/blobs/{digest}", summary="Upload one blob (push, step 2)")
    async def put_blob(digest: str, request: Request) -> dict[str, Any]:
        authorize(await who(request), Action.DATASET_WRITE, "blobs")
        check_digest(digest)
        if digest in store.blobs.sizes([digest]):
            return {"stored": 0, "skipped": 1}
        writer, size = store.blobs.writer(digest), 0
        try:
            async for chunk in request.stream():
                size += len(chunk)
                if size > BLOB_LIMIT:
                    raise PayloadTooLarge(f"blob over {BLOB_LIMIT} bytes")
                writer.write(chunk)
        except BaseException:
            writer.abort()
            raise
        blob = await run_in_threadpool(writer.commit, digest)
        return {"stored": 1, "skipped": 0, "bytes": blob.size}

    @router.post("/v1/datasets/{ns}/{name}/local",
                 summary="A ticket for this gateway's same-host transfer socket")
    async def local_ticket(ns: str, name: str, body: LocalTicketRequest,
                           request: Request) -> dict[str, Any]:
        """For a client on the gateway's own machine: push or pull by passing file
        descriptors over a Unix socket instead of sending the bytes
        (``brass._local_transfer``). The access checks are those of the HTTP push and
        pull."""
        if body.mode == "push":
            identity = await access(request).write(await who(request),
                                                   str(_ref(ns, name)), claim=True)
            authorize(identity, Action.DATASET_WRITE, "blobs")
            grant = Grant(identity.name, "push", f"{ns}/{name}", blob_limit=BLOB_LIMIT)
        else:
            ref = _ref(ns, name, None if body.version is None else str(body.version))
            identity = await access(request).read(await who(request), str(ref))
            found = store.resolve(ref)
            grant = Grant(identity.name, "pull", found.qualified_name, version=found.version)
        return await run_in_threadpool(gateway(request).transfer_server.grant, grant)

    @router.post("/v1/blobs", summary="Upload a tar of blobs named by their digests (push, step 2)")
    async def put_blobs(request: Request) -> dict[str, Any]:
        authorize(await who(request), Action.DATASET_WRITE, "blobs")
        body = await read_body(request, BATCH_LIMIT)  # bounded: send batches in parts
        return await run_in_threadpool(_store_tar, store.blobs, body)

    @router.post("/v1/datasets/{ns}/{name}/versions",
                 summary="Create a version from blobs already stored (push, step 3)")
    async def create_version(ns: str, name: str, body: NewVersion,
                             request: Request) -> dict[str, Any]:
        ref = _ref(ns, name)
        identity = await access(request).write(await who(request), str(ref), claim=True)
        files = {p: FileEntry(f.blob, f.size) for p, f in body.files.items()}
        version = await run_in_threadpool(store.create_version, ref.qualified_name, files,
                                          body.message, identity.name, body.public)
        return {"dataset": version.qualified_name, **version.summary()}

    @router.put("/v1/datasets/{ns}/{name}/tags/{tag}", summary="Name a version")
    async def tag(ns: str, name: str, tag: str, body: TagRequest,
                  request: Request) -> dict[str, Any]:
        ref = _ref(ns, name)
        await access(request).write(await who(request), str(ref))
        target = store.resolve(_ref(ns, name, str(body.version)))
        store.tag(ref.qualified_name, tag, target.version, body.force)
        return {"dataset": ref.qualified_name, "tag": tag, "version": target.version}

    @router.get("/v1/datasets/{ns}/{name}/{version}", summary="The manifest of a version")
    async def manifest(ns: str, name: str, version: str, request: Request) -> dict[str, Any]:
        return _manifest(await readable(request, _ref(ns, name, version)))

    @router.get("/v1/datasets/{ns}/{name}/{version}/diff/{other}",
                summary="What changed from one version to another")
    async def diff(ns: str, name: str, version: str, other: str,
                   request: Request) -> dict[str, Any]:
        old = await readable(request, _ref(ns, name, version))
        return diff_versions(old, store.resolve(_ref(ns, name, other))).to_json()

    @router.get("/v1/datasets/{ns}/{name}/{version}/files",
                summary="The top folder of a version")
    async def root_folder(ns: str, name: str, version: str, request: Request) -> Response:
        return await browse(ns, name, version, "", request)

    @router.get("/v1/datasets/{ns}/{name}/{version}/files/{path:path}",
                summary="A file of a version (its content), or a folder (its listing)")
    async def browse(ns: str, name: str, version: str, path: str,
                     request: Request) -> Response:
        found = await readable(request, _ref(ns, name, version))
        rel = clean_path(path, "path")
        entry = found.files.get(rel)
        if entry is not None:
            return await _serve(found, rel, entry)
        entries = _listing(found, rel)
        if entries is None:
            parent = rel.rpartition("/")[0]
            nearby = [e["name"] for e in _listing(found, parent) or []]
            raise NotFound(f"{found} has no file or folder {rel!r}; "
                           f"{parent or 'the top folder'!s} holds {nearby[:20]}")
        return JSONResponse({"dataset": found.qualified_name, "version": found.version,
                             "path": rel, "entries": entries})

    async def _serve(found: DatasetVersion, rel: str, entry: FileEntry) -> Response:
        where = f"{found}: file {rel!r}"
        headers = {"x-brass-dataset": str(found), "x-brass-blob": entry.blob,
                   "etag": f'"{entry.blob}"'}
        media = mimetypes.guess_type(rel)[0] or "application/octet-stream"
        local = store.blobs.local_path(entry.blob)
        if local is not None:
            await run_in_threadpool(store.blobs.verify, entry.blob, where)
            return FileResponse(local, media_type=media, headers=headers)
        if entry.size <= INLINE_FILE_BYTES:
            data = await run_in_threadpool(store.blobs.read, entry.blob, where)
            return Response(data, media_type=media, headers=headers)
        fd, tmp = tempfile.mkstemp(prefix="brass-serve-")
        os.close(fd)
        await run_in_threadpool(store.blobs.fetch, entry.blob, Path(tmp), where)
        return FileResponse(tmp, media_type=media, headers=headers,
                            background=BackgroundTask(os.unlink, tmp))

    @router.post("/v1/datasets/{ns}/{name}/{version}/blobs",
                 summary="A tar of some of a version's blobs (pull)")
    async def get_blobs(ns: str, name: str, version: str, body: BlobList,
                        request: Request) -> Response:
        found = await readable(request, _ref(ns, name, version))
        sizes = blob_sizes(found)
        wanted = list(dict.fromkeys(body.blobs))
        foreign = [d for d in wanted if d not in sizes]
        if foreign:
            raise NotFound(f"{len(foreign)} blob(s) are not files of {found}, e.g. "
                           f"{foreign[:3]}")
        if sum(sizes[d] for d in wanted) > BATCH_LIMIT:
            raise PayloadTooLarge(f"ask for at most {BATCH_LIMIT} bytes of blobs at once; "
                                  "fetch large files with GET .../files/{path}")
        parts = await run_in_threadpool(_tar_of_blobs, store.blobs, wanted, str(found))
        return Response(b"".join(parts), media_type="application/x-tar",
                        headers={"x-brass-dataset": str(found)})

    @router.get("/v1/namespaces/{ns}/owners", summary="The owners of a namespace")
    async def owners(ns: str, request: Request) -> dict[str, Any]:
        authorize(await who(request), Action.DATASET_READ, ns)
        return {"namespace": ns, "owners": sorted(await NamespaceOwners(
            gateway(request).redis).get(ns))}

    @router.put("/v1/namespaces/{ns}/owners/{identity}",
                summary="Add an owner to a namespace (owners and admins)")
    async def add_owner(ns: str, identity: str, request: Request) -> dict[str, Any]:
        _ref(ns, "x")  # the namespace must be a valid name
        await access(request).write(await who(request), f"{ns}/*")
        namespace_owners = NamespaceOwners(gateway(request).redis)
        await namespace_owners.add(ns, identity)
        return {"namespace": ns, "owners": sorted(await namespace_owners.get(ns))}

    return router

