"""The calibration wizard's model in volume mode, without Qt: the scan-mode choice picks the
defaults `ltstudio simulate calibration --mode` uses, mounts the target in that mode's scene on
the virtual rig, and the fit stores the mode in the calibration (judged against the rig's
ground truth); on a bench it says what to set up and the mode is still recorded."""
from __future__ import annotations

import math

import pytest

from devices.acquisition import start_session
from devices.sim.scene import reset_scenes
from devices.workflows.calibration import CalibrationState, CalibrationWorkflow
from devices.workflows.studio import StudioState
from processing.calibration.calibration_file import load_calibration
from processing.calibration.compatibility import calibration_mismatch, session_mode
from processing.io.session import open_session

TIMEOUT_S = 180.0
#: The volume-mode calibration of commit 857d20b: two plates per side, 20 ms exposure.
VOLUME_ORIENTATIONS_DEG = [340.0, 320.0, 160.0, 140.0]
VOLUME_EXPOSURE_S = 0.02


@pytest.fixture
def small(small_rig):
    reset_scenes()
    yield small_rig()
    reset_scenes()


def record(signal):
    seen = []
    signal.connect(lambda *args: seen.append(args))
    return seen


class _Planned(Exception):
    """Raised by the stand-in for the simulation: the command line's plan, not run."""


def command_line_params(monkeypatch, tmp_path, mode: str) -> dict:
    """The plan parameters ``ltstudio simulate calibration --mode MODE`` would run."""
    import app.commands.simulate as simulate
    from app.cli import main

    def planned(out, plan_name, params, *args):
        raise _Planned(params)

    monkeypatch.setattr(simulate, "run_simulation", planned)
    with pytest.raises(_Planned) as caught:
        main(["simulate", "calibration", "--mode", mode, "--resolution", "160x120",
              "--out", str(tmp_path / f"cli-{mode}")])
    return caught.value.args[0]


def test_the_mode_picks_the_command_lines_defaults(small, monkeypatch, tmp_path):
    studio, jobs = small
    model = CalibrationWorkflow(studio, jobs, sessions_root=str(tmp_path / "sessions"))
    failures = record(model.failed)
    assert model.settings.mode == "surface"
    for mode, orientations, exposure in (("volume", VOLUME_ORIENTATIONS_DEG, VOLUME_EXPOSURE_S),
                                         ("surface", [0.0, 180.0], None)):
        assert model.choose_mode(mode)
        settings = model.settings
        assert (settings.mode, settings.orientations_deg, settings.exposure_s) == \
            (mode, orientations, exposure)
        wizard = model.capture_spec()["params"]
        cli = command_line_params(monkeypatch, tmp_path, mode)
        assert wizard["mode"] == cli["mode"] == mode
        assert wizard.get("exposure_s") == cli.get("exposure_s") == exposure
        assert wizard["angles_rad"] == pytest.approx(cli["angles_rad"])
        assert wizard["angles_rad"] == pytest.approx([math.radians(a) for a in orientations])
        assert set(wizard) == set(cli)               # nothing else differs in kind
    assert not model.choose_mode("glass")
    assert "scan mode must be one of surface, volume" in failures[-1][1]
    assert model.settings.mode == "surface"


def test_a_volume_mode_run_gives_a_volume_calibration(small, tmp_path):
    """Mount → capture → fit → save at 160 × 120, 6 sheets per orientation (about 40 s)."""
    studio, jobs = small
    model = CalibrationWorkflow(studio, jobs, sessions_root=str(tmp_path / "sessions"))
    messages = record(model.message)
    assert model.choose_mode("volume")
    model.settings.sheets = 6
    model.mount_target()
    jobs.wait_until(lambda: model.state is CalibrationState.LIVE, TIMEOUT_S)
    setup = studio.virtual_rig.setup()
    assert setup.mode == "volume" and setup.target is not None and setup.target.kind == "dots"
    assert any("volume mode (projector through the side wall, index-matched liquid)" in m[0]
               for m in messages)
    assert model.start_capture() is not None
    jobs.wait_until(lambda: model.state not in (CalibrationState.CAPTURING,
                                                CalibrationState.FITTING), TIMEOUT_S)
    assert model.state is CalibrationState.RESULTS, messages[-1]
    session = open_session(model.session)
    assert session_mode(session.attributes) == "volume"
    assert session.attributes["ground_truth"]["geometry"]["mode"] == "volume"
    assert session.plan["params"]["mode"] == "volume"
    exposures = {r["metadata"]["exposure_s"] for r in session.frame_records}
    assert exposures == {VOLUME_EXPOSURE_S}                 # every frame at the mode's 20 ms
    reached = sorted({round(math.degrees(r["metadata"]["camera_extra"]["turntable_angle_rad"])
                            % 360) for r in session.frame_records})
    assert reached == sorted(int(a) for a in VOLUME_ORIENTATIONS_DEG)
    calibration = model.fit.calibration
    assert calibration.metadata["mode"] == "volume" and model.report["mode"] == "volume"
    assert calibration.metadata["orientations_deg"] == pytest.approx(VOLUME_ORIENTATIONS_DEG)
    assert "(330, 25, 0)" in calibration.metadata["laser_direction"]   # the side projector
    truth = model.report["ground_truth"]
    # 160 × 120: 0.055 / 0.085 mm, the very figures `simulate calibration --mode volume
    # --resolution 160x120 --sheets 6` + `calibrate scanner` give (320 × 240: < 0.03 / 0.045)
    assert truth["ray_error_mm"] < 0.07 and truth["triangulation_error_mm"] < 0.1, truth

    out = tmp_path / "volume.npz"
    model.accept(out)
    jobs.wait_until(lambda: model.state is CalibrationState.SAVED, TIMEOUT_S)
    saved = load_calibration(out, expected_resolution=(160, 120))
    assert saved.metadata["mode"] == "volume"
    assert calibration_mismatch(saved, mode="volume") is None
    assert "volume-mode calibration" in calibration_mismatch(saved, mode="surface")
    # the sphere validation scans a surface: refused with what to do instead
    failures = record(model.failed)
    model.start_validation(40.0)
    assert failures and failures[-1][0] == "validation"
    assert "volume scan" in failures[-1][1] and model.state is CalibrationState.SAVED


def test_on_a_bench_the_wizard_says_what_to_set_up_and_records_the_mode(small, tmp_path,
                                                                        monkeypatch):
    studio, jobs = small
    monkeypatch.setattr(StudioState, "virtual_rig", property(lambda self: None))
    model = CalibrationWorkflow(studio, jobs, sessions_root=str(tmp_path / "sessions"))
    messages = record(model.message)
    assert model.choose_mode("volume")
    model.mount_target()
    text = messages[-1][0]
    assert "side wall" in text and "index-matched liquid" in text and "mounted" not in text
    jobs.wait_until(lambda: model.state is CalibrationState.LIVE, TIMEOUT_S)
    model.stop_live_grid()
    jobs.wait_until(lambda: not model.live_running, TIMEOUT_S)
    # the session a bench capture starts: its camera settings do not say the mode, the plan does
    profile = studio.session_profile()
    assert "mode" not in profile["camera"]
    acquisition = start_session(model.capture_spec(), profile, kind="calibration",
                                root=str(tmp_path / "sessions"))
    assert session_mode(open_session(acquisition.path).attributes) == "volume"
    acquisition.close()
    model.choose_mode("surface")
    model.mount_target()
    assert "front wall" in messages[-1][0] and "water" in messages[-1][0]


def test_another_mode_remounts_the_target_and_a_resume_keeps_the_sessions_mode(small, tmp_path):
    studio, jobs = small
    scene = studio.virtual_rig
    model = CalibrationWorkflow(studio, jobs, sessions_root=str(tmp_path / "sessions"))
    model.choose_mode("volume")
    model.mount_target()
    jobs.wait_until(lambda: model.state is CalibrationState.LIVE, TIMEOUT_S)
    assert scene.setup().mode == "volume"
    model.choose_mode("surface")                 # the live view shows the surface-mode tank
    jobs.wait_until(lambda: scene.setup().mode == "surface"
                    and model.state is CalibrationState.LIVE, TIMEOUT_S)
    assert scene.setup().target.kind == "dots" and model.live_running
    model.choose_mode("volume")
    jobs.wait_until(lambda: scene.setup().mode == "volume"
                    and model.state is CalibrationState.LIVE, TIMEOUT_S)
    model.settings.sheets = 6
    run = model.start_capture()
    jobs.wait_until(lambda: run.latest_frame.get()[0] >= 3, TIMEOUT_S)       # in the probe
    model.cancel_capture()
    jobs.wait_until(lambda: model.state is CalibrationState.INTERRUPTED, TIMEOUT_S)
    failures = record(model.failed)
    assert model.choose_mode("surface")          # for a new capture …
    jobs.wait_until(lambda: scene.setup().mode == "surface" and not model.busy, TIMEOUT_S)
    assert model.state is CalibrationState.INTERRUPTED and model.can_resume
    run = model.resume_capture()                 # … but the session goes on in its own mode
    assert run is not None and not failures
    assert model.settings.mode == "volume" and scene.setup().mode == "volume"
    assert not model.choose_mode("surface") and "capturing" in failures[-1][1]
    model.cancel_capture()
    jobs.wait_until(lambda: model.state is CalibrationState.INTERRUPTED, TIMEOUT_S)
    assert scene.setup().mode == "volume"
