"""``ltstudio bench detect --backend numpy`` and ``--reuse-store``; the studio's kernel warm-up
starts without waiting for a compile."""
import json
import os

import pytest

from app.cli import main
from processing.spacetime import median_jit


def _json(capsys, *argv):
    code = main([*argv, "--json"])
    return code, json.loads(capsys.readouterr().out)


@pytest.mark.skipif(not median_jit.available(), reason="numba not installed")
def test_numpy_backend_finds_the_same_surface_and_leaves_the_environment(capsys):
    code, compiled = _json(capsys, "bench", "detect", "--frames", "12", "--resolution", "64x48")
    assert code == 0 and compiled["backend"] == "compiled" and compiled["same_surface"]
    code, numpy_only = _json(capsys, "bench", "detect", "--frames", "12", "--resolution",
                             "64x48", "--backend", "numpy")
    assert code == 0 and numpy_only["backend"] == "numpy" and numpy_only["same_surface"]
    assert numpy_only["coverage"] == compiled["coverage"]
    assert numpy_only["rms_error_frames"] == compiled["rms_error_frames"]
    assert "LTSTUDIO_MEDIAN" not in os.environ


def test_reuse_store_detects_the_sweep_written_before(capsys, tmp_path):
    store = tmp_path / "sweep.zarr"
    argv = ("bench", "detect", "--out-of-core", "--frames", "10", "--resolution", "48x32",
            "--store", str(store))
    code, written = _json(capsys, *argv)
    assert code == 0 and written["write_seconds"] > 0
    code, reused = _json(capsys, *argv, "--reuse-store")
    assert code == 0 and reused["write_seconds"] is None
    assert reused["coverage"] == written["coverage"] > 0
    assert main(["bench", "detect", "--out-of-core", "--frames", "11", "--resolution", "48x32",
                 "--store", str(store), "--reuse-store"]) != 0
    assert "expected (11, 32, 48) uint16" in capsys.readouterr().err
    assert main(["bench", "detect", "--out-of-core", "--reuse-store"]) != 0
    assert "--reuse-store needs --store" in capsys.readouterr().err


def test_studio_warm_up_runs_on_a_thread_of_its_own():
    from app.kernels import warm_up_in_background

    thread = warm_up_in_background()
    assert thread.daemon and thread.name == "kernel-warm-up"
    thread.join(timeout=120)
    assert not thread.is_alive()
