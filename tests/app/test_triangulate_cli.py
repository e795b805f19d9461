"""`ltstudio triangulate`: CSV u, v, t in, x, y, z out, against an analytic calibration."""
from __future__ import annotations

import json

import numpy as np

from app.cli import main
from processing.calibration.calibration_file import ScannerCalibration, save_calibration
from processing.calibration.rays import RayField
from processing.calibration.sheets import fit_sheet_model


def _parallel_calibration(path):
    """Rays along +z through (x, y) = (−u, −v) mm; planar sheets z = 2 t + 0.1 x."""
    vv, uu = np.mgrid[0:20, 0:30].astype(float)
    origin = np.stack([-uu, -vv, np.full_like(uu, -50.0)], axis=-1)
    direction = np.broadcast_to([0.0, 0.0, 1.0], origin.shape).copy()
    rays = RayField(origin, direction, np.zeros(uu.shape), np.full(uu.shape, 2))
    rng = np.random.default_rng(0)
    x, y, t = rng.uniform(-30, 0, 300), rng.uniform(-20, 0, 300), rng.integers(0, 5, 300)
    sheets = fit_sheet_model(np.column_stack([x, y, 2 * t + 0.1 * x]), t.astype(float))
    save_calibration(path, ScannerCalibration(rays, sheets,
                                              np.array([[-40.0, -30, -60], [10, 10, 60]])))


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
