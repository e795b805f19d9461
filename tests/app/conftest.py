"""Fixtures of the command-line tests: the default virtual-rig calibration, recorded once."""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.cli_server import popen as cli_popen, run as cli_run

REPO = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class DefaultCalibration:
    """``ltstudio simulate calibration`` with its defaults (640 × 480, dots target at 0° and
    180°, 12 sheets each, range from the probe) and ``calibrate scanner`` on that session."""

    session: Path
    simulated: dict                # simulate calibration --json
    report: dict                   # calibrate scanner --json
    calibration: Path


class PendingCalibration:
    """The default calibration, recorded in a child process started at once; `result` waits
    for it (so a test can record its own sessions meanwhile) and fits it the first time."""

    def __init__(self, folder: Path):
        self.folder = folder
        self._child = cli_popen(
            [sys.executable, "-m", "app", "simulate", "calibration",
             "--out", str(folder / "session"), "--json"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self._result: DefaultCalibration | None = None

    def result(self) -> DefaultCalibration:
        if self._result is None:
            out, err = self._child.communicate(timeout=1200)
            assert self._child.returncode == 0, f"simulate calibration: {err[-2000:]}"
            calibration = self.folder / "calib.npz"
            done = cli_run(
                [sys.executable, "-m", "app", "calibrate", "scanner", str(self.folder / "session"),
                 "--out", str(calibration), "--json"],
                cwd=REPO, capture_output=True, text=True, timeout=1200)
            assert done.returncode == 0, f"calibrate scanner: {done.stderr[-2000:]}"
            self._result = DefaultCalibration(self.folder / "session", json.loads(out),
                                              json.loads(done.stdout), calibration)
        return self._result

    def stop(self) -> None:
        if self._child.poll() is None:        # never leave a child running after the tests
            self._child.kill()
            self._child.communicate()


@pytest.fixture(scope="session")
def default_calibration(tmp_path_factory):
    """The default virtual-rig calibration, shared read-only by the tests that check it (the
    probe, the ground-truth bars) and use it (the end-to-end scans); about 2 minutes."""
    pending = PendingCalibration(tmp_path_factory.mktemp("default-calibration"))
    yield pending
    pending.stop()
