"""``ltstudio simulate bench``: the renderer's speed report (issue 14's virtual-rig figures)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from tests.cli_server import run as cli_run

REPO = Path(__file__).resolve().parents[2]


def test_the_bench_reports_warm_up_precompute_sweep_and_live_rate():
    done = cli_run([sys.executable, "-m", "app", "simulate", "bench", "--resolution",
                    "96x72", "--frames", "6", "--live-seconds", "0.5", "--json"],
                   cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert data["frames"] == 6 and data["kernel_warm_up_s"] >= 0
    (sweep,) = data["sweeps"]
    assert sweep["resolution"] == "96x72"
    assert 0 < sweep["precompute_s"] <= sweep["sweep_s"]
    assert abs(sweep["frames_s"] - sweep["frame_ms"] * 6 / 1000) < 0.01 + 0.05 * sweep["frames_s"]
    assert data["live"]["frames"] > 0 and data["live"]["frames_per_s"] > 0
