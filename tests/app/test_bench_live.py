"""``ltstudio bench-live``: the studio window keeps up with a replayed camera (small sweep)."""
import json
import os
import sys

from tests.cli_server import run as cli_run


def test_the_live_viewer_keeps_up_stores_every_frame_and_matches_batch(tmp_path):
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    done = cli_run([sys.executable, "-m", "app", "bench-live", "--frames", "24",
                    "--resolution", "160x120", "--fps", "20", "--json"],
                   capture_output=True, text=True, env=env, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    data = json.loads(done.stdout)
    assert data["frames_stored"] == 24 and data["all_frames_stored"]
    assert data["camera_dropped_frames"] == 0 and data["keeps_up"]
    assert 19.0 <= data["achieved_fps"] <= 20.5         # the camera's clock sets the pace
    assert data["max_lag_frames"] <= 5                  # detection follows a few frames behind
    assert data["same_as_batch"] and data["points"] > 100
    assert data["display_refreshes"] > 0


def test_bad_arguments_are_one_line_errors(tmp_path):
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    done = cli_run([sys.executable, "-m", "app", "bench-live", "--fps", "0"],
                   capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 2 and "--fps must be > 0" in done.stderr
    done = cli_run([sys.executable, "-m", "app", "bench-live", "--session",
                    str(tmp_path / "nothing")], capture_output=True, text=True, env=env,
                   timeout=60)
    assert done.returncode == 2 and "nothing" in done.stderr
