"""The scanner calibration wizard's model, without Qt: on the virtual rig, judged against its
ground truth; the plan it records is the one `ltstudio simulate calibration` runs."""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
import tomli_w

from devices.acquisition import RunnerSettings, sessions_root
from devices.manager import DeviceManager
from devices.profile import load_profile
from devices.sim.scene import reset_scenes
from devices.workflows.calibration import (CalibrationState, CalibrationWorkflow, WizardError,
                                           parse_orientations, turntable_problem)
from devices.workflows.jobs import ThreadJobs
from devices.workflows.studio import StudioState
from processing.calibration.calibration_file import load_calibration
from processing.io.session import open_session
from resources import VIRTUAL_PROFILE


@pytest.fixture
def rig(tmp_path):
    """A connected virtual rig at 320 × 240 with a fast turntable, its studio state and jobs."""
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=320, height=240)
    data["turntable"].update(speed_deg_per_s=720.0)
    path = tmp_path / "rig.toml"
    path.write_text(tomli_w.dumps(data))
    reset_scenes()
    manager = DeviceManager(load_profile(path))
    manager.connect_all()
    jobs = ThreadJobs()
    studio = StudioState(manager)
    yield studio, jobs, tmp_path / "sessions"
    assert jobs.shutdown(10.0)
    manager.close_all()
    reset_scenes()


def record(signal):
    seen = []
    signal.connect(lambda *args: seen.append(args))
    return seen


def test_orientations_and_turntable_checks():
    assert parse_orientations("0, 180") == [0.0, 180.0]
    for bad in ("0", "a,b", "0,nan"):
        with pytest.raises(WizardError):
            parse_orientations(bad)
    records = [{"metadata": {"role": "target", "angle_index": 1,
                             "camera_extra": {"turntable_angle_rad": math.radians(170.0)}}}]
    assert "did not reach 180°" in turntable_problem(records, [0.0, math.pi])
    assert turntable_problem(records, [0.0, math.radians(170.05)]) is None


def test_the_wizard_captures_fits_saves_and_shares_the_calibration(rig, tmp_path):
    studio, jobs, sessions = rig
    model = CalibrationWorkflow(studio, jobs, sessions_root=str(sessions))
    states = record(model.state_changed)
    shared = record(studio.calibration_changed)
    model.mount_target()
    jobs.wait_until(lambda: model.state is CalibrationState.LIVE, 30)
    assert model.live_running
    grids = record(model.grid_detected)
    jobs.wait_until(lambda: model.live.get()[1] is not None, 30)
    model.detect_latest_grid()
    jobs.wait_until(lambda: bool(grids), 30)
    assert grids[-1][1] == "grid found: 42 points"

    model.settings.sheets = 12
    run = model.start_capture()
    assert run is not None and model.state is CalibrationState.CAPTURING
    assert not model.live_running, "the plan took the camera from the live view"
    jobs.wait_until(lambda: model.state not in (CalibrationState.CAPTURING,
                                                CalibrationState.FITTING), 240)
    assert model.state is CalibrationState.RESULTS, model.report
    session = open_session(model.session)
    # the user's sessions folder (the test's: $LTSTUDIO_SESSIONS_DIR), never a temporary one
    assert session.path.parent == sessions_root(str(sessions))
    assert session.path.name.startswith("calibration-")
    assert session.plan["name"] == "calibration_captures"
    assert session.plan["params"]["probe_sheets"] == 16
    probe = session.plan["sheet_probe"]
    sheets = sorted({r["metadata"]["sheet"] for r in session.frame_records
                     if r["metadata"]["role"] == "sheet"})
    assert sheets[0] == probe["first_sheet"] and sheets[-1] == probe["last_sheet"]
    assert session.settings == RunnerSettings().to_json()
    truth = model.report["ground_truth"]
    assert model.report["sheets"] >= 10
    assert truth["ray_error_mm"] <= 0.05 and truth["triangulation_error_mm"] <= 0.05

    out = tmp_path / "calib.npz"
    model.accept(out)
    jobs.wait_until(lambda: model.state is CalibrationState.SAVED, 30)
    saved = load_calibration(out, expected_resolution=(320, 240))
    np.testing.assert_array_equal(saved.rays.direction, model.fit.calibration.rays.direction)
    assert studio.calibration.path == out and shared[-1][0].path == out
    assert [s[0] for s in states][:2] == [CalibrationState.MOUNTING, CalibrationState.SETUP]


def test_the_wizard_records_the_plan_simulate_calibration_runs(rig):
    """Same spec and params as the command line's (apart from the chosen range's origin)."""
    import argparse
    studio, jobs, sessions = rig
    model = CalibrationWorkflow(studio, jobs, sessions_root=str(sessions))
    spec = model.capture_spec()
    from processing.calibration.targets import definition_from_rig_target
    from processing.rig.target import CalibrationTarget
    target = definition_from_rig_target(CalibrationTarget(kind="dots").to_json()).to_json()
    assert spec == {"name": "calibration_captures",
                    "params": {"sheets": 12, "sheet_count": 256,
                               "angles_rad": [0.0, math.pi], "probe_sheets": 16,
                               "target": target, "mode": "surface"}}
    del argparse


def test_capture_refusals_say_what_to_do(rig):
    studio, jobs, sessions = rig
    model = CalibrationWorkflow(studio, jobs, sessions_root=str(sessions))
    failures = record(model.failed)
    model.settings.orientations_deg = [0.0]
    assert model.start_capture() is None
    assert "at least two orientations" in failures[-1][1]
    model.settings.orientations_deg = [0.0, 180.0]
    model.settings.auto_range, model.settings.sheets = False, 300
    assert model.start_capture() is None and "exceeds the sheets" in failures[-1][1]
    assert model.state is CalibrationState.SETUP
    model.accept("x.npz")
    assert "nothing to save" in failures[-1][1]


def test_an_interrupted_capture_resumes_in_the_same_session(rig):
    studio, jobs, sessions = rig
    model = CalibrationWorkflow(studio, jobs, sessions_root=str(sessions))
    model.mount_target()
    jobs.wait_until(lambda: model.live_running, 30)
    model.settings.sheets = 12
    run = model.start_capture()
    jobs.wait_until(lambda: run.latest_frame.get()[0] >= 20, 120)   # inside the probe
    model.cancel_capture()
    jobs.wait_until(lambda: model.state is CalibrationState.INTERRUPTED, 60)
    assert model.can_resume
    partial = open_session(model.session)
    assert not partial.complete and "sheet_probe" not in partial.plan
    model.resume_capture()
    jobs.wait_until(lambda: model.state in (CalibrationState.RESULTS, CalibrationState.SETUP),
                    240)
    assert model.state is CalibrationState.RESULTS
    done = open_session(model.session)
    assert done.complete and done.frames_written == 2 * (1 + 16) + 2 * (1 + 12)
    assert [r["frame"] for r in done.frame_records] == list(range(done.frames_written))
    assert model.report["ground_truth"]["triangulation_error_mm"] <= 0.05
