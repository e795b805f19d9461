"""``ltstudio bench detect`` in its three modes, on tiny sweeps (the real figures are CLI runs)."""
import json

from app.cli import main


def _run(capsys, *argv):
    code = main(list(argv))
    return code, capsys.readouterr()


def test_batch_reports_both_throughputs_and_the_same_surface(capsys):
    code, out = _run(capsys, "bench", "detect", "--frames", "24", "--resolution", "96x64",
                     "--json")
    assert code == 0, out.err
    data = json.loads(out.out)
    assert data["same_surface"] is True
    assert data["mvoxel_per_s"] > 0 and data["reference_mvoxel_per_s"] > 0
    assert abs(data["speedup"] - data["reference_seconds"] / data["seconds"]) < 1e-9
    assert data["rms_error_frames"] < 0.2 and data["coverage"] > 0.5


def test_streaming_matches_batch(capsys):
    code, out = _run(capsys, "bench", "detect", "--streaming", "--frames", "20",
                     "--resolution", "80x60", "--json")
    assert code == 0
    data = json.loads(out.out)
    assert data["same_surface"] is True and data["lag_frames"] == 4
    assert data["frames_per_s"] > 0


def test_out_of_core_reports_peak_memory(capsys, tmp_path):
    for extra in ([], ["--dask"]):
        code, out = _run(capsys, "bench", "detect", "--out-of-core", "--frames", "20",
                         "--resolution", "80x60", "--store", str(tmp_path / "s.zarr"),
                         "--json", *extra)
        assert code == 0
        data = json.loads(out.out)
        assert data["peak_rss_mb"] > 0 and data["coverage"] > 0.5


def test_text_output_and_bad_resolution(capsys):
    code, out = _run(capsys, "bench", "detect", "--frames", "8", "--resolution", "40x32")
    assert code == 0 and "ratio" in out.out and "same surface: yes" in out.out
    code, out = _run(capsys, "bench", "detect", "--resolution", "big")
    assert code == 2 and "--resolution 'big'" in out.err and "WIDTHxHEIGHT" in out.err
