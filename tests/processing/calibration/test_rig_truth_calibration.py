"""The calibration built from the virtual rig's true geometry (`tests.calibrations.
write_rig_truth_calibration`) against the rig itself.

Independent truth: points at random depths on the true viewing rays in the liquid; their sheet
index from the projector's own inversion (`GalvoProjector.sheet_coordinates`, the galvo angle
mapped to t as the sim projector does). What the file triangulates for (u, v, t) must be the
point, ≪ 0.01 mm — the calibration GUI and workflow tests use it in place of a volume-mode
calibration run (minutes of rendering).
"""
from __future__ import annotations

import numpy as np
import pytest

from devices.sim.sheet_projector import SimSheetProjector
from devices.workflows.scan_results import scan_calibration_problem
from processing.calibration.calibration_file import load_calibration
from processing.calibration.triangulation import triangulate
from processing.rig.description import RigGeometry, load_rig
from processing.rig.ground_truth import true_viewing_rays
from tests.calibrations import rig_sheet_galvo_rad, write_rig_truth_calibration

WIDTH, HEIGHT, SHEETS = 160, 120, 48


def _liquid_points(calibration, geometry, galvo_range_deg, count=4000, seed=0):
    """(u, v), true points and their true sheet index t, inside the calibrated volume."""
    origin, direction = true_viewing_rays(geometry)
    rng = np.random.default_rng(seed)
    vv, uu = np.nonzero(calibration.rays.calibrated)
    pick = rng.choice(len(vv), count)
    u, v = uu[pick], vv[pick]
    volume = calibration.volume_bounds_mm
    z = rng.uniform(volume[0, 2], volume[1, 2], count)
    s = (z - origin[v, u, 2]) / direction[v, u, 2]
    points = origin[v, u] + s[:, None] * direction[v, u]
    sheet = geometry.projector.sheet_coordinates(points, geometry.n_liquid)
    first, last = np.radians(galvo_range_deg)
    t = (sheet.galvo_rad - first) / (last - first) * (SHEETS - 1)
    lit = (sheet.valid & (t >= 0) & (t <= SHEETS - 1)
           & (np.abs(sheet.fan_rad) <= geometry.projector.fan_half_angle_rad)
           & ((points >= volume[0]) & (points <= volume[1])).all(axis=1))
    return u[lit], v[lit], points[lit], t[lit]


@pytest.mark.parametrize("mode, galvo_range_deg, terms, bound_mm",
                         [("volume", (-10.0, 10.0), "eq3.4", 0.005),
                          ("volume", (-4.0, 6.0), "eq3.4", 0.005),
                          ("surface", (-10.0, 10.0), "cubic", 0.02)])
def test_the_truth_calibration_triangulates_the_rigs_true_points(tmp_path, mode,
                                                                 galvo_range_deg, terms,
                                                                 bound_mm):
    rig = load_rig()
    path = write_rig_truth_calibration(tmp_path / "truth.npz", rig, WIDTH, HEIGHT, mode, SHEETS,
                                       galvo_range_deg=galvo_range_deg, terms=terms)
    calibration = load_calibration(path)
    geometry = RigGeometry(rig, WIDTH, HEIGHT, mode)
    u, v, truth, t = _liquid_points(calibration, geometry, galvo_range_deg)
    assert len(t) > 1000 and np.ptp(t) > 0.7 * (SHEETS - 1)   # most of the sweep is sampled
    found = triangulate(calibration.rays, calibration.sheets, u, v, t,
                        volume=calibration.volume_bounds_mm)
    error = np.linalg.norm(found - truth, axis=1)
    found_fraction = np.isfinite(error).mean()
    error = error[np.isfinite(error)]
    rms = np.sqrt(np.mean(error ** 2))
    if mode == "volume":                    # the scan's mode: every point, ≪ 0.01 mm
        assert found_fraction == 1.0 and rms < 0.001 and error.max() < bound_mm
    else:                                   # the wider fan through the front wall
        assert found_fraction > 0.99 and rms < bound_mm / 2 and error.max() < bound_mm * 5


def test_the_truth_calibration_says_what_it_fits(tmp_path):
    path = write_rig_truth_calibration(tmp_path / "truth.npz", None, WIDTH, HEIGHT, "volume",
                                       SHEETS, metadata={"note": "test"})
    calibration = load_calibration(path)
    meta = calibration.metadata
    assert (meta["mode"], meta["sheet_count"], meta["camera_resolution"], meta["note"]) == \
        ("volume", SHEETS, [WIDTH, HEIGHT], "test")
    assert calibration.resolution == (WIDTH, HEIGHT)
    # the rays are the true rays (pixels whose view enters the liquid: all of them here)
    origin, direction = true_viewing_rays(RigGeometry(load_rig(), WIDTH, HEIGHT, "volume"))
    assert calibration.rays.calibrated.all()
    np.testing.assert_allclose(calibration.rays.direction, direction, atol=1e-12)
    rel = calibration.rays.origin - origin
    np.testing.assert_allclose(np.linalg.norm(np.cross(rel, direction), axis=-1), 0, atol=1e-9)
    # the sheet index ↔ galvo angle map is the sim projector's
    projector = SimSheetProjector(sheet_count=SHEETS)
    np.testing.assert_allclose(rig_sheet_galvo_rad(SHEETS),
                               [projector.sheet_to_angle_rad(k) for k in range(SHEETS)])
    # the scan's check accepts it for a volume scan of this camera and sweep, and only that
    assert scan_calibration_problem(calibration, resolution=(WIDTH, HEIGHT),
                                    sheet_count=SHEETS, mode="volume") is None
    assert "surface" in scan_calibration_problem(calibration, resolution=(WIDTH, HEIGHT),
                                                 sheet_count=SHEETS, mode="surface")
    assert scan_calibration_problem(calibration, resolution=(320, 240), sheet_count=SHEETS,
                                    mode="volume") is not None
