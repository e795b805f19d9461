"""``simulate scan|calibration --mode volume``, ``calibrate scanner`` in volume mode, and the
mode check of calibrations (small: 320×240, few sheets)."""
from __future__ import annotations

import json

import pytest

from app.cli import main
from processing.calibration.calibration_file import load_calibration
from processing.calibration.compatibility import calibration_mismatch, session_mode
from processing.io.session import open_session

#: the module's calibration (four orientations at 320×240) takes minutes on a busy machine
pytestmark = pytest.mark.timeout(1200)


def _run(capsys, *argv) -> dict:
    code = main([*argv, "--json"])
    out = capsys.readouterr().out
    assert code == 0, out
    return json.loads(out)


def test_a_volume_scan_session_carries_inclusions_and_the_mismatch(tmp_path, capsys):
    out = tmp_path / "scan"
    data = _run(capsys, "simulate", "scan", "--mode", "volume", "--shape", "cylinders",
                "--inclusions", "3", "--index-mismatch", "--frames", "3",
                "--resolution", "64x48", "--out", str(out))
    assert data["complete"] and data["mode"] == "volume"
    attributes = open_session(out).attributes
    camera = attributes["profile"]["camera"]
    assert camera["inclusions"] == 3 and camera["index_mismatch"] is True
    assert "needles" in camera["artifacts"] and camera["object"] == "cylinders"
    truth = attributes["ground_truth"]
    assert truth["setup"]["inclusions"] == 3 and truth["setup"]["index_mismatch"] is True
    assert len(truth["inclusions"]["centres_mm"]) == 3
    assert [c["position"] for c in truth["cylinders"]] == ["near", "middle", "far"]
    assert truth["cylinders"][0]["radius_mm"] == 5.0
    assert truth["index_mismatch"]["enabled"] and truth["index_mismatch"]["delta_n"] > 0
    assert session_mode(attributes) == "volume"


def test_bad_volume_options_are_refused(tmp_path, capsys):
    assert main(["simulate", "scan", "--index-mismatch", "--frames", "3", "--resolution",
                 "64x48", "--out", str(tmp_path / "a")]) != 0
    assert "--mode volume" in capsys.readouterr().err
    assert main(["simulate", "scan", "--mode", "volume", "--inclusions", "0", "--frames", "3",
                 "--resolution", "64x48", "--out", str(tmp_path / "b")]) != 0
    assert "--inclusions" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


@pytest.fixture(scope="module")
def volume_calibration(tmp_path_factory):
    folder = tmp_path_factory.mktemp("volume-calibration")
    session, calib = folder / "calib", folder / "calib.npz"
    assert main(["simulate", "calibration", "--mode", "volume", "--resolution", "320x240",
                 "--sheets", "6", "--out", str(session)]) == 0
    assert main(["calibrate", "scanner", str(session), "--out", str(calib), "--json"]) == 0
    return session, calib


def test_a_volume_calibration_is_captured_and_fitted_against_the_rig_truth(volume_calibration,
                                                                          capsys):
    session, calib = volume_calibration
    attributes = open_session(session).attributes
    assert session_mode(attributes) == "volume"
    assert attributes["ground_truth"]["geometry"]["mode"] == "volume"
    calibration = load_calibration(calib)
    assert calibration.metadata["mode"] == "volume"
    assert "(330, 25, 0)" in calibration.metadata["laser_direction"]   # the side projector
    from processing.calibration.evaluation import ground_truth_report
    truth = ground_truth_report(calibration, attributes["ground_truth"])
    # the default orientations (two plates per side) observe each sheet's tilt: with one per
    # side (340°, 160°) the triangulation was 0.17 mm RMS off the rig truth, p95 0.31 mm
    assert calibration.metadata["orientations_deg"] == pytest.approx([340, 320, 160, 140])
    assert truth["ray_error_mm"] < 0.03
    assert truth["triangulation_error_mm"] < 0.045
    assert truth["triangulation_error_p95_mm"] < 0.08
    assert truth["triangulated_fraction"] > 0.95
    # no ray is extrapolated from two front (or two back) plates a few mm apart in depth:
    # those were up to 1.2 mm off the true ray
    assert truth["ray_error_max_mm"] < 0.1
    assert calibration.rays.calibrated.sum() > 10000


class _Calibration:
    def __init__(self, metadata):
        self.resolution = (320, 240)
        self.metadata = metadata


def test_the_mode_check_names_both_modes():
    surface, volume = _Calibration({}), _Calibration({"mode": "volume"})
    problem = calibration_mismatch(surface, mode="volume", calibration_name="surf.npz",
                                   data_name="the frames of scan")
    assert "surf.npz is a surface-mode calibration" in problem and "volume-mode scan" in problem
    problem = calibration_mismatch(volume, mode="surface")
    assert "volume-mode calibration" in problem and "surface-mode scan" in problem
    assert calibration_mismatch(volume, mode="volume") is None
    assert calibration_mismatch(surface, mode="surface") is None
    assert calibration_mismatch(surface, mode=None) is None
    assert session_mode({}) is None
    assert session_mode({"profile": {"camera": {"mode": "surface"}}}) == "surface"


def test_reconstruct_surface_refuses_a_volume_calibration_for_a_surface_session(
        volume_calibration, tmp_path, capsys):
    _, calib = volume_calibration
    scan = tmp_path / "surface-scan"
    assert main(["simulate", "scan", "--frames", "3", "--resolution", "320x240",
                 "--out", str(scan)]) == 0
    capsys.readouterr()
    out = tmp_path / "mesh.ply"
    assert main(["reconstruct", "surface", str(scan), "--calibration", str(calib),
                 "--out", str(out)]) != 0
    err = capsys.readouterr().err
    assert "volume-mode calibration" in err and "surface-mode scan" in err
    assert not out.exists()
