"""``ltstudio reconstruct surface`` on synthetic sessions with an exactly known geometry.

The calibration is orthographic (pixel (u, v) looks along +z from (0.1 u, 0.1 v, 0) mm) with
planar sheets z = 0.5 t mm, so a pixel whose surface is at sheet t_s triangulates to
(0.1 u, 0.1 v, 0.5 t_s) — the synthetic sweep's true depth map gives every point.
"""
import json

import numpy as np
import pytest
import tifffile

from app.cli import main
from processing.io.session import SessionWriter
from processing.mesh.export import read_mesh_file
from processing.rig.shapes import turntable_rotation
from processing.spacetime.synthetic import iter_frames, true_depth
from tests.calibrations import write_orthographic_calibration

WIDTH, HEIGHT, FRAMES = 64, 48, 40


def write_calibration(path, width=WIDTH, height=HEIGHT, metadata=None):
    return write_orthographic_calibration(path, width, height, metadata=metadata)


def write_session(path, angles=(0.0,), *, dark=False, profile=None):
    depth = true_depth((HEIGHT, WIDTH), FRAMES, kind="sphere")
    writer = SessionWriter.create(path, profile=profile or {},
                                  plan={"name": "sweep", "params": {}},
                                  capacity=FRAMES * len(angles))
    step = 0
    for angle in angles:
        for t, frame in enumerate(iter_frames(depth, FRAMES, seed=int(angle * 10))):
            image = np.zeros_like(frame) if dark else frame
            writer.append_frame(image, step_index=step,
                                metadata={"sheet": t, "angle_rad": angle, "laser_on": True})
            step += 1
    writer.finish(step)
    writer.close()
    return depth


def run(capsys, *argv):
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_reconstruct_two_orientations_exactly(tmp_path, capsys):
    calib = write_calibration(tmp_path / "calib.npz")
    truth = write_session(tmp_path / "scan", angles=(0.0, np.pi / 2))
    out, tif = tmp_path / "mesh.ply", tmp_path / "depth.tif"
    code, text, err = run(capsys, "reconstruct", "surface", str(tmp_path / "scan"),
                          "--calibration", str(calib), "--out", str(out),
                          "--depth-map", str(tif), "--json")
    assert code == 0, err
    data = json.loads(text)
    assert set(data) >= {"points", "triangles", "coverage", "seconds", "mvoxel_per_s"}
    assert data["points"] > 0.8 * 2 * np.isfinite(truth).sum()
    assert data["triangles"] > data["points"]
    assert 0.8 < data["coverage"] <= 1.0 and data["mvoxel_per_s"] > 0
    depth = tifffile.imread(tif)
    assert depth.shape == (2, HEIGHT, WIDTH) and depth.dtype == np.float32
    found = np.isfinite(depth[0])
    assert np.sqrt(np.mean((depth[0][found] - truth[found]) ** 2)) < 0.2
    mesh = read_mesh_file(out)
    assert mesh.n_points == data["points"] and mesh.n_cells == data["triangles"]
    # the first half of the points is orientation 0: exactly (0.1 u, 0.1 v, 0.5 t)
    points = np.asarray(mesh.points)
    v, u = np.nonzero(found)
    first = points[: len(v)]
    assert np.allclose(first[:, 0], 0.1 * u, atol=1e-4)
    assert np.allclose(first[:, 2], 0.5 * depth[0][found], atol=1e-3)
    # the second orientation was seen at 90°: merged, it is rotated back by −90° about +y
    second = points[len(v):]
    world = second @ turntable_rotation(np.pi / 2).T
    assert np.allclose(world[:, 1], 0.1 * np.nonzero(np.isfinite(depth[1]))[0], atol=1e-4)


def test_calibration_of_another_resolution(tmp_path, capsys):
    calib = write_calibration(tmp_path / "calib.npz", width=32, height=24)
    write_session(tmp_path / "scan")
    code, _, err = run(capsys, "reconstruct", "surface", str(tmp_path / "scan"),
                       "--calibration", str(calib), "--out", str(tmp_path / "m.ply"))
    assert code == 2 and "32×24" in err and "64×48" in err and err.count("\n") == 1
    assert not (tmp_path / "m.ply").exists()


def test_missing_calibration_file(tmp_path, capsys):
    write_session(tmp_path / "scan")
    code, _, err = run(capsys, "reconstruct", "surface", str(tmp_path / "scan"),
                       "--calibration", str(tmp_path / "none.npz"),
                       "--out", str(tmp_path / "m.ply"))
    assert code == 2 and "none.npz: calibration file not found" in err


def test_all_dark_sweep(tmp_path, capsys):
    calib = write_calibration(tmp_path / "calib.npz")
    write_session(tmp_path / "scan", dark=True)
    code, _, err = run(capsys, "reconstruct", "surface", str(tmp_path / "scan"),
                       "--calibration", str(calib), "--out", str(tmp_path / "m.ply"))
    assert code == 2 and "all dark" in err
    assert not (tmp_path / "m.ply").exists()


def test_parameters_that_find_nothing(tmp_path, capsys):
    calib = write_calibration(tmp_path / "calib.npz")
    write_session(tmp_path / "scan")
    params = tmp_path / "strict.toml"
    params.write_text("[detection]\ntheta_t = -1e9\n")
    code, _, err = run(capsys, "reconstruct", "surface", str(tmp_path / "scan"),
                       "--calibration", str(calib), "--out", str(tmp_path / "m.stl"),
                       "--params", str(params))
    assert code == 2 and "no surface found" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calib.npz", "scan", "strict.toml"]


@pytest.mark.parametrize("text, message", [("[detection]\ntheta_q = 1\n", "unknown"),
                                           ("[detection]\nn_min = -3\n", "n_min"),
                                           ("not toml [", "TOML")])
def test_bad_parameter_files(tmp_path, capsys, text, message):
    write_session(tmp_path / "scan")
    params = tmp_path / "p.toml"
    params.write_text(text)
    code, _, err = run(capsys, "reconstruct", "surface", str(tmp_path / "scan"),
                       "--calibration", str(tmp_path / "c.npz"), "--out",
                       str(tmp_path / "m.ply"), "--params", str(params))
    assert code == 2 and message in err


def test_not_a_session(tmp_path, capsys):
    code, _, err = run(capsys, "reconstruct", "surface", str(tmp_path / "nothing"),
                       "--calibration", str(write_calibration(tmp_path / "c.npz")), "--out",
                       str(tmp_path / "m.ply"))
    assert code == 2 and "no such session" in err


def test_calibration_of_another_sheet_count(tmp_path, capsys):
    """Sheet k of a 40-sheet scan is not sheet k of a 256-sheet calibration: refuse, don't guess."""
    calib = write_calibration(tmp_path / "calib.npz", metadata={"sheet_count": 256})
    write_session(tmp_path / "scan",
                  profile={"sheet_projector": {"plugin": "sim-sheet-projector", "url": "sim://rig",
                                               "sheet_count": FRAMES}})
    code, _, err = run(capsys, "reconstruct", "surface", str(tmp_path / "scan"),
                       "--calibration", str(calib), "--out", str(tmp_path / "m.ply"))
    assert code == 2 and "256-sheet" in err and f"{FRAMES} sheets" in err
    assert err.count("\n") == 1 and not (tmp_path / "m.ply").exists()
    write_calibration(tmp_path / "same.npz", metadata={"sheet_count": FRAMES})
    code, _, err = run(capsys, "reconstruct", "surface", str(tmp_path / "scan"),
                       "--calibration", str(tmp_path / "same.npz"), "--out", str(tmp_path / "m.ply"))
    assert code == 0, err
