"""A small virtual rig and a real calibration session recorded on it, for GUI tests that need a
fit result (the wizard's results and validation pages, re-fitting a saved session).

The session is what ``ltstudio simulate calibration`` records at 160 × 120 over a 24-sheet
sweep (5 sheets, 6 … 10, all crossing the target at both orientations): its fit meets the
ground truth within 0.1 mm and a studio on `small_rig_profile` can validate it (same camera
resolution and sheet count).
"""
from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import tomli_w

from resources import VIRTUAL_PROFILE
from tests.cli_server import run as cli_run

REPO = Path(__file__).resolve().parents[2]
WIDTH, HEIGHT, SHEET_COUNT = 160, 120, 24


def small_rig_profile(path: Path) -> Path:
    """The virtual profile at 160 × 120, a 24-sheet sweep and a fast turntable, as ``path``."""
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=WIDTH, height=HEIGHT)
    data["sheet_projector"].update(sheet_count=SHEET_COUNT)
    data["turntable"].update(speed_deg_per_s=720.0)
    path.write_text(tomli_w.dumps(data))
    return path


def record_calibration_session(folder: Path) -> Path:
    """Record the small calibration session into ``folder`` (about 15 s); return it."""
    done = cli_run(
        [sys.executable, "-m", "app", "simulate", "calibration", "--resolution",
         f"{WIDTH}x{HEIGHT}", "--sheet-count", str(SHEET_COUNT), "--sheets", "5",
         "--sheet-range", "6,10", "--out", str(folder)],
        cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return folder
