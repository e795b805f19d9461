"""``ltstudio bench-live``: does the Space-time viewer keep up with a fast camera?

The real studio window (offscreen unless a display is set) runs a sweep in its Space-time tab
with the camera replaced by a `replay-camera` that delivers a recorded virtual-rig sweep at
``--fps``: each frame goes through the plan runner into the session store and the tab's
preallocated stack and live detector, while the tab's display timer draws at GUI rate. The
command reports the rate the sweep achieved, the live detector's lag behind the newest frame
(sampled every 20 ms), the display refreshes, and checks that every frame was stored and that
the live depth map equals a batch detection of the stored frames. The replay camera runs on
its own clock with an 8-frame buffer (`devices.cameras.replay_camera`): a studio that falls
behind by more than that loses frames, which the command reports.

Without ``--session`` a sphere sweep is recorded first on the virtual rig (one orientation).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import os
import shutil
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from app.commands import CommandError, emit
from app.commands._arguments import finish_command


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "bench-live", help="live Space-time viewer at a camera frame rate (replayed sweep)")
    parser.add_argument("--session", type=Path, default=None, metavar="DIR",
                        help="recorded sweep to replay (default: record a sphere sweep first)")
    parser.add_argument("--fps", type=float, default=30.0, help="camera frame rate to replay at")
    parser.add_argument("--frames", type=int, default=256, help="frames of the sweep")
    parser.add_argument("--resolution", default="640x480", metavar="WxH",
                        help="with no --session: resolution of the recorded sweep")
    finish_command(parser, bench_live)


def bench_live(args: argparse.Namespace) -> int:
    if not args.fps > 0:
        raise CommandError(f"--fps must be > 0, got {args.fps}")
    if args.frames < 3:
        raise CommandError(f"--frames must be ≥ 3, got {args.frames}")
    work = Path(tempfile.mkdtemp(prefix="ltstudio-bench-live-"))
    try:
        session = args.session
        if session is None:
            session = work / "replay"
            _record_sweep(session, args.frames, args.resolution)
        saved = {key: os.environ.get(key) for key in ("LTSTUDIO_SESSIONS_DIR", "XDG_CONFIG_HOME")}
        try:
            data = _run(session, args.fps, args.frames, work)
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
    finally:
        shutil.rmtree(work, ignore_errors=True)
    emit(data, args.json, _text)
    return 0 if data["keeps_up"] and data["all_frames_stored"] and data["same_as_batch"] else 1


def _record_sweep(out: Path, frames: int, resolution: str) -> None:
    from app.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        code = main(["simulate", "scan", "--shape", "sphere", "--frames", str(frames),
                     "--resolution", resolution, "--out", str(out), "--json"])
    if code != 0:
        raise CommandError(f"recording the sweep to replay failed (exit {code})")


def _profile(session: Path, fps: float, frames: int, folder: Path) -> Path:
    import tomli_w

    from processing.io.session import SessionError, open_session
    from resources import VIRTUAL_PROFILE

    try:
        reader = open_session(session)
    except (SessionError, OSError) as exc:
        raise CommandError(f"--session {session}: {exc}") from None
    if reader.frames_written < frames:
        raise CommandError(f"--session {session} has {reader.frames_written} frames, "
                           f"fewer than --frames {frames}")
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"] = {"plugin": "replay-camera", "url": str(session), "fps": float(fps)}
    data["sheet_projector"]["sheet_count"] = int(frames)
    path = folder / "replay-profile.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def _run(session: Path, fps: float, frames: int, work: Path) -> dict:
    from app.gui import _ensure_platform
    _ensure_platform(screenshot=True)             # offscreen without a display
    os.environ["LTSTUDIO_SESSIONS_DIR"] = str(work / "sessions")
    os.environ["XDG_CONFIG_HOME"] = str(work / "config")    # default parameters, no saved state
    from PySide6.QtCore import QEventLoop, QTimer
    from PySide6.QtWidgets import QApplication

    from app.gui import create_studio
    from devices.workflows.spacetime import SpaceTimeState
    from processing.io.session import open_session
    from processing.spacetime import detect_surface
    from widgets.spacetime.tab import SpaceTimeTab

    app = QApplication.instance() or QApplication(["ltstudio-bench-live"])
    context, window = create_studio(_profile(session, fps, frames, work), tab=1,
                                    remember_layout=False)
    window.show()
    loop = QEventLoop()

    def wait_idle(timeout_s: float, until=lambda: True) -> None:
        """Run the event loop while tasks are active or ``until()`` is false, at most
        ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while (context.tasks.active or not until()) and time.monotonic() < deadline:
            QTimer.singleShot(20, loop.quit)
            loop.exec()

    try:
        context.devices.connect_all()
        wait_idle(30.0)
        tab = window.findChild(SpaceTimeTab)
        model = tab.model
        tab.sweep_box.sheets_spin.setValue(frames)
        refreshes = [0]
        tab.refresh_timer.timeout.connect(lambda: refreshes.__setitem__(0, refreshes[0] + 1))
        samples: list[tuple[float, int, int]] = []

        def sample() -> None:
            stack = model.stack
            if stack is not None:
                samples.append((time.monotonic(), *stack.progress()))

        sampler = QTimer()
        sampler.setInterval(20)
        sampler.timeout.connect(sample)
        job = tab.start_sweep()
        if job is None:
            raise CommandError(f"the Space-time tab did not start the sweep: "
                               f"{tab.status_label.text()}")
        job.finished.connect(loop.quit)
        started = time.monotonic()
        sampler.start()
        QTimer.singleShot(int(max(60.0, 4 * frames / fps) * 1000), loop.quit)
        loop.exec()
        sampler.stop()
        elapsed = time.monotonic() - started
        if job.running:
            raise CommandError(f"the sweep did not finish within {elapsed:.0f} s")
        # The last frames' detection follows the sweep (a few frames behind on a busy machine).
        wait_idle(60.0, until=lambda: model.state is not SpaceTimeState.FINISHING)
        if job.state != "done":
            raise CommandError(f"the sweep ended {job.state}: {job.error}")
        if model.state is not SpaceTimeState.READY:
            raise CommandError(f"the viewer did not finish the sweep's detection "
                               f"({model.state.value}): {tab.status_label.text()}")
        stack = model.stack
        camera = context.devices.manager.device("camera")
        dropped = int(camera.state().get("dropped", 0))
        recorded = open_session(model.sweep.session)
        stored = recorded.stack()
        live = stack.result
        batch = detect_surface(stored, tab.params_panel.params())     # no calibration chosen
        lags = [count - done for _, count, done in samples if 0 < count < frames]
        times = [t for t, count, _ in samples if count > 0]
        written = [r["time_s"] for r in recorded.frame_records]     # wall clock per frame
        rate = (len(written) - 1) / (written[-1] - written[0]) \
            if len(written) >= 2 and written[-1] > written[0] else 0.0
        return {
            "frames": frames, "width": int(stored.shape[2]), "height": int(stored.shape[1]),
            "camera_fps": fps, "seconds": round(elapsed, 3),
            "achieved_fps": round(rate, 2),
            "max_lag_frames": int(max(lags)) if lags else None,
            "mean_lag_frames": round(float(np.mean(lags)), 2) if lags else None,
            "display_refreshes": refreshes[0],
            "display_hz": round(refreshes[0] / (times[-1] - times[0]), 1) if len(times) > 1
            else None,
            "camera_dropped_frames": dropped,
            "frames_stored": recorded.frames_written,
            "all_frames_stored": recorded.frames_written == frames and recorded.verify().ok,
            "points": int(np.isfinite(live.depth).sum()) if live is not None else 0,
            "same_as_batch": live is not None and bool(
                np.array_equal(live.depth, batch.depth, equal_nan=True)),
            "keeps_up": rate >= 0.97 * fps and dropped == 0 and bool(lags) and max(lags) <= 8,
        }
    finally:
        window.close()
        context.shutdown(10.0)


def _text(data: dict) -> str:
    verdict = "keeps up" if data["keeps_up"] else "FALLS BEHIND"
    return (f"{data['frames']} frames {data['width']}×{data['height']} from a replay camera at "
            f"{data['camera_fps']:g} frames/s: sweep ran at {data['achieved_fps']:.1f} frames/s "
            f"— {verdict}\n"
            f"live detector lag: max {data['max_lag_frames']} frames, mean "
            f"{data['mean_lag_frames']}; display {data['display_refreshes']} refreshes "
            f"({data['display_hz']} Hz)\n"
            f"camera buffer overruns: {data['camera_dropped_frames']} frames lost; "
            f"frames stored {data['frames_stored']}"
            f"{'' if data['all_frames_stored'] else ' (MISSING or damaged frames)'}; live depth "
            f"map {'equals' if data['same_as_batch'] else 'DIFFERS from'} the batch detection "
            f"({data['points']} points)")
