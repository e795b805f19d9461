"""`ltstudio calibrate intrinsics` on the real ciclop captures; bad input exits 2."""
from __future__ import annotations

import json

import pytest

from app.cli import main


def test_intrinsics_json_matches_reference(shared_dir, capsys):
    files = sorted(str(p) for p in (shared_dir / "data/calibration/ciclop-chessboard")
                   .glob("frame*.jpg"))
    assert main(["calibrate", "intrinsics", *files, "--board", "chessboard", "--corners",
                 "11x6", "--square-mm", "25", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"rms_px", "fx", "fy", "cx", "cy", "dist", "views_used", "views_rejected",
            "image_size"} <= set(data)
    assert data["fx"] == pytest.approx(1429.67, rel=1e-3)
    assert data["fy"] == pytest.approx(1430.39, rel=1e-3)
    assert abs(data["cx"] - 478.03) < 1 and abs(data["cy"] - 642.60) < 1
    assert abs(data["rms_px"] - 0.2415) < 0.01
    assert len(data["dist"]) == 5 and data["image_size"] == [960, 1280]
    assert len(data["views_used"]) == 16 and data["views_rejected"] == []


@pytest.mark.parametrize("args, message", [
    (["--corners", "11by6"], "--corners must look like 11x6"),
    ([], "no readable image"),
])
def test_intrinsics_bad_input(tmp_path, capsys, args, message):
    assert main(["calibrate", "intrinsics", str(tmp_path / "none.png"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
