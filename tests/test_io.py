"""kw.io.atomic_path: an artifact replaces only an artifact of its own kind, and never deletes what it did not make."""

from __future__ import annotations

import pytest

from kw.errors import InputError
from kw.io import atomic_path, check_writable, write_json


def _folder_with_work(root):
    folder = root / "mc"
    (folder / "videos").mkdir(parents=True)
    (folder / "labels.csv").write_text("video,correct_object\na.mp4,yes\n")
    (folder / "videos" / "a.mp4").write_bytes(b"\x00video")
    return folder, sorted(p.relative_to(root) for p in folder.rglob("*"))


def _left_over(root):
    return [p.name for p in root.iterdir() if ".tmp-" in p.name or ".old-" in p.name]


def test_a_file_is_never_written_over_a_folder(tmp_path):
    folder, contents = _folder_with_work(tmp_path)
    with pytest.raises(InputError, match=r"mc: is a folder, not a file"):
        write_json(folder, {"accuracy": 1.0})
    assert sorted(p.relative_to(tmp_path) for p in folder.rglob("*")) == contents
    assert (folder / "labels.csv").read_text().endswith("a.mp4,yes\n")
    assert not _left_over(tmp_path)


def test_a_folder_is_never_written_over_a_file(tmp_path):
    (tmp_path / "notes").write_text("mine")
    with pytest.raises(InputError, match=r"notes: is a file, not a folder"):
        with atomic_path(tmp_path / "notes", is_dir=True) as tmp:
            (tmp / "x").write_text("new")
    assert (tmp_path / "notes").read_text() == "mine"
    assert not _left_over(tmp_path)


def test_a_folder_that_appears_while_a_file_is_written_is_kept(tmp_path):
    target = tmp_path / "out.json"
    with pytest.raises(InputError, match="is a folder"):
        with atomic_path(target) as tmp:
            tmp.write_text("{}")
            target.mkdir()
            (target / "kept").write_text("someone's")
    assert (target / "kept").read_text() == "someone's"
    assert not _left_over(tmp_path)


def test_the_same_kind_is_replaced_at_the_rename(tmp_path):
    write_json(tmp_path / "m.json", {"a": 1})
    write_json(tmp_path / "m.json", {"a": 2})
    assert (tmp_path / "m.json").read_text() == '{\n  "a": 2\n}\n'
    for value in ("old", "new"):  # a stage's own output folder, rewritten whole
        with atomic_path(tmp_path / "stage_out", is_dir=True) as tmp:
            (tmp / value).write_text(value)
    assert [p.name for p in (tmp_path / "stage_out").iterdir()] == ["new"]
    assert not _left_over(tmp_path)


def test_a_file_where_a_parent_folder_should_be(tmp_path):
    (tmp_path / "plain").write_text("x")
    with pytest.raises(InputError, match=r"plain/sub/m.json: cannot be written, .*plain is a file"):
        check_writable(tmp_path / "plain" / "sub" / "m.json")
    assert (tmp_path / "plain").read_text() == "x"


def _set_of(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_a_set_of_files_lands_whole_or_not_at_all(tmp_path):
    from kw.io import atomic_files

    out = tmp_path / "out"
    with atomic_files(out, ["a.json", "b.png"]) as staging:
        (staging / "a.json").write_text("first a")
        (staging / "b.png").write_bytes(b"first b")
    (out / "notes.txt").write_text("the user's")  # not ours: left alone
    before = _set_of(out)
    with pytest.raises(OSError, match="No space left"):
        with atomic_files(out, ["a.json", "b.png"]) as staging:
            (staging / "a.json").write_text("second a")  # complete
            raise OSError(28, "No space left on device")  # ... and the disk fills before b.png
    assert _set_of(out) == before and sorted(p.name for p in out.iterdir()) == ["a.json", "b.png", "notes.txt"]
    with pytest.raises(RuntimeError, match="b.png not written"):  # a writer that forgot one: nothing moves
        with atomic_files(out, ["a.json", "b.png"]) as staging:
            (staging / "a.json").write_text("third a")
    assert _set_of(out) == before
    with atomic_files(out, ["a.json", "b.png"]) as staging:
        (staging / "a.json").write_text("fourth a")
        (staging / "b.png").write_bytes(b"fourth b")
    assert _set_of(out) == {"a.json": b"fourth a", "b.png": b"fourth b", "notes.txt": b"the user's"}


def test_a_write_with_no_room_names_the_artifact(tmp_path):
    from kw.errors import disk_full

    with pytest.raises(OSError) as caught:
        with atomic_path(tmp_path / "m.json") as tmp:
            tmp.write_text("{")
            raise OSError(27, "File too large")  # what a bare write() raises at `ulimit -f`
    line = disk_full(caught.value)
    assert line == (
        f"{tmp_path / 'm.json'}: not written, the file-size limit is reached (ulimit -f) (File too "
        "large); nothing half-written was kept: free space and rerun"
    )
    assert disk_full(OSError(13, "Permission denied")) is None and not list(tmp_path.iterdir())


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_only_regular_files_are_replaced(tmp_path, kind):
    import os
    import stat

    node = tmp_path / "out.yaml"
    if kind == "fifo":
        os.mkfifo(node)
    else:  # a device node, reached through a symlink as `--output` might be
        node.symlink_to("/dev/null")
    with pytest.raises(InputError, match=r"out.yaml: is a device, FIFO or socket, not a regular file: not replaced"):
        write_json(node, {"a": 1})
    mode = os.stat(node).st_mode
    assert stat.S_ISFIFO(mode) if kind == "fifo" else (stat.S_ISCHR(mode) and node.is_symlink())
    assert not _left_over(tmp_path)
