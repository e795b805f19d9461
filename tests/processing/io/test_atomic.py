"""Atomic writes: the target is either the old file or the complete new one, never a torn one."""
from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

import pytest

from processing.io.atomic import WriteError, atomic_path, atomic_write_text, check_writable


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


@pytest.fixture
def umask():
    """Set the process umask for one test (restored afterwards)."""
    previous = os.umask(0o022)
    os.umask(previous)
    yield os.umask
    os.umask(previous)


def _written_by_the_studio(folder):
    """Every kind of file the studio saves: text, mesh, calibration, ground truth, preset,
    actuator profile."""
    import numpy as np

    from processing.calibration.calibration_file import ScannerCalibration, save_calibration
    from processing.calibration.rays import RayField
    from processing.calibration.sheets import SheetModel
    from processing.mesh.export import write_depth_tiff, write_mesh
    from processing.rig.ground_truth import write_ground_truth_mesh
    from processing.rig.scene import SceneSetup
    from processing.waves.actuators import load_actuator, save_actuator
    from processing.waves.presets import write_preset

    rays = RayField(np.zeros((2, 3, 3)), np.broadcast_to([0.0, 0.0, 1.0], (2, 3, 3)).copy(),
                    np.zeros((2, 3)), np.full((2, 3), 2))
    sheets = SheetModel(np.array([[0, 0]]), np.array([[1.0, 0.0]]), "plane-t1")
    yield atomic_write_text(folder / "notes.txt", "x")
    yield write_mesh(folder / "mesh.ply", np.eye(3), np.array([[0, 1, 2]]))
    yield write_depth_tiff(folder / "depth.tif", np.zeros((2, 3)))
    yield save_calibration(folder / "calib.npz", ScannerCalibration(
        rays, sheets, np.array([[-1.0, -1, -1], [1, 1, 1]])))
    yield write_ground_truth_mesh(folder, SceneSetup(object="die", size_mm=10.0))
    yield write_preset(folder / "preset.json", {"alpha_x": 0.1, "alpha_y": 0.1, "terms": 3,
                                                "level": 0.5})
    yield save_actuator(load_actuator("small"), folder / "small.toml")


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002, 0o277])
def test_saved_files_get_the_permissions_of_the_umask(tmp_path, umask, mask):
    umask(mask)
    for path in _written_by_the_studio(tmp_path / "out"):
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask, path.name
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("where", ["proc", "under-a-file", "a-folder"])
def test_an_unwritable_target_is_a_write_error_naming_it(tmp_path, where):
    (tmp_path / "a-file").write_text("x")
    (tmp_path / "a-folder").mkdir()
    target = {"proc": Path("/proc/x/y/out.ply"), "under-a-file": tmp_path / "a-file" / "out",
              "a-folder": tmp_path / "a-folder"}[where]
    before = sorted(tmp_path.rglob("*"))
    for attempt in (check_writable, lambda path: atomic_write_text(path, "x")):
        with pytest.raises(WriteError) as refused:
            attempt(target)
        assert str(refused.value).startswith(f"{target}: ") and "\n" not in str(refused.value)
    assert sorted(tmp_path.rglob("*")) == before


def test_a_failed_write_removes_the_folders_it_made(tmp_path):
    target = tmp_path / "new" / "deeper" / "mesh.ply"
    with pytest.raises(WriteError, match=r"mesh.ply: cannot write \(No space left on device\)"):
        with atomic_path(target) as temporary:
            assert temporary.parent == target.parent and temporary.parent.is_dir()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert list(tmp_path.iterdir()) == []
    check_writable(target)                       # possible, and it creates nothing
    assert list(tmp_path.iterdir()) == []
