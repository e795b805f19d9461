"""``ltstudio calibrate scanner``: bad sessions give a one-line reason (exit 2) and no file.

The sessions are written directly (frames + step-log metadata like the calibration_captures
plan), so each fault is exactly the one named; the full virtual-rig run is in the GUI wizard
test and the measured figures in the README."""
from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from processing.io.session import SessionWriter
from tests.cli_server import run as cli_run

TARGET = {"name": "rig-dots", "kind": "dots", "rows": 6, "cols": 7, "pitch_mm": 10.0,
          "dot_diameter_mm": 4.0, "mount": {"centre_height_mm": 31.0, "offset_z_mm": -30.0,
                                            "thickness_mm": 3.0}}


def dot_image(shape=(240, 320), level=3000, dark=200):
    """A 7 × 6 grid of dark dots on a bright plate (12-bit)."""
    image = np.full(shape, level, np.uint16)
    vv, uu = np.mgrid[0:shape[0], 0:shape[1]]
    for r in range(6):
        for c in range(7):
            cu, cv = 70 + 30 * c, 45 + 30 * r
            image[(uu - cu) ** 2 + (vv - cv) ** 2 <= 8 ** 2] = dark
    return image


def write_session(path, frames, *, camera=(320, 240)):
    """frames: list of (image, metadata)."""
    profile = {"camera": {"plugin": "sim-camera", "url": "sim://rig", "width": camera[0],
                          "height": camera[1]}}
    writer = SessionWriter.create(path, profile=profile,
                                  plan={"name": "calibration_captures", "params": {},
                                        "target": TARGET}, capacity=len(frames))
    for step, (image, meta) in enumerate(frames):
        writer.append_frame(image, step_index=step,
                            metadata={**meta, "camera_extra": {"bit_depth": 12}})
    writer.finish(len(frames))
    writer.close()


def target_meta(index, angle_deg):
    return {"role": "target", "angle_index": index, "angle_rad": math.radians(angle_deg)}


def sheet_meta(index, angle_deg, sheet):
    return {"role": "sheet", "angle_index": index, "angle_rad": math.radians(angle_deg),
            "sheet": sheet}


def run(*args):
    return cli_run([sys.executable, "-m", "app", "calibrate", "scanner", *map(str, args)],
                   capture_output=True, text=True, timeout=120)


CASES = {
    "all dark": ([(np.full((240, 320), 5, np.uint16), target_meta(0, 0)),
                  (np.full((240, 320), 5, np.uint16), target_meta(1, 180))], "too dark"),
    "saturated": ([(np.full((240, 320), 4095, np.uint16), target_meta(0, 0)),
                   (dot_image(), target_meta(1, 180))], "saturated"),
    "no target": ([(np.random.default_rng(0).integers(100, 3000, (240, 320)).astype(np.uint16),
                    target_meta(0, 0)),
                   (dot_image(), target_meta(1, 180))], "target not found"),
    "one orientation": ([(dot_image(), target_meta(0, 0)),
                         (np.full((240, 320), 100, np.uint16), sheet_meta(0, 0, 10))],
                        "only one orientation"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_sessions_give_one_line_reasons_and_write_nothing(tmp_path, case):
    frames, reason = CASES[case]
    write_session(tmp_path / "s", frames)
    out = tmp_path / "calib.npz"
    result = run(tmp_path / "s", "--out", out)
    assert result.returncode == 2, result.stderr
    message = result.stderr.strip()
    assert reason in message and "\n" not in message, message
    assert not out.exists()
    assert not list(tmp_path.glob(".calib.npz.*"))   # no temporary left either


def test_mismatched_resolution_is_refused(tmp_path):
    write_session(tmp_path / "s", [(dot_image(), target_meta(0, 0)),
                                   (dot_image(), target_meta(1, 180))], camera=(640, 480))
    result = run(tmp_path / "s", "--out", tmp_path / "c.npz", "--json")
    assert result.returncode == 2
    assert "mismatched resolution" in result.stderr and "640×480" in result.stderr
    assert not (tmp_path / "c.npz").exists()
