"""runtime/storage.py writes: atomic, with the umask's modes (not mkstemp's 0600), a rewritten
file's own mode kept, symlinks written through, and a file in the way of a folder named."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from hdsl.cli import main
from hdsl.runtime import storage


@pytest.fixture
def umask022():
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_new_files_and_folders_get_the_umasks_modes(tmp_path, umask022):
    storage.write_json(tmp_path / "run" / "a" / "x.json", {"a": 1})
    storage.write_text(tmp_path / "run" / "t.txt", "hi")
    storage.write_arrays(tmp_path / "run" / "cell_r1b1" / "library.npz", {"w": np.zeros(2)}, {"k": 1})
    for f in ("run/a/x.json", "run/t.txt", "run/cell_r1b1/library.npz"):
        assert mode(tmp_path / f) == 0o644, f
    for d in ("run", "run/a", "run/cell_r1b1"):
        assert mode(tmp_path / d) == 0o755, d
    os.umask(0o077)
    storage.write_text(tmp_path / "private.txt", "x")
    assert mode(tmp_path / "private.txt") == 0o600


def test_a_rewritten_file_keeps_its_mode(tmp_path, umask022):
    f = tmp_path / "x.json"
    f.write_text("{}")
    os.chmod(f, 0o664)
    storage.write_json(f, {"b": 2})
    assert mode(f) == 0o664 and storage.read_json(f) == {"b": 2}


def test_a_symlink_is_written_through(tmp_path, umask022):
    target = tmp_path / "real.json"
    target.write_text("{}")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    storage.write_json(link, {"c": 3})
    assert link.is_symlink() and storage.read_json(target) == {"c": 3}


def test_a_file_in_the_way_of_a_folder_is_named(tmp_path):
    blocker = tmp_path / "cell_r2b3"
    blocker.write_text("not a folder")
    with pytest.raises(storage.StorageError, match=f"cannot write: {blocker} is not a directory"):
        storage.write_json(blocker / "library.json", {})
    with pytest.raises(storage.StorageError, match=f"cannot write: {blocker} is not a directory"):
        storage.write_json(blocker / "deeper" / "x.json", {})
    with pytest.raises(storage.StorageError, match=f"{blocker} is not a directory"):
        storage.read_json(blocker / "library.json")
    with pytest.raises(storage.StorageError, match=f"cannot write there: {blocker} is not a directory"):
        storage.check_folder(blocker)


def test_render_into_an_existing_file_says_it_is_not_a_directory(tmp_path):
    import hdsl

    blue = hdsl.compile(sources=[("t.hdsl", "heuristic towards_target {\n    seek target\n}\n")])
    out = tmp_path / "picture.png"
    out.write_bytes(b"")
    with pytest.raises(hdsl.UserError, match=f"{out} is not a directory"):  # before, 'cannot write: File exists'
        hdsl.render(hdsl.team("towards_target", blue, reds=1), blue, out)


def test_fmt_write_keeps_the_mode_and_writes_through_a_symlink(tmp_path, umask022, capsys):
    messy = "heuristic   towards_target {\n  seek target\n}\n"
    f = tmp_path / "a.hdsl"
    f.write_text(messy)
    os.chmod(f, 0o664)
    link = tmp_path / "link.hdsl"
    real = tmp_path / "b.hdsl"
    real.write_text(messy)
    link.symlink_to(real)
    assert main(["fmt", "-w", str(f), str(link)]) == 0
    assert mode(f) == 0o664 and f.read_text() != messy
    assert link.is_symlink() and real.read_text() == f.read_text()
    new = tmp_path / "fresh" / "c.hdsl"
    from hdsl.cli._files import write_atomic

    write_atomic(new, "x\n")
    assert mode(new) == 0o644 and mode(new.parent) == 0o755


def test_a_truncated_library_is_called_a_cell_library_with_the_way_to_recover(tmp_path):
    lib = tmp_path / "stage1" / "cell_r2b3" / "library.npz"
    storage.write_arrays(lib, {"w": np.zeros(50)}, {"kind": "library"})
    lib.write_bytes(lib.read_bytes()[:100])
    with pytest.raises(storage.StorageError, match=f"{lib}: corrupt cell library .*; delete that cell's folder "
                                                   f"{lib.parent} and run again to recompute the cell"):
        storage.read_arrays(lib)


def test_a_cell_folder_replaced_by_a_file_is_refused_before_the_ga_runs(tmp_path):
    import hdsl
    from hdsl.runtime.stage1 import run_cell

    cell = tmp_path / "run" / "stage1" / "cell_r1b1"
    cell.parent.mkdir(parents=True)
    cell.write_text("a file, not the cell's folder")
    # no evaluator and no table: the check comes before either is used
    with pytest.raises(storage.StorageError, match=f"{cell}: cannot write there: {cell} is not a directory"):
        run_cell(hdsl.config("quick"), None, None, 1, 1, cell, 3)
