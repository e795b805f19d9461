"""One orientation's sweep of a session read into a stack, through the session reader: the
frames of that orientation in sheet order, its angle and sheets, and damaged or unusable
sessions refused with the frame or the reason."""
from __future__ import annotations

import math

import numpy as np
import pytest

from processing.calibration.calibration_file import ScannerCalibration
from processing.calibration.compatibility import CalibrationMismatch
from processing.calibration.rays import RayField
from processing.calibration.sheets import SheetModel
from processing.io.session import FrameDamaged, FrameMissing, SessionWriter, open_session
from processing.mesh.depth_points import triangulate_depth
from processing.mesh.session_sweep import SweepError, load_sweep
from processing.spacetime import DetectionParams, detect_surface
from processing.spacetime.synthetic import synthetic_stack

SHAPE, FRAMES = (24, 32), 20
ANGLES = (0.0, math.radians(120.0))


@pytest.fixture(scope="module")
def sweeps():
    """Two sweeps (a sphere, a plane) of 20 sheets each."""
    return [synthetic_stack(SHAPE, FRAMES, kind=kind, seed=2)[0] for kind in ("sphere", "plane")]


def write_interleaved(path, sweeps, *, sheet_count=20):
    """The two orientations' frames interleaved (0°, 120°, 0°, …), sheets in reverse order."""
    writer = SessionWriter.create(path, profile={"sheet_projector": {"sheet_count": sheet_count}},
                                  plan={"name": "sweep", "params": {}}, capacity=2 * FRAMES)
    step = 0
    for sheet in reversed(range(FRAMES)):
        for angle, frames in zip(ANGLES, sweeps):
            writer.append_frame(frames[sheet], step_index=step,
                                metadata={"sheet": sheet, "angle_rad": angle})
            step += 1
    writer.finish(step)
    writer.close()


def test_each_orientation_is_read_in_sheet_order_with_its_angle(tmp_path, sweeps):
    write_interleaved(tmp_path / "s", sweeps)
    params = DetectionParams()
    for orientation, frames in enumerate(sweeps):
        loaded = load_sweep(tmp_path / "s", orientation, params)
        try:
            np.testing.assert_array_equal(loaded.stack.data, frames)
            np.testing.assert_array_equal(loaded.stack.result.depth,
                                          detect_surface(frames, params).depth)
        finally:
            loaded.stack.close()
        sweep = loaded.sweep
        assert sweep.orientation == orientation
        assert sweep.angle_rad == pytest.approx(ANGLES[orientation], abs=1e-9)
        assert sweep.orientations_deg == pytest.approx((0.0, 120.0))
        np.testing.assert_array_equal(sweep.sheets, np.arange(FRAMES))
        assert sweep.sheet_count == 20 and sweep.session == tmp_path / "s"


@pytest.mark.parametrize("damage", ["missing", "corrupt"])
def test_a_damaged_frame_stops_the_load_naming_it(tmp_path, sweeps, damage):
    write_interleaved(tmp_path / "s", sweeps)
    reader = open_session(tmp_path / "s")
    chunk = reader.chunk_path(9)
    if damage == "missing":
        chunk.unlink()
    else:
        chunk.write_bytes(chunk.read_bytes()[:-4] + b"\0\0\0\0")
    error = FrameMissing if damage == "missing" else FrameDamaged
    with pytest.raises(error, match="frame 9") as raised:
        load_sweep(tmp_path / "s", 1, DetectionParams())        # frame 9 is at 120°
    assert raised.value.frame == 9
    load_sweep(tmp_path / "s", 0, None).stack.close()          # the other orientation loads


def test_sessions_without_a_usable_sweep_are_refused_with_the_reason(tmp_path, sweeps):
    write_interleaved(tmp_path / "s", sweeps)
    with pytest.raises(SweepError, match=r"orientation 2 does not exist \(2 in the session\)"):
        load_sweep(tmp_path / "s", 2, None)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SweepError, match=str(tmp_path / "empty")):
        load_sweep(tmp_path / "empty", 0, None)
    writer = SessionWriter.create(tmp_path / "count", profile={}, plan={"name": "count"},
                                  capacity=3)
    for step in range(3):
        writer.append_frame(sweeps[0][step], step_index=step, metadata={})
    writer.finish(3)
    writer.close()
    with pytest.raises(SweepError, match="not a laser sweep"):
        load_sweep(tmp_path / "count", 0, None)


def test_triangulation_refuses_a_calibration_of_another_sweep_length():
    height, width = SHAPE
    v, u = np.mgrid[0:height, 0:width].astype(float)
    origin = np.stack([u, v, np.zeros_like(u)], axis=-1)
    direction = np.zeros_like(origin)
    direction[..., 2] = 1.0
    calibration = ScannerCalibration(
        RayField(origin, direction, np.zeros(SHAPE), np.full(SHAPE, 2, np.int64)),
        SheetModel(np.array([[0, 0]]), np.array([[2.0, 1.0]]), "plane-t1"),
        np.array([[-1.0, -1.0, -1.0], [100.0, 100.0, 100.0]]), {"sheet_count": 20})
    depth = np.full(SHAPE, np.nan)
    depth[3, 4] = 5.5
    points = triangulate_depth(calibration, depth, np.arange(FRAMES) * 1.0, 0.0, sheet_count=20)
    np.testing.assert_allclose(points, [[4.0, 3.0, 2.0 * 5.5 + 1.0]])       # z = 2 t + 1
    with pytest.raises(CalibrationMismatch, match="20-sheet sweep .* 40 sheets"):
        triangulate_depth(calibration, depth, np.arange(FRAMES) * 1.0, 0.0, sheet_count=40)


@pytest.mark.parametrize("recorded_mode", ["volume", None])
def test_the_sweep_carries_the_sessions_scan_mode_and_a_surface_calibration_refuses_a_volume_scan(
        tmp_path, sweeps, recorded_mode):
    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.compatibility import calibration_mismatch
    from tests.calibrations import write_orthographic_calibration

    camera = {"mode": recorded_mode} if recorded_mode else {}
    writer = SessionWriter.create(tmp_path / "s", profile={"camera": camera},
                                  plan={"name": "sweep", "params": {}}, capacity=FRAMES)
    for sheet in range(FRAMES):
        writer.append_frame(sweeps[0][sheet], step_index=sheet, metadata={"sheet": sheet})
    writer.finish(FRAMES)
    writer.close()
    loaded = load_sweep(tmp_path / "s", 0, None)
    loaded.stack.close()
    assert loaded.sweep.mode == recorded_mode
    calibration = load_calibration(write_orthographic_calibration(
        tmp_path / "c.npz", SHAPE[1], SHAPE[0]))           # no mode key: a surface calibration
    problem = calibration_mismatch(calibration, resolution=(SHAPE[1], SHAPE[0]),
                                   mode=loaded.sweep.mode)
    if recorded_mode == "volume":
        assert problem is not None and "surface-mode calibration" in problem \
            and "volume-mode scan" in problem
    else:
        assert problem is None         # the session does not say: nothing to refuse
