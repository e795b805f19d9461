"""``ltstudio acquire`` and ``ltstudio session info|resume`` on the virtual rig, in-process."""
from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest
import tomli_w

from app.cli import main
from devices.sim.scene import reset_scenes
from processing.io.session import LOG_NAME, open_session
from resources import VIRTUAL_PROFILE


@pytest.fixture(autouse=True)
def fresh_rig():
    reset_scenes()
    yield
    reset_scenes()


@pytest.fixture
def small_profile(tmp_path):
    """The virtual rig with a 160 × 120 camera (fast) and optional turntable settings."""
    def make(**turntable) -> str:
        data = tomllib.loads(VIRTUAL_PROFILE.read_text())
        data["camera"].update(width=160, height=120)
        data["turntable"].update(turntable)
        path = tmp_path / f"profile-{len(turntable)}.toml"
        path.write_text(tomli_w.dumps(data))
        return str(path)
    return make


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def run_json(capsys, *argv: str) -> tuple[int, dict]:
    code, out, _ = run_cli(capsys, *argv, "--json")
    return code, json.loads(out)


def test_acquire_records_a_complete_session_and_info_describes_it(tmp_path, capsys,
                                                                 small_profile):
    out = tmp_path / "s"
    code, result = run_json(capsys, "acquire", "sweep", "-p", "sheets=12",
                            "--profile", small_profile(), "--out", str(out))
    assert code == 0
    assert result["complete"] and result["frames"] == 12 and result["outcome"] == "completed"
    assert result["steps_done"] == result["total_steps"] == 1 + 1 + 24 + 1 + 1
    code, info = run_json(capsys, "session", "info", str(out), "--verify")
    assert code == 0
    assert info["frames"] == 12 and info["complete"] and info["total_steps"] == 28
    assert info["plan"] == {"name": "sweep",
                            "params": {"sheets": 12, "angles_rad": [0.0], "exposure_s": None}}
    assert info["frame_shape"] == [120, 160] and info["dtype"] == "uint16"
    assert info["verify"] == {"checked": 12, "corrupt": [], "missing": []}
    reader = open_session(out)
    assert reader.profile["camera"]["width"] == 160
    sheets = [r["metadata"]["sheet"] for r in reader.frame_records]
    assert sheets == list(range(12))


def test_acquire_prints_progress_and_a_summary(tmp_path, capsys, small_profile):
    code, out, err = run_cli(capsys, "acquire", "count", "-p", "n=3", "--profile",
                             small_profile(), "--out", str(tmp_path / "s"))
    assert code == 0
    assert "3 frames" in out and "complete" in out
    assert err.strip().splitlines()[-1] == "ltstudio: step 3/3, 3 frames"


def test_angles_are_given_in_degrees_and_stored_in_radians(tmp_path, capsys, small_profile):
    out = tmp_path / "s"
    code, result = run_json(capsys, "acquire", "sweep", "-p", "sheets=2", "-p",
                            "angles_deg=0,9", "--profile", small_profile(), "--out", str(out))
    assert code == 0 and result["frames"] == 4
    reader = open_session(out)
    assert reader.plan["params"]["angles_rad"] == pytest.approx([0.0, math.radians(9)])
    angles = [r["metadata"]["angle_rad"] for r in reader.frame_records]
    assert angles == pytest.approx([0.0, 0.0, math.radians(9), math.radians(9)])
    stack = reader.stack()
    assert not np.array_equal(stack[0], stack[2])  # the object turned with the table


def test_a_resumed_session_has_the_frames_of_an_uninterrupted_one(tmp_path, capsys,
                                                                small_profile):
    profile = small_profile()
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    for out in (whole, cut):
        assert run_json(capsys, "acquire", "sweep", "-p", "sheets=10", "--profile", profile,
                        "--out", str(out))[0] == 0
    lines = (cut / LOG_NAME).read_bytes().splitlines(keepends=True)
    (cut / LOG_NAME).write_bytes(b"".join(lines[:13]) + lines[13][:20])  # as if killed
    code, info = run_json(capsys, "session", "info", str(cut))
    assert code == 0 and not info["complete"] and info["steps_done"] == 13
    assert info["frames"] == 5 and info["torn_last_line"]
    code, result = run_json(capsys, "session", "resume", str(cut))
    assert code == 0 and result["complete"] and result["frames"] == 10
    assert result["frames_this_run"] == 5
    np.testing.assert_array_equal(open_session(cut).stack(), open_session(whole).stack())
    code, _, err = run_cli(capsys, "session", "resume", str(cut))
    assert code == 2 and "already complete" in err


def test_a_device_failure_keeps_the_frames_and_says_how_to_continue(tmp_path, capsys,
                                                                  small_profile):
    out = tmp_path / "s"
    code, _, err = run_cli(capsys, "acquire", "sweep", "-p", "sheets=5", "-p",
                           "angles_deg=0,90", "--profile", small_profile(fail_after_s=0.3),
                           "--out", str(out))
    assert code == 2
    message = err.strip().splitlines()[-1]
    assert message.startswith("ltstudio: error: acquisition stopped:") and "cable pulled" in message
    assert f"ltstudio session resume {out}" in message
    reader = open_session(out)
    assert reader.frames_written == 5 and not reader.complete and reader.verify().ok


def test_resume_refuses_a_plan_that_now_builds_other_steps(tmp_path, capsys, small_profile):
    out = tmp_path / "s"
    run_cli(capsys, "acquire", "count", "-p", "n=2", "--profile", small_profile(),
            "--out", str(out))
    lines = (out / LOG_NAME).read_bytes().splitlines(keepends=True)
    (out / LOG_NAME).write_bytes(lines[0])
    meta = json.loads((out / "zarr.json").read_text())
    meta["attributes"]["plan"]["fingerprint"] = "0" * 64
    (out / "zarr.json").write_text(json.dumps(meta))
    code, _, err = run_cli(capsys, "session", "resume", str(out))
    assert code == 2 and "now builds other steps" in err


@pytest.mark.parametrize(("argv", "message"), [
    (["acquire", "swoop", "--out", "{tmp}/a"], "unknown plan 'swoop'"),
    (["acquire", "sweep", "--out", "{tmp}/a"], "needs parameter 'sheets'"),
    (["acquire", "sweep", "-p", "sheets", "--out", "{tmp}/a"], "expected KEY=VALUE"),
    (["acquire", "sweep", "-p", "sheets=0", "--out", "{tmp}/a"], "'sheets' must be a positive"),
    (["acquire", "sweep", "-p", "sheets=2", "-p", "sheets=3", "--out", "{tmp}/a"], "given twice"),
    (["acquire", "sweep", "-p", "angles_deg=a,b", "-p", "sheets=2", "--out", "{tmp}/a"],
     "degrees must be numbers"),
    (["acquire", "count", "-p", "n=1", "--out", "{tmp}/full"], "already exists"),
    (["acquire", "count", "-p", "n=1", "--profile", "{tmp}/none.toml", "--out", "{tmp}/a"],
     "profile file not found"),
    (["session", "info", "{tmp}/none"], "no such session folder"),
    (["session", "info", "{tmp}/full"], "not a session folder"),
    (["session", "resume", "{tmp}/full"], "not a session folder"),
])
def test_bad_input_is_a_one_line_error(tmp_path, capsys, argv, message):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("not a session")
    code, out, err = run_cli(capsys, *[a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("ltstudio: error: ")
    assert message in err
    assert not (tmp_path / "a").exists()
