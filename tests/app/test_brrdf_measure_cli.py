"""``simulate brrdf``, ``brrdf plan`` and ``brrdf reconstruct`` on the virtual goniometer:
the measurement's error against the ground truth, its time against the full measurement, and
one-line refusals of bad input."""
from __future__ import annotations

import json
import sys

import pytest

from app.cli import main
from tests.cli_server import run as cli_run

SMALL = ["--resolution", "64x48", "--angles", "0:150:30", "--key-angles", "0,60,150"]


def run(capsys, *argv):
    code = main([*map(str, argv)])
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 and "--json" in argv else None), out.err


@pytest.fixture(scope="module")
def small_session(tmp_path_factory):
    out = tmp_path_factory.mktemp("brrdf") / "session"
    done = cli_run([sys.executable, "-m", "app", "simulate", "brrdf", "--material",
                    "TEXTYELL", *SMALL, "--out", str(out), "--json"],
                   capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return out, json.loads(done.stdout)


def test_a_small_simulated_measurement_reconstructs_with_the_ground_truths_figures(
        small_session, tmp_path, capsys):
    session, simulated = small_session
    assert simulated["complete"] and simulated["captures"] == 3 * 170 + 3 * 5
    assert len(simulated["pairs"]) == 5
    code, data, err = run(capsys, "brrdf", "reconstruct", session, "--out",
                          tmp_path / "b.zarr", "--json")
    assert code == 0, err
    assert data["bins"] == [32, 32, 32] and len(data["pairs_measured"]) == 5
    assert data["captures"] == simulated["captures"]
    truth = data["ground_truth"]
    assert set(truth) >= {"relative_rms_error", "relative_rms_error_diffuse",
                          "psnr_highlight_db", "psnr_rest_db"}
    assert truth["relative_rms_error"] < 0.05          # tiny image: a loose check only
    code, rendered, err = run(capsys, "brrdf", "render", tmp_path / "b.zarr", "--illuminant",
                              "D65", "--representation", "spectral", "--out",
                              tmp_path / "b.png", "--json")
    assert code == 0, err and (tmp_path / "b.png").is_file()


def test_brrdf_plan_on_a_prior_reports_pairs_captures_and_hours(capsys):
    code, data, err = run(capsys, "brrdf", "plan", "--material", "TEXTYELL", "--json")
    assert code == 0, err
    assert len(data["pairs"]) == 5 and data["components"] >= 1
    assert data["captures_full"] == 31 * 170 and data["captures_planned"] == 3 * 170 + 28 * 5
    assert data["hours_full"] > 40 and data["speedup"] >= 12
    assert data["hours_planned"] == pytest.approx(data["hours_full"] / data["speedup"], rel=0.01)
    assert 0 < data["predicted_error"] < 0.05


def test_brrdf_plan_from_the_key_angles_of_a_session(small_session, capsys):
    session, simulated = small_session
    code, data, err = run(capsys, "brrdf", "plan", "--key-session", session, "--json")
    assert code == 0, err
    assert data["pairs"] == simulated["pairs"]
    assert data["captures_planned"] == simulated["captures"]


@pytest.mark.parametrize("argv, message", [
    (["brrdf", "plan", "--material", "TEXTYELL", "--pairs", "171"], "more pairs than"),
    (["brrdf", "plan", "--material", "NOSUCH"], "NOSUCH"),
    (["simulate", "brrdf", "--material", "TEXTYELL", "--key-angles", "0,45", "--angles",
      "0:150:30"], "45°"),
])
def test_bad_plans_are_one_line_refusals(tmp_path, capsys, argv, message):
    code, _, err = run(capsys, *argv, *(["--out", tmp_path / "s"] if argv[0] == "simulate"
                                        else []))
    assert code == 2 and message in err and err.count("\n") == 1
    assert not (tmp_path / "s").exists()


def test_a_matrix_on_another_wavelength_range_and_a_garbled_bfc_are_refused(tmp_path, capsys):
    narrow = tmp_path / "narrow.csv"
    narrow.write_text("emission,450,470\n450,0.5,0\n470,0.1,0.6\n")
    code, _, err = run(capsys, "brrdf", "plan", "--material", narrow)
    assert code == 2 and "narrow.csv" in err and "grid" in err and err.count("\n") == 1
    garbled = tmp_path / "bad.BFC"
    garbled.write_bytes(b"BFC-450 Matrix File\r\n380 780 10 49 300\r\n\x00\x17garbage")
    code, _, err = run(capsys, "simulate", "brrdf", "--material", garbled, "--out",
                       tmp_path / "s")
    assert code == 2 and "bad.BFC" in err and err.count("\n") == 1
    assert not (tmp_path / "s").exists()


def test_a_session_without_key_angles_is_refused(tmp_path, capsys):
    code, _, _ = run(capsys, "acquire", "count", "-p", "n=2", "--out", tmp_path / "count")
    assert code == 0
    code, _, err = run(capsys, "brrdf", "reconstruct", tmp_path / "count", "--out",
                       tmp_path / "b.zarr")
    assert code == 2 and "not a BRRDF measurement" in err
    assert not (tmp_path / "b.zarr").exists()
    code, _, err = run(capsys, "brrdf", "plan", "--key-session", tmp_path / "count")
    assert code == 2 and "count" in err and err.count("\n") == 1


@pytest.mark.slow
def test_the_fluorescent_green_meets_the_error_bars_at_the_goniometers_resolution(tmp_path,
                                                                                 capsys):
    """POLGREE (the hardest of the 4 shipped materials): 3 key angles + 5 pairs at the other
    angles (5° steps, 0°–150°) at the goniometer's 320 × 240 and default noise — the issue's
    bars; `ltstudio bench brrdf` gives the whole table."""
    session = tmp_path / "polgree"
    code, simulated, err = run(capsys, "simulate", "brrdf", "--material", "POLGREE", "--out",
                               session, "--json")
    assert code == 0, err
    code, data, err = run(capsys, "brrdf", "reconstruct", session, "--out",
                          tmp_path / "p.zarr", "--json")
    assert code == 0, err
    truth = data["ground_truth"]
    assert truth["relative_rms_error_diffuse"] <= 0.02
    assert truth["relative_rms_error"] <= 0.05
    from processing.brrdf.timing import full_measurement_hours, parse_angle_range
    full = full_measurement_hours(parse_angle_range("0:150:5"), 170)
    assert full / simulated["hours"] >= 12               # the planned against the full
