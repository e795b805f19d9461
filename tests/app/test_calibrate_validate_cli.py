"""`ltstudio calibrate validate`: a calibration's check on the built-in sphere.

It scans the sphere and fits it: a small radius error and RMS for the calibration, clearly
worse for one whose sheets are shifted. (The default calibration itself — the probe's sheet
range and the ground-truth bars — is checked in test_end_to_end_surface.py, which scans with
it.)
"""
from __future__ import annotations

import dataclasses
import json
import sys

import numpy as np
import pytest

from processing.calibration.calibration_file import load_calibration
from processing.calibration.validation import fit_sphere, validate_scan_session
from tests.cli_server import run as cli_run


def run(*args, timeout=240):
    done = cli_run([sys.executable, "-m", "app", *map(str, args)], capture_output=True,
                   text=True, timeout=timeout)
    return done


def shifted_sheets(calibration, shift):
    """The calibration with every sheet moved to where sheet t + shift is."""
    sheets = calibration.sheets
    width = sheets.coefficients.shape[1]
    shifted = np.array([np.pad(c := np.polyval(np.poly1d(row), np.poly1d([1.0, shift])).coeffs,
                               (width - len(c), 0)) for row in sheets.coefficients])
    model = dataclasses.replace(sheets, coefficients=shifted)
    t = np.array([40.0, 90.0])
    np.testing.assert_allclose(model.evaluate(5.0, 30.0, t), sheets.evaluate(5.0, 30.0, t + shift))
    return dataclasses.replace(calibration, sheets=model)


@pytest.fixture(scope="module")
def small_calibration(tmp_path_factory):
    """A 320 × 240 calibration over a 128-sheet sweep (fast to scan)."""
    base = tmp_path_factory.mktemp("small")
    session, calib = base / "session", base / "calib.npz"
    done = run("simulate", "calibration", "--resolution", "320x240", "--sheet-count", "128",
               "--out", session)
    assert done.returncode == 0, done.stderr[-2000:]
    done = run("calibrate", "scanner", session, "--out", calib, "--no-baseline")
    assert done.returncode == 0, done.stderr[-2000:]
    assert load_calibration(calib).metadata["sheet_count"] == 128
    return base, calib


def test_validation_on_the_sphere_is_small_and_a_wrong_calibration_is_clearly_worse(
        small_calibration):
    base, calib = small_calibration
    scan = base / "scan"
    done = run("calibrate", "validate", "--calibration", calib, "--keep-scan", scan, "--json")
    assert done.returncode == 0, done.stderr[-2000:]
    good = json.loads(done.stdout)
    assert good["true_radius_mm"] == 20.0
    # 320 × 240 px, 128 sheets: ~0.5 mm pixels and sheet spacing (640 × 480, 256 sheets:
    # radius error −0.006 mm, RMS 0.07 mm; see the README)
    assert abs(good["radius_error_mm"]) <= 0.1
    assert good["rms_mm"] <= 0.4
    assert good["points"] > 5000
    # sheets shifted by 4 of 128 indices (≈ 0.6°): the sphere comes out clearly the wrong size
    bad = validate_scan_session(scan, shifted_sheets(load_calibration(calib), 4.0))
    assert bad["true_radius_mm"] == 20.0              # from the simulated session's truth
    assert abs(bad["radius_error_mm"]) >= 0.15
    assert abs(bad["radius_error_mm"]) >= 3 * max(abs(good["radius_error_mm"]), 0.02)


def test_validate_refuses_a_bad_calibration_file_in_one_line(tmp_path):
    path = tmp_path / "x.npz"
    path.write_bytes(b"not a calibration")
    done = run("calibrate", "validate", "--calibration", path)
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1


def test_fit_sphere_recovers_a_noisy_partial_sphere():
    rng = np.random.default_rng(3)
    direction = rng.normal(size=(5000, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    direction = direction[direction[:, 2] < -0.2]          # the cap a camera sees
    centre, radius = np.array([3.0, 31.0, -2.0]), 20.0
    points = centre + radius * direction + rng.normal(scale=0.05, size=direction.shape)
    points[:20] += 5.0                                     # strays
    fit = fit_sphere(points)
    np.testing.assert_allclose(fit.centre, centre, atol=0.02)
    assert abs(fit.radius_mm - radius) < 0.02
    assert 0.04 < fit.rms_mm < 0.06
    assert fit.inliers <= len(points) - 15       # most strays left out
