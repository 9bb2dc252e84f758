"""Batches of blobs sent to POST /v1/blobs: each member stored under its digest, and a body
that is not a tar of files refused with its own status."""

from __future__ import annotations

import io
import tarfile
from typing import Any

from brass._digest import content_digest
from brass._tar import tar_parts


def test_a_tar_of_blobs_is_stored_and_broken_ones_are_refused(platform: Any) -> None:
    content = b"a blob sent in a batch"
    digest = content_digest(content)
    tar = b"".join(tar_parts([(digest, content)]))
    with platform.http() as http:
        stored = http.post("/v1/blobs", content=tar,
                           headers={"content-type": "application/x-tar"})
        assert stored.status_code == 200, stored.text
        assert stored.json()["stored"] == 1
        garbage = http.post("/v1/blobs", content=b"not a tar" * 100)
        assert garbage.status_code == 400 and "not a tar archive" in garbage.text
        cut = http.post("/v1/blobs", content=tar[:512 + 10])
        assert cut.status_code == 400 and "cut short" in cut.text
        folder = io.BytesIO()
        with tarfile.open(fileobj=folder, mode="w") as archive:
            info = tarfile.TarInfo("objects")
            info.type = tarfile.DIRTYPE
            archive.addfile(info)
        refused = http.post("/v1/blobs", content=folder.getvalue())
        assert refused.status_code == 422 and "'objects' is not a file" in refused.text
        wrong = b"".join(tar_parts([("0" * 64, content)]))
        mismatch = http.post("/v1/blobs", content=wrong)
        assert mismatch.status_code == 422 and "hashes to" in mismatch.text
