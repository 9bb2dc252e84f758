"""Data resources as a method sees them: read-only dataset versions and writable ones that
record a change-set (contract 4 of DESIGN.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

import brass
from brass import DataResource, WritableResource
from brass._resources import ChangeKind


@pytest.fixture()
def root(tmp_path: Path) -> Path:
    base = tmp_path / "dataset"
    (base / "objects").mkdir(parents=True)
    (base / "objects" / "banana.npy").write_bytes(b"\x93NUMPY banana")
    (base / "objects" / "mug.npy").write_bytes(b"\x93NUMPY mug")
    (base / "readme.txt").write_text("candidate objects\n")
    (base / "log.txt").write_text("line 1\n")
    return base


@pytest.fixture()
def resource(root: Path) -> DataResource:
    return DataResource(name="candidate_objects", dataset="brass/ycb", version=3, root=root)


@pytest.fixture()
def writable(root: Path, tmp_path: Path) -> WritableResource:
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    return WritableResource(name="outcomes", dataset="robots/outcomes", version=7, root=root,
                            writable=True, scratch=scratch)


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


# ---------------------------------------------------------------- read-only


@pytest.mark.parametrize("path", ["objects", "/objects", "objects/", "./objects"])
def test_get_file_path_for_a_directory(resource: DataResource, root: Path, path: str) -> None:
    assert Path(resource.get_file_path_for(path)) == root / "objects"


def test_get_file_path_for_a_file(resource: DataResource, root: Path) -> None:
    local = resource.get_file_path_for("/objects/banana.npy")

    assert Path(local) == root / "objects" / "banana.npy"
    assert Path(local).read_bytes() == b"\x93NUMPY banana"


def test_get_file_path_for_the_root(resource: DataResource, root: Path) -> None:
    assert Path(resource.get_file_path_for("/")) == root


def test_get_file_path_for_a_missing_path_names_it_and_lists_the_top_level(
        resource: DataResource) -> None:
    with pytest.raises(brass.NotFound) as info:
        resource.get_file_path_for("/models/banana.npy")

    message = info.value.message
    assert "/models/banana.npy" in message
    assert "candidate_objects" in message and "brass/ycb@3" in message
    assert "['log.txt', 'objects', 'readme.txt']" in message


def test_absolute_paths_stay_inside_the_dataset(resource: DataResource) -> None:
    with pytest.raises(brass.NotFound):
        resource.get_file_path_for("/etc/passwd")


@pytest.mark.parametrize("path", ["..", "../secret", "objects/../../secret", "/../dataset",
                                  "objects/../readme.txt"])
def test_dot_dot_paths_are_validation_errors(resource: DataResource, path: str) -> None:
    for action in (resource.get_file_path_for, resource.listdir, resource.open,
                   resource.exists):
        with pytest.raises(brass.ValidationError, match=r"'\.\.'"):
            action(path)


def test_listdir(resource: DataResource) -> None:
    assert resource.listdir() == ["log.txt", "objects", "readme.txt"]
    assert resource.listdir("/objects") == ["banana.npy", "mug.npy"]
    with pytest.raises(brass.NotFound, match="nope"):
        resource.listdir("nope")
    with pytest.raises(brass.NotFound, match="readme.txt"):
        resource.listdir("readme.txt")


def test_exists(resource: DataResource) -> None:
    assert resource.exists("objects/mug.npy")
    assert not resource.exists("objects/kiwi.npy")


def test_open_for_reading(resource: DataResource) -> None:
    with resource.open("readme.txt", "r") as text:
        assert text.read() == "candidate objects\n"
    with resource.open("/objects/mug.npy") as binary:
        assert binary.read() == b"\x93NUMPY mug"


def test_open_a_missing_file_or_a_directory_is_not_found(resource: DataResource) -> None:
    with pytest.raises(brass.NotFound, match="kiwi"):
        resource.open("objects/kiwi.npy")
    with pytest.raises(brass.NotFound):
        resource.open("objects")


@pytest.mark.parametrize("mode", ["w", "wb", "a", "ab", "r+", "rb+", "x"])
def test_open_for_writing_is_forbidden(resource: DataResource, root: Path, mode: str) -> None:
    before = snapshot(root)

    with pytest.raises(brass.Forbidden, match="read-only"):
        resource.open("readme.txt", mode)
    with pytest.raises(brass.Forbidden):
        resource.open("new.txt", mode)

    assert snapshot(root) == before


# ---------------------------------------------------------------- writable


def read(resource: DataResource, path: str) -> bytes:
    with resource.open(path, "rb") as f:
        return f.read()


def test_writes_are_recorded_and_leave_the_dataset_alone(writable: WritableResource,
                                                         root: Path) -> None:
    before = snapshot(root)

    with writable.open("results/run1.json", "w") as f:
        f.write('{"ok": true}')
    with writable.open("readme.txt", "wb") as f:
        f.write(b"replaced")

    assert {path: c.kind for path, c in writable.changes.items()} == {
        "results/run1.json": ChangeKind.WRITE, "readme.txt": ChangeKind.WRITE}
    assert writable.changes["readme.txt"].path == "readme.txt"
    assert read(writable, "results/run1.json") == b'{"ok": true}'
    assert read(writable, "/readme.txt") == b"replaced"
    assert writable.exists("results/run1.json")
    assert snapshot(root) == before


def test_appends_are_recorded_apart_from_writes(writable: WritableResource,
                                                root: Path) -> None:
    with writable.open("log.txt", "a") as f:
        f.write("line 2\n")
    with writable.open("log.txt", "ab") as f:
        f.write(b"line 3\n")

    change = writable.changes["log.txt"]
    assert change.kind is ChangeKind.APPEND
    assert change.source is not None
    assert change.source.read_bytes() == b"line 2\nline 3\n"  # only this call's bytes
    assert (root / "log.txt").read_text() == "line 1\n"


def test_reading_an_appended_file_sees_base_and_appended_content(
        writable: WritableResource) -> None:
    with writable.open("log.txt", "a") as f:
        f.write("line 2\n")

    assert read(writable, "log.txt") == b"line 1\nline 2\n"
    with writable.open("log.txt", "r") as text:
        assert text.read() == "line 1\nline 2\n"


def test_appending_to_a_new_file(writable: WritableResource) -> None:
    with writable.open("new.log", "a") as f:
        f.write("first\n")

    assert writable.changes["new.log"].kind is ChangeKind.APPEND
    assert read(writable, "new.log") == b"first\n"


def test_appending_after_a_write_extends_the_write(writable: WritableResource) -> None:
    with writable.open("log.txt", "w") as f:
        f.write("fresh\n")
    with writable.open("log.txt", "a") as f:
        f.write("more\n")

    assert writable.changes["log.txt"].kind is ChangeKind.WRITE
    assert read(writable, "log.txt") == b"fresh\nmore\n"


def test_writing_after_an_append_replaces_it(writable: WritableResource) -> None:
    with writable.open("log.txt", "a") as f:
        f.write("line 2\n")
    with writable.open("log.txt", "w") as f:
        f.write("only\n")

    assert writable.changes["log.txt"].kind is ChangeKind.WRITE
    assert read(writable, "log.txt") == b"only\n"


def test_update_in_place_starts_from_the_current_content(writable: WritableResource) -> None:
    with writable.open("readme.txt", "r+") as f:
        f.seek(0, 2)
        f.write("edited\n")

    assert writable.changes["readme.txt"].kind is ChangeKind.WRITE
    assert read(writable, "readme.txt") == b"candidate objects\nedited\n"


def test_update_in_place_after_an_append_keeps_the_base(writable: WritableResource) -> None:
    with writable.open("log.txt", "a") as f:
        f.write("line 2\n")
    with writable.open("log.txt", "r+") as f:
        f.seek(0, 2)
        f.write("line 3\n")

    assert read(writable, "log.txt") == b"line 1\nline 2\nline 3\n"


def test_remove_records_a_delete(writable: WritableResource, root: Path) -> None:
    writable.remove("/readme.txt")

    assert writable.changes["readme.txt"].kind is ChangeKind.DELETE
    assert not writable.exists("readme.txt")
    with pytest.raises(brass.NotFound, match="readme.txt"):
        writable.open("readme.txt")
    assert (root / "readme.txt").exists()


def test_remove_a_missing_file_is_not_found(writable: WritableResource) -> None:
    with pytest.raises(brass.NotFound, match="kiwi"):
        writable.remove("kiwi.txt")
    writable.remove("log.txt")
    with pytest.raises(brass.NotFound):
        writable.remove("log.txt")


def test_remove_a_written_file(writable: WritableResource) -> None:
    with writable.open("tmp.bin", "wb") as f:
        f.write(b"x")

    writable.remove("tmp.bin")

    assert writable.changes["tmp.bin"].kind is ChangeKind.DELETE
    assert not writable.exists("tmp.bin")


def test_writing_after_a_remove_recreates_the_file(writable: WritableResource) -> None:
    writable.remove("log.txt")
    with writable.open("log.txt", "w") as f:
        f.write("new\n")

    assert writable.changes["log.txt"].kind is ChangeKind.WRITE
    assert read(writable, "log.txt") == b"new\n"


def test_appending_after_a_remove_does_not_bring_back_the_old_content(
        writable: WritableResource) -> None:
    writable.remove("log.txt")
    with writable.open("log.txt", "a") as f:
        f.write("new\n")

    assert read(writable, "log.txt") == b"new\n"


def test_discard_clears_the_changes(writable: WritableResource, root: Path) -> None:
    before = snapshot(root)
    with writable.open("readme.txt", "w") as f:
        f.write("replaced")
    with writable.open("log.txt", "a") as f:
        f.write("line 2\n")
    writable.remove("objects/mug.npy")
    scratch = writable.scratch

    writable.discard()

    assert writable.changes == {}
    assert scratch is not None and not scratch.exists()
    assert read(writable, "readme.txt") == b"candidate objects\n"
    assert read(writable, "log.txt") == b"line 1\n"
    assert writable.exists("objects/mug.npy")
    assert snapshot(root) == before


def test_the_scratch_directory_is_made_on_the_first_write_and_discarded(root: Path) -> None:
    resource = WritableResource(name="outcomes", dataset="robots/outcomes", version=7,
                                root=root, writable=True)
    assert read(resource, "readme.txt") == b"candidate objects\n"
    assert resource.scratch is None  # a call that only reads makes nothing

    with resource.open("log.txt", "a") as f:
        f.write("line 2\n")
    scratch = resource.scratch
    assert scratch is not None and scratch.is_dir()
    resource.discard()
    assert not scratch.exists()

    with resource.open("readme.txt", "w") as f:  # usable again after a discard
        f.write("again")
    assert read(resource, "readme.txt") == b"again"
    resource.discard()


def test_writable_paths_are_checked(writable: WritableResource) -> None:
    with pytest.raises(brass.ValidationError, match=r"'\.\.'"):
        writable.open("../escape.txt", "w")
    with pytest.raises(brass.ValidationError, match=r"'\.\.'"):
        writable.remove("objects/../../x")
    with pytest.raises(brass.ValidationError, match="root"):
        writable.open("/", "w")
    assert writable.changes == {}


def test_writable_resource_reads_like_a_read_only_one(writable: WritableResource) -> None:
    assert writable.listdir("objects") == ["banana.npy", "mug.npy"]
    assert read(writable, "objects/banana.npy") == b"\x93NUMPY banana"
    with pytest.raises(brass.NotFound, match="kiwi"):
        writable.open("objects/kiwi.npy")
