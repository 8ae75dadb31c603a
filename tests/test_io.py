"""Atomic writes: complete files with the usual permissions, nothing left behind on failure."""

import os
import stat

import pytest

from plir_twin.io import write_text_atomic


def test_atomic_write_gives_the_usual_mode_and_leaves_no_temporary(tmp_path):
    path = write_text_atomic(tmp_path / "a" / "out.txt", "hello\n")
    assert path.read_text() == "hello\n"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask  # readable like any other output, not 0600
    assert [p.name for p in path.parent.iterdir()] == ["out.txt"]


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = write_text_atomic(tmp_path / "out.txt", "old\n")

    class Boom(str):
        def encode(self, *a):
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        write_text_atomic(path, Boom("new"))
    assert path.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]
