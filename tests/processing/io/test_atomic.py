"""Atomic writes: the target is either the old file or the complete new one, never a torn one."""
from __future__ import annotations

import pytest

from processing.io.atomic import atomic_path, atomic_write_text


def test_text_replaces_the_target_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "sub" / "preset.json"
    atomic_write_text(target, "first")
    atomic_write_text(target, "second")
    assert target.read_text() == "second"
    assert sorted(p.name for p in target.parent.iterdir()) == ["preset.json"]


def test_a_failing_writer_keeps_the_old_file(tmp_path):
    target = tmp_path / "calibration.npz"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as temporary:
            assert temporary.suffix == ".npz" and temporary.parent == tmp_path
            temporary.write_bytes(b"half")
            raise RuntimeError("disk full")
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibration.npz"]
