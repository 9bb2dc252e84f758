"""The tar framing of dataset push and pull batches."""

from __future__ import annotations

import io
import tarfile

import pytest

from brass._tar import NotAFile, TarFormatError, tar_members, tar_parts


def test_round_trip_in_place_and_readable_by_tarfile() -> None:
    members = [("a" * 64, b"first"), ("b" * 64, b""), ("c" * 64, bytes(range(256)) * 5)]
    body = b"".join(tar_parts(members, mode=0o444))
    view = memoryview(body)
    got = list(tar_members(view))
    assert [(n, bytes(d)) for n, d in got] == members
    assert got[2][1].obj is body                      # a slice of the buffer, not a copy
    with tarfile.open(fileobj=io.BytesIO(body)) as archive:  # the standard reader agrees
        assert [(m.name, m.mode) for m in archive] == [(n, 0o444) for n, _ in members]


def test_broken_tars_are_refused_with_the_reason() -> None:
    body = b"".join(tar_parts([("x", b"12345")]))
    with pytest.raises(TarFormatError, match="'x' is cut short"):
        list(tar_members(memoryview(body[:512 + 3])))
    with pytest.raises(TarFormatError, match="ends without its end-of-archive"):
        list(tar_members(memoryview(body[:1024])))
    with pytest.raises(TarFormatError, match="not a tar archive"):
        list(tar_members(memoryview(b"hello" * 200)))
    with pytest.raises(TarFormatError, match="empty"):
        list(tar_members(memoryview(b"")))
    folder = io.BytesIO()
    with tarfile.open(fileobj=folder, mode="w") as archive:
        info = tarfile.TarInfo("dir")
        info.type = tarfile.DIRTYPE
        archive.addfile(info)
    with pytest.raises(NotAFile, match="'dir' is not a file"):
        list(tar_members(memoryview(folder.getvalue())))
