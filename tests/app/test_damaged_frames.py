"""A recorded session with one frame chunk deleted and another one's bytes flipped, as a lost
disk block or a bad copy leaves it (issue 11, "Frames that are missing or damaged").

Two small sessions are recorded on the virtual rig with ``ltstudio simulate`` (a sphere scan of
two 24-sheet sweeps and a calibration over sheets 6 … 10 of the same 24-sheet sweep), the
calibration is fitted from the intact recording, then copies of both sessions are damaged.
Every reader must then find both frames: ``session info`` without ``--verify``; ``reconstruct
surface`` (streaming and dask) and ``calibrate scanner`` refuse with a one-line reason naming
the frame and write nothing, or with ``--skip-damaged`` leave the frames out, say so and give
the result of the session without them; the space-time viewer refuses the sweep that holds the
frame, naming it in the notification panel.

The commands run as real ``python -m app`` processes (a traceback or a dask worker's failure
would show in their stderr).
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from processing.io.session import SessionWriter, open_session
from tests.cli_server import popen as cli_popen, run as cli_run

REPO = Path(__file__).resolve().parents[2]
RESOLUTION = "160x120"
SHEETS = 24                              # sheets of a full sweep, scan and calibration alike

pytestmark = pytest.mark.timeout(900)


def ltstudio(*args, timeout: float = 300) -> subprocess.CompletedProcess:
    return cli_run([sys.executable, "-m", "app", *map(str, args)], cwd=REPO,
                   capture_output=True, text=True, timeout=timeout)


def finish(process: subprocess.Popen, what: str) -> dict:
    out, err = process.communicate(timeout=600)
    assert process.returncode == 0, f"{what} failed (exit {process.returncode}): {err[-2000:]}"
    return json.loads(out)


def delete_chunk(session: Path, frame: int) -> None:
    open_session(session).chunk_path(frame).unlink()


def flip_middle_bytes(session: Path, frame: int) -> None:
    """Flip 8 bytes in the middle of the frame's stored chunk (a bad block, a bad copy)."""
    path = open_session(session).chunk_path(frame)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    for offset in range(middle - 4, middle + 4):
        data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


def copy_without_frames(source: Path, out: Path, left_out: set[int]) -> None:
    """The session as if ``left_out`` had never been recorded (same profile, plan, metadata)."""
    reader = open_session(source)
    writer = SessionWriter.create(out, profile=reader.profile, plan=reader.plan,
                                  settings=reader.settings, capacity=reader.frames_written)
    step = 0
    for record in reader.frame_records:
        if record["frame"] not in left_out:
            writer.append_frame(reader.read_frame(record["frame"]), step_index=step,
                                metadata=record["metadata"])
            step += 1
    writer.finish(step)
    writer.close()


@dataclass
class Recorded:
    folder: Path
    scan: Path                 # the intact scan
    bad_scan: Path             # its copy with scan_missing deleted and scan_damaged flipped
    scan_missing: int
    scan_damaged: int
    calibration: Path          # fitted from the intact calibration session
    fit: dict                  # its report
    bad_calibration_session: Path
    cal_missing: int
    cal_damaged: int


def sheet_frames(session: Path, angle_index: int) -> list[int]:
    return [r["frame"] for r in open_session(session).frame_records
            if r["metadata"]["role"] == "sheet" and r["metadata"]["angle_index"] == angle_index]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Recorded:
    folder = tmp_path_factory.mktemp("damaged")
    # side by side: the renderer is single-threaded and the machine has two cores
    children = [cli_popen(
        [sys.executable, "-m", "app", *map(str, args)], cwd=REPO, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True) for args in (
        ("simulate", "scan", "--resolution", RESOLUTION, "--frames", SHEETS,
         "--orientations", "0,180", "--out", folder / "scan", "--json"),
        ("simulate", "calibration", "--resolution", RESOLUTION, "--sheet-count", SHEETS,
         "--sheets", 5, "--sheet-range", "6,10", "--out", folder / "cal", "--json"))]
    try:
        for child, what in zip(children, ("simulate scan", "simulate calibration")):
            assert finish(child, what)["complete"]
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
                child.communicate()
    done = ltstudio("calibrate", "scanner", folder / "cal", "--out", folder / "cal.npz",
                    "--json")
    assert done.returncode == 0, done.stderr[-2000:]
    fit = json.loads(done.stdout)

    bad_scan = folder / "bad-scan"
    shutil.copytree(folder / "scan", bad_scan)
    scan_missing, scan_damaged = 5, 30            # in the 0° and the 180° sweep
    delete_chunk(bad_scan, scan_missing)
    flip_middle_bytes(bad_scan, scan_damaged)
    bad_cal = folder / "bad-cal"
    shutil.copytree(folder / "cal", bad_cal)
    cal_missing, cal_damaged = sheet_frames(bad_cal, 0)[1], sheet_frames(bad_cal, 1)[2]
    delete_chunk(bad_cal, cal_missing)
    flip_middle_bytes(bad_cal, cal_damaged)
    return Recorded(folder, folder / "scan", bad_scan, scan_missing, scan_damaged,
                    folder / "cal.npz", fit, bad_cal, cal_missing, cal_damaged)


def refusal(done: subprocess.CompletedProcess) -> str:
    """The one-line reason of a refused command (exit 2, nothing else on stderr: no
    traceback, no dask worker's log of a failed task)."""
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ltstudio: error: "), done.stderr[-2000:]
    return lines[0]


def restored(recorded: Recorded, bad: Path, source: Path, frame: int, name: str) -> Path:
    """A copy of the damaged session with ``frame``'s chunk put back from the intact one."""
    copy = recorded.folder / name
    if not copy.exists():
        shutil.copytree(bad, copy)
        chunk = open_session(source).chunk_path(frame)
        shutil.copy2(chunk, copy / chunk.relative_to(source))
    return copy


# --- session info -------------------------------------------------------------------------------

def test_session_info_reports_both_frames_without_verify(recorded):
    done = ltstudio("session", "info", recorded.bad_scan, "--json")
    assert done.returncode == 1, done.stderr
    info = json.loads(done.stdout)
    assert info["missing_frames"] == [recorded.scan_missing]
    assert info["damaged_frames"] == [recorded.scan_damaged]
    assert info["frames"] == 2 * SHEETS and info["complete"]
    text = ltstudio("session", "info", recorded.bad_scan)
    assert text.returncode == 1
    assert "DAMAGED — complete" in text.stdout
    assert f"MISSING   frame(s) [{recorded.scan_missing}]" in text.stdout
    assert f"DAMAGED   frame(s) [{recorded.scan_damaged}]" in text.stdout
    calibration = json.loads(ltstudio("session", "info", recorded.bad_calibration_session,
                                      "--json").stdout)
    assert calibration["missing_frames"] == [recorded.cal_missing]
    assert calibration["damaged_frames"] == [recorded.cal_damaged]
    intact = ltstudio("session", "info", recorded.scan, "--json")
    assert intact.returncode == 0
    assert json.loads(intact.stdout)["missing_frames"] == []
    assert json.loads(intact.stdout)["damaged_frames"] == []


# --- reconstruct surface ------------------------------------------------------------------------

@pytest.mark.parametrize("dask", [False, True], ids=["streaming", "dask"])
def test_reconstruct_refuses_naming_the_frames_and_writes_nothing(recorded, dask):
    out = recorded.folder / f"refused-{dask}.ply"
    extra = ["--dask"] if dask else []
    message = refusal(ltstudio("reconstruct", "surface", recorded.bad_scan, "--calibration",
                               recorded.calibration, "--out", out, *extra))
    assert str(recorded.bad_scan) in message
    assert f"missing frame(s) {recorded.scan_missing}" in message
    assert f"damaged frame(s) {recorded.scan_damaged}" in message
    assert "--skip-damaged" in message
    assert not out.exists() and not list(recorded.folder.glob(f".{out.name}*"))


@pytest.mark.parametrize("dask", [False, True], ids=["streaming", "dask"])
def test_reconstruct_refuses_a_frame_that_does_not_decode_when_read(recorded, dask):
    """With only the flipped chunk left, the refusal names it as damaged (found by the chunk
    check before the detection starts, on the dask path as well)."""
    session = restored(recorded, recorded.bad_scan, recorded.scan, recorded.scan_missing,
                       "scan-only-damaged")
    out = recorded.folder / f"refused-damaged-{dask}.ply"
    message = refusal(ltstudio("reconstruct", "surface", session, "--calibration",
                               recorded.calibration, "--out", out,
                               *(["--dask"] if dask else [])))
    assert f"damaged frame(s) {recorded.scan_damaged}" in message and "missing" not in message
    assert not out.exists()


@pytest.fixture(scope="module")
def without_the_frames(recorded) -> dict:
    """The reconstruction of the scan recorded without the two frames: what skipping must give."""
    session = recorded.folder / "scan-without"
    copy_without_frames(recorded.scan, session, {recorded.scan_missing, recorded.scan_damaged})
    out = recorded.folder / "without.ply"
    done = ltstudio("reconstruct", "surface", session, "--calibration", recorded.calibration,
                    "--out", out, "--json")
    assert done.returncode == 0, done.stderr[-2000:]
    return {"report": json.loads(done.stdout), "mesh": out}


@pytest.mark.parametrize("dask", [False, True], ids=["streaming", "dask"])
def test_reconstruct_skips_the_frames_when_asked_and_says_so(recorded, without_the_frames,
                                                              dask):
    import pyvista as pv

    from processing.mesh.export import read_mesh_file

    out = recorded.folder / f"skipped-{dask}.ply"
    done = ltstudio("reconstruct", "surface", recorded.bad_scan, "--calibration",
                    recorded.calibration, "--out", out, "--skip-damaged", "--json",
                    *(["--dask"] if dask else []))
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    report = json.loads(done.stdout)
    assert report["skipped_frames"] == [recorded.scan_missing, recorded.scan_damaged]
    for frame in report["skipped_frames"]:
        assert f"WARNING app.commands.reconstruct: {recorded.bad_scan}: frame {frame} is " \
               "missing or damaged: left out" in done.stderr
    # exactly the mesh of the session recorded without those frames
    expected = read_mesh_file(without_the_frames["mesh"])
    mesh = read_mesh_file(out)
    np.testing.assert_array_equal(np.asarray(mesh.points), np.asarray(expected.points))
    np.testing.assert_array_equal(np.asarray(mesh.faces), np.asarray(expected.faces))
    assert report["points"] == without_the_frames["report"]["points"] > 500
    # and still the sphere: close to the rig's ground truth (24 sheets: ~2 mm sheet spacing)
    truth = pv.read(recorded.scan / "ground_truth.ply").triangulate()
    distance = np.abs(np.asarray(pv.PolyData(np.asarray(mesh.points))
                                 .compute_implicit_distance(truth)["implicit_distance"]))
    assert np.median(distance) < 3.0, np.median(distance)
    if not dask:                         # the text output says so too
        text = ltstudio("reconstruct", "surface", recorded.bad_scan, "--calibration",
                        recorded.calibration, "--out", recorded.folder / "text.ply",
                        "--skip-damaged")
        assert text.returncode == 0
        assert (f"left out 2 missing or damaged frame(s): [{recorded.scan_missing}, "
                f"{recorded.scan_damaged}]") in text.stdout


# --- calibrate scanner --------------------------------------------------------------------------

def test_calibrate_scanner_refuses_naming_the_frame_and_writes_nothing(recorded):
    out = recorded.folder / "refused.npz"
    message = refusal(ltstudio("calibrate", "scanner", recorded.bad_calibration_session,
                               "--out", out))
    assert f"frame {recorded.cal_missing} is missing" in message
    assert str(recorded.bad_calibration_session) in message and "--skip-damaged" in message
    assert "laser" not in message                # not blamed on the laser any more
    # with the deleted chunk put back, the flipped one is named
    session = restored(recorded, recorded.bad_calibration_session, recorded.folder / "cal",
                       recorded.cal_missing, "cal-only-damaged")
    message = refusal(ltstudio("calibrate", "scanner", session, "--out", out))
    assert f"frame {recorded.cal_damaged} is damaged" in message
    assert not out.exists() and not list(recorded.folder.glob(".refused.npz*"))


def test_calibrate_scanner_skips_the_frames_when_asked_and_says_so(recorded):
    from processing.calibration.calibration_file import load_calibration

    out = recorded.folder / "skipped.npz"
    done = ltstudio("calibrate", "scanner", recorded.bad_calibration_session, "--out", out,
                    "--skip-damaged", "--json")
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout)
    assert report["skipped_frames"] == [recorded.cal_missing, recorded.cal_damaged]
    for frame in report["skipped_frames"]:
        assert f"WARNING app.commands.calibrate: {recorded.bad_calibration_session}: frame " \
               f"{frame} is missing or damaged: left out" in done.stderr
    assert recorded.fit["skipped_frames"] == []
    # every sheet is still seen (at the other orientation), and the calibration is as good
    # as the intact session's against the rig's ground truth
    assert report["sheets"] == recorded.fit["sheets"] == 5
    truth, intact = report["ground_truth"], recorded.fit["ground_truth"]
    assert truth["triangulation_error_mm"] <= 0.2
    assert truth["triangulation_error_mm"] <= 1.5 * intact["triangulation_error_mm"]
    assert load_calibration(out).resolution == (160, 120)


# --- the space-time viewer ------------------------------------------------------------------------

@pytest.fixture
def viewer(qtbot):
    """The studio (not connected) on its space-time tab."""
    from app.gui import create_studio
    from widgets.spacetime.tab import SpaceTimeTab

    context, window = create_studio(None, 1)
    qtbot.addWidget(window)
    window.show()
    yield window.findChild(SpaceTimeTab)
    window.close()
    assert context.shutdown(10.0), "tasks did not stop within 10 s"


def test_the_viewer_refuses_each_sweep_naming_its_bad_frame(qtbot, viewer, recorded):
    from devices.workflows.spacetime import SpaceTimeState

    def open_and_wait(folder, orientation):
        job = viewer.open_session(str(folder), orientation)
        qtbot.waitUntil(lambda: not job.running
                        and viewer.model.state is not SpaceTimeState.LOADING, timeout=60000)

    def errors():
        return [n.message for n in viewer.context.notifier.history if n.level == "error"]

    open_and_wait(recorded.scan, 0)                       # the intact recording is shown
    assert errors() == [] and viewer.model.sweep.session == recorded.scan
    label = viewer.sweep_box.session_label.text()
    shown = viewer.views.shown_frame.copy()
    for orientation, frame, what in ((0, recorded.scan_missing, "missing"),
                                     (1, recorded.scan_damaged, "damaged")):
        open_and_wait(recorded.bad_scan, orientation)
        error = errors()[-1]
        assert f"frame {frame} is {what}" in error and str(recorded.bad_scan) in error, error
        assert "\n" not in error and viewer.status_label.text() == error
        # the tab is left as it was: the intact session, its label and its frame
        assert viewer.model.sweep.session == recorded.scan
        assert viewer.sweep_box.session_label.text() == label
        np.testing.assert_array_equal(viewer.views.shown_frame, shown)
    assert len(errors()) == 2
