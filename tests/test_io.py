"""Atomic output (``piezo_control.io._atomic``): complete or absent, never a mix or a truncation."""

import os

import pytest

from piezo_control.io._atomic import (
    atomic_savefig,
    atomic_write_bytes,
    atomic_write_text,
    atomic_writer,
    output_folder,
)


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("old")
    atomic_write_text(p, "new ü")
    assert p.read_text(encoding="utf-8") == "new ü"
    atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a.txt", "b.bin"]


def test_failed_writer_keeps_the_old_file(tmp_path):
    p = tmp_path / "data.csv"
    p.write_text("complete old record\n")
    with pytest.raises(RuntimeError), atomic_writer(p) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".csv"
        tmp.write_text("half a rec")
        raise RuntimeError("disk full")
    assert p.read_text() == "complete old record\n"
    assert [q.name for q in tmp_path.iterdir()] == ["data.csv"]


def test_writer_needs_an_existing_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="output folder does not exist"):
        atomic_write_text(tmp_path / "no" / "x.txt", "x")


def test_atomic_savefig_writes_a_png(tmp_path):
    from matplotlib.figure import Figure

    fig = Figure()
    fig.subplots().plot([0, 1], [1, 0])
    p = atomic_savefig(fig, tmp_path / "f.png", dpi=50)
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [q.name for q in tmp_path.iterdir()] == ["f.png"]


def _write_set(folder, tag, names=("a.png", "b.json", "report.md")):
    for n in names:
        (folder / n).write_text(f"{tag} {n}")


def _contents(folder):
    return {p.name: p.read_text() for p in folder.iterdir()}


def test_output_folder_new_and_replaced(tmp_path):
    out = tmp_path / "sub" / "res"
    with output_folder(out) as tmp:
        assert tmp.parent == out.parent and tmp != out and not out.exists()
        _write_set(tmp, "v1")
    assert _contents(out) == {"a.png": "v1 a.png", "b.json": "v1 b.json",
                              "report.md": "v1 report.md"}
    inode = out.stat().st_ino
    with output_folder(out) as tmp:  # an older set of the same names is replaced whole
        _write_set(tmp, "v2")
        assert _contents(out)["a.png"] == "v1 a.png"  # untouched until the block ends
    assert _contents(out) == {"a.png": "v2 a.png", "b.json": "v2 b.json",
                              "report.md": "v2 report.md"}
    assert out.stat().st_ino != inode  # the folder itself was swapped
    assert [p.name for p in out.parent.iterdir()] == ["res"]  # no temp or backup left


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_failure_in_the_middle_keeps_the_old_set(tmp_path, exc):
    out = tmp_path / "res"
    out.mkdir()
    _write_set(out, "old")
    before = _contents(out)
    with pytest.raises(exc), output_folder(out) as tmp:
        (tmp / "a.png").write_text("new a.png")  # one file of the new set written ...
        raise exc()                               # ... then the run fails
    assert _contents(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["res"]


def test_failure_without_old_set_leaves_nothing(tmp_path):
    with pytest.raises(ValueError), output_folder(tmp_path / "res") as tmp:
        (tmp / "a.png").write_text("x")
        raise ValueError
    assert list(tmp_path.iterdir()) == []


def test_shared_folder_keeps_other_files(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "a.png").write_text("old")
    with output_folder(out) as tmp:
        _write_set(tmp, "new", names=("a.png",))
    assert _contents(out) == {"notes.txt": "mine", "a.png": "new a.png"}


def test_output_folder_refuses_a_file(tmp_path):
    f = tmp_path / "res"
    f.write_text("x")
    with pytest.raises(NotADirectoryError), output_folder(f):
        pass  # pragma: no cover


def test_commit_failure_restores_the_old_set(tmp_path, monkeypatch):
    out = tmp_path / "res"
    out.mkdir()
    _write_set(out, "old")
    real_replace = os.replace
    calls = []

    def flaky(src, dst):  # old -> backup works, new -> res fails
        calls.append((src, dst))
        if len(calls) == 2:
            raise OSError("rename failed")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", flaky)
    with pytest.raises(OSError, match="rename failed"), output_folder(out) as tmp:
        _write_set(tmp, "new")
    monkeypatch.undo()
    assert _contents(out) == {n: f"old {n}" for n in ("a.png", "b.json", "report.md")}
    assert [p.name for p in tmp_path.iterdir()] == ["res"]
