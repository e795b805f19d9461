"""Kill a real acquisition with SIGKILL mid-sweep, check the session, resume it to completion.

The expected frames are rendered independently from each logged frame's commanded state with
the simulated camera's `render_frame`, seeded with the session frame index (the runner seeds a
simulated camera so; see devices.sim.camera for its determinism contract).
"""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from devices.sim.camera import render_frame
from devices.sim.camera import SCENE_SETTINGS
from devices.sim.scene import SceneSnapshot, setup_from_settings
from processing.io.session import LOG_NAME, SessionReader, open_session
from resources import VIRTUAL_PROFILE
from tests.cli_server import popen as cli_popen, run as cli_run

REPO = Path(__file__).resolve().parents[2]
FRAMES = 120
SHEETS_ARGS = ["-p", f"sheets={FRAMES}"]
POLL_S = 0.002
# How long a child may take to reach its kill point: generous, since on a loaded machine (the
# suite runs two workers, each starting children) a 320 × 240 sweep can slow to a crawl.
START_TIMEOUT_S = 240.0
pytestmark = pytest.mark.timeout(900)


def ltstudio(*args: str) -> list[str]:
    return [sys.executable, "-m", "app", *args]


CAPTURE = b'"kind":"capture"'


def logged_frames(log_path: Path) -> int:
    try:
        return log_path.read_bytes().count(CAPTURE)
    except FileNotFoundError:
        return 0


class LogCounter:
    """Counts the capture lines of a step log another process appends to, reading only the
    bytes after the last complete line seen (the log grows to megabytes: reading it whole at
    every poll cost more CPU than the child being watched). A resume truncates a torn last
    line before appending: the torn bytes are never counted past, and a log shorter than what
    was counted is counted again from the start."""

    def __init__(self, log_path: Path):
        self.path, self.count, self._offset = log_path, 0, 0

    def __call__(self) -> int:
        try:
            with open(self.path, "rb") as log:
                if os.fstat(log.fileno()).st_size < self._offset:
                    self.count, self._offset = 0, 0
                log.seek(self._offset)
                new = log.read()
        except FileNotFoundError:
            return self.count
        complete = new[:new.rfind(b"\n") + 1]
        self._offset += len(complete)
        self.count += complete.count(CAPTURE)
        return self.count


def kill_when_logged(command: list[str], log_path: Path, frames: int, stderr_path: Path,
                     signum: int = signal.SIGKILL) -> int:
    """Start ``command``, send ``signum`` once ``frames`` captures are logged.

    Returns the number of frames logged when the child had ended.
    """
    with open(stderr_path, "wb") as stderr:
        child = cli_popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=stderr)
    logged = LogCounter(log_path)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while logged() < frames:
            assert child.poll() is None, f"child ended early: {stderr_path.read_text()}"
            assert time.monotonic() < deadline, "child did not reach the kill point in time"
            time.sleep(POLL_S)      # another process's file: polling is the only way to see it
        os.kill(child.pid, signum)
    finally:
        child.wait(timeout=30)
    expected_code = -signal.SIGKILL if signum == signal.SIGKILL else 1  # SIGTERM: clean cancel
    assert child.returncode == expected_code, stderr_path.read_text()
    return logged_frames(log_path)


def expected_frame(reader: SessionReader, frame_index: int) -> np.ndarray:
    record = reader.frame_records[frame_index]
    meta = record["metadata"]
    camera = reader.profile["camera"]
    snapshot = SceneSnapshot(
        sheet=float(meta["sheet"]), sheet_count=reader.profile["sheet_projector"]["sheet_count"],
        galvo_angle_rad=meta["camera_extra"]["galvo_angle_rad"], laser_on=meta["laser_on"],
        turntable_angle_rad=meta["angle_rad"], turntable_moving=False, light_source=None,
        filter_wavelengths_nm={}, object_name=camera.get("object", "sphere"), time_s=0.0,
        setup=setup_from_settings({k: v for k, v in camera.items() if k in SCENE_SETTINGS},
                                  seed=camera.get("seed", 0)))
    return render_frame(snapshot, (camera["height"], camera["width"]), meta["exposure_s"],
                        frame_index, bit_depth=camera["bit_depth"], seed=camera.get("seed", 0))


def check_logged_frames(session: Path) -> SessionReader:
    """Every logged frame intact (crc32) and equal to the frame rendered from its state."""
    reader = open_session(session)
    assert reader.verify().ok
    for index in range(reader.frames_written):
        np.testing.assert_array_equal(reader.read_frame(index), expected_frame(reader, index),
                                      err_msg=f"frame {index}")
    sheets = [r["metadata"]["sheet"] for r in reader.frame_records]
    assert sheets == list(range(reader.frames_written))
    return reader


def unlogged_chunks(session: Path, frames_logged: int) -> list[int]:
    chunk_dir = session / "frames" / "c"
    return sorted(int(p.name) for p in chunk_dir.iterdir() if int(p.name) >= frames_logged)


def session_info(session: Path) -> dict:
    result = cli_run(ltstudio("session", "info", str(session), "--json"), cwd=REPO,
                     capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def resume(session: Path) -> dict:
    result = cli_run(ltstudio("session", "resume", str(session), "--json"), cwd=REPO,
                     capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def check_killed_session(session: Path, frames_at_kill: int) -> None:
    assert frames_at_kill < FRAMES
    reader = check_logged_frames(session)
    assert reader.frames_written == frames_at_kill and not reader.complete
    # At most the frame in flight reached the disk without its log line; resume rewrites it.
    assert len(unlogged_chunks(session, reader.frames_written)) <= 1
    info = session_info(session)
    assert not info["complete"] and info["frames"] == frames_at_kill
    assert info["steps_done"] < info["total_steps"]


def check_completed(session: Path, result: dict) -> None:
    assert result["complete"] and result["frames"] == FRAMES
    reader = check_logged_frames(session)
    assert reader.complete and reader.frames_written == FRAMES
    assert reader.stack().shape == (FRAMES, reader.profile["camera"]["height"],
                                    reader.profile["camera"]["width"])
    info = session_info(session)
    assert info["complete"] and info["steps_done"] == info["total_steps"]


def small_profile(folder: Path, width: int, height: int) -> Path:
    """The virtual profile with a ``width`` × ``height`` sensor (what a kill and a resume
    must keep intact does not depend on the frame size; the time does)."""
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=width, height=height)
    profile = folder / f"virtual-{width}x{height}.toml"
    profile.write_text(tomli_w.dumps(data))
    return profile


def test_the_log_poll_counts_complete_capture_lines_through_a_torn_tail_and_a_truncation(
        tmp_path):
    log = tmp_path / LOG_NAME
    counter = LogCounter(log)
    assert counter() == 0                                   # not written yet
    capture = b'{"kind":"capture","step":1}\n'
    log.write_bytes(capture + b'{"kind":"move"}\n' + capture + b'{"kind":"cap')
    assert counter() == 2                                   # the torn line is not counted
    with open(log, "ab") as f:
        f.write(b'ture","step":3}\n')
    assert counter() == 3 == logged_frames(log)             # ... until it is complete
    # a resume truncates a torn tail, then appends: nothing counted twice or skipped
    log.write_bytes(capture * 3 + b'{"kind":"captu')
    assert counter() == 3
    os.truncate(log, len(capture) * 3)
    with open(log, "ab") as f:
        f.write(capture)
    assert counter() == 4 == logged_frames(log)
    log.write_bytes(capture)                                # a shorter log: counted afresh
    assert counter() == 1


@pytest.mark.slow
def test_sigkill_mid_acquisition_then_resume_completes_the_stack(tmp_path):
    """The virtual profile at 320 × 240: kill once at a seeded random frame."""
    kill_at = random.Random(20240611).randint(20, FRAMES - 40)
    session = tmp_path / "session"
    frames = kill_when_logged(
        ltstudio("acquire", "sweep", *SHEETS_ARGS, "--profile",
                 str(small_profile(tmp_path, 320, 240)), "--out", str(session)),
        session / LOG_NAME, kill_at, tmp_path / "acquire.err")
    check_killed_session(session, frames)
    check_completed(session, resume(session))


@pytest.mark.slow
def test_sigkill_during_acquisition_and_during_resume(tmp_path):
    """A small sensor (160 × 120), killed twice: in the acquisition and again in the resume."""
    profile = small_profile(tmp_path, 160, 120)
    rng = random.Random(7)
    first = rng.randint(15, 35)
    second = rng.randint(first + 15, FRAMES - 60)  # ≥ 60 frames before the end: a slow poll
    session = tmp_path / "session"
    frames = kill_when_logged(
        ltstudio("acquire", "sweep", *SHEETS_ARGS, "--profile", str(profile),
                 "--out", str(session)),
        session / LOG_NAME, first, tmp_path / "acquire.err")
    check_killed_session(session, frames)
    frames = kill_when_logged(ltstudio("session", "resume", str(session)), session / LOG_NAME,
                              second, tmp_path / "resume.err")
    check_killed_session(session, frames)
    check_completed(session, resume(session))


@pytest.mark.slow
def test_sigterm_cancels_cleanly_and_the_session_resumes(tmp_path):
    session = tmp_path / "session"
    frames = kill_when_logged(
        ltstudio("acquire", "sweep", *SHEETS_ARGS, "--profile",
                 str(small_profile(tmp_path, 320, 240)), "--out", str(session)),
        session / LOG_NAME, 30, tmp_path / "acquire.err", signal.SIGTERM)
    reader = check_logged_frames(session)
    assert reader.frames_written == frames < FRAMES and not reader.complete
    assert not list(session.rglob("*.partial"))  # a cancel finishes the write in progress
    assert "step" in (tmp_path / "acquire.err").read_text()
    check_completed(session, resume(session))


def simulate_calibration(out: Path) -> list[str]:
    return ltstudio("simulate", "calibration", "--orientations", "0,180", "--sheets", "8",
                    "--resolution", "160x120", "--seed", "3", "--out", str(out))


@pytest.mark.slow
def test_calibration_plan_killed_in_the_probe_and_in_the_captures_resumes_identically(tmp_path):
    """The adaptive calibration plan (probe → sheet range → captures), SIGKILLed during the
    probe and again, after a resume, during the captures: the resumed session chose the same
    sheet range and holds frames bit-identical to an uninterrupted run with the same seed."""
    reference = tmp_path / "reference"
    done = cli_run(simulate_calibration(reference), cwd=REPO, capture_output=True,
                   text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    expected = open_session(reference)
    probe_frames = sum(r["metadata"]["role"].startswith("probe") for r in expected.frame_records)
    assert probe_frames == 2 * (1 + 16) and expected.frames_written == probe_frames + 2 * (1 + 8)

    session = tmp_path / "session"
    frames = kill_when_logged(simulate_calibration(session), session / LOG_NAME, 10,
                              tmp_path / "simulate.err")
    assert frames < probe_frames, "killed during the probe"
    assert "sheet_probe" not in open_session(session).plan
    frames = kill_when_logged(ltstudio("session", "resume", str(session)), session / LOG_NAME,
                              probe_frames + 4, tmp_path / "resume.err")
    resumed = open_session(session)
    assert probe_frames < frames < expected.frames_written, "killed during the captures"
    assert resumed.plan["sheet_probe"] == expected.plan["sheet_probe"]
    result = resume(session)
    assert result["complete"] and result["frames"] == expected.frames_written

    final = open_session(session)
    assert final.verify().ok and final.plan["sheet_probe"] == expected.plan["sheet_probe"]
    assert ([r["metadata"].get("sheet") for r in final.frame_records]
            == [r["metadata"].get("sheet") for r in expected.frame_records])
    assert [r["crc32"] for r in final.frame_records] == [r["crc32"] for r in expected.frame_records]
    np.testing.assert_array_equal(final.stack(), expected.stack())
