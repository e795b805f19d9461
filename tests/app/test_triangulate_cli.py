"""`ltstudio triangulate`: CSV u, v, t in, x, y, z out, against an analytic calibration."""
from __future__ import annotations

import json

import numpy as np

from app.cli import main
from tests.calibrations import write_parallel_calibration


def _parallel_calibration(path):
    """Rays along +z through (x, y) = (−u, −v) mm; planar sheets z = 2 t + 0.1 x."""
    write_parallel_calibration(path, 30, 20, sheets=5, samples=300,
                               bounds_mm=[[-40.0, -30, -60], [10, 10, 60]])


def test_triangulate_csv_and_json(tmp_path, capsys):
    _parallel_calibration(tmp_path / "c.npz")
    (tmp_path / "p.csv").write_text("u,v,t\n3,4,1.5\n10,2,0\n500,1,1\n")
    assert main(["triangulate", "--calibration", str(tmp_path / "c.npz"),
                 "--points", str(tmp_path / "p.csv")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "x,y,z" and lines[3] == "nan,nan,nan"
    np.testing.assert_allclose([float(v) for v in lines[1].split(",")], [-3, -4, 3 - 0.3],
                               atol=1e-9)
    assert main(["triangulate", "--calibration", str(tmp_path / "c.npz"),
                 "--points", str(tmp_path / "p.csv"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["valid"] == 2 and data["points"][2] == [None, None, None]
    np.testing.assert_allclose(data["points"][1], [-10, -2, -1.0], atol=1e-9)


def test_triangulate_bad_input(tmp_path, capsys):
    (tmp_path / "p.csv").write_text("1,2\n")
    (tmp_path / "bad.npz").write_bytes(b"junk")
    assert main(["triangulate", "--calibration", str(tmp_path / "bad.npz"),
                 "--points", str(tmp_path / "p.csv")]) == 2
    assert "expected 3 values" in capsys.readouterr().err
    (tmp_path / "p.csv").write_text("1,2,3\n")
    assert main(["triangulate", "--calibration", str(tmp_path / "bad.npz"),
                 "--points", str(tmp_path / "p.csv")]) == 2
    assert "bad.npz: not a calibration file (text, not an .npz archive)" in capsys.readouterr().err
