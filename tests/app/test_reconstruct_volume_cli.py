"""``ltstudio reconstruct volume`` on a session of a synthetic volume sweep."""
import json

import numpy as np
import pytest

from app.cli import main
from processing.calibration.calibration_file import save_calibration
from processing.io.session import SessionWriter
from processing.volume.formats import read_ome_zarr
from processing.volume.synthetic import render_sweep, sphere, synthetic_volume_calibration

WIDTH, HEIGHT, SHEETS = 240, 180, 36


def write_session(path, frames):
    writer = SessionWriter.create(path, profile={}, plan={"name": "sweep", "params": {}},
                                  capacity=len(frames))
    for t, frame in enumerate(frames):
        writer.append_frame(frame, step_index=t, metadata={"sheet": t, "laser_on": True})
    writer.finish(len(frames))
    writer.close()


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("volume")
    calibration = synthetic_volume_calibration(WIDTH, HEIGHT, SHEETS, tilt=0.01)
    save_calibration(folder / "calib.npz", calibration)
    surface = synthetic_volume_calibration(WIDTH, HEIGHT, SHEETS, mode="surface")
    surface.metadata.pop("mode")
    save_calibration(folder / "surface.npz", surface)
    write_session(folder / "scan", render_sweep(calibration, sphere((0, 0, 0), 4.0),
                                                sheets=SHEETS, noise=10.0))
    return folder


def run(capsys, *argv):
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_reconstruct_volume_writes_every_output(scan, tmp_path, capsys):
    out, mesh, tif, vti = (tmp_path / n for n in ("v.ome.zarr", "m.ply", "s.tif", "v.vti"))
    code, text, err = run(capsys, "reconstruct", "volume", str(scan / "scan"), "--calibration",
                          str(scan / "calib.npz"), "--out", str(out), "--mesh", str(mesh),
                          "--tiff", str(tif), "--vti", str(vti), "--voxel-mm", "0.1", "--json")
    assert code == 0, err
    data = json.loads(text)
    assert set(data) >= {"shape", "voxel_mm", "object_voxels", "mesh_triangles", "seconds",
                         "ground_truth"}
    assert data["ground_truth"] is None                   # not a rig session
    volume, origin, voxel = read_ome_zarr(out)
    assert list(volume.shape) == data["shape"] and voxel == data["voxel_mm"] == 0.1
    assert int((volume >= 0.5).sum()) == data["object_voxels"]
    expected = 4 / 3 * np.pi * 4.0 ** 3 / 0.1 ** 3
    assert data["object_voxels"] == pytest.approx(expected, rel=0.05)
    assert mesh.stat().st_size > 0 and tif.stat().st_size > 0 and vti.stat().st_size > 0
    assert data["mesh_triangles"] > 1000


@pytest.mark.parametrize("calib, message", [
    ("surface.npz", "made for surface scans"),
])
def test_surface_calibration_refused_and_nothing_written(scan, tmp_path, capsys, calib,
                                                         message):
    out, mesh = tmp_path / "v.ome.zarr", tmp_path / "m.ply"
    code, _, err = run(capsys, "reconstruct", "volume", str(scan / "scan"), "--calibration",
                       str(scan / calib), "--out", str(out), "--mesh", str(mesh))
    assert code != 0 and message in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_bad_output_names(scan, tmp_path, capsys):
    code, _, err = run(capsys, "reconstruct", "volume", str(scan / "scan"), "--calibration",
                       str(scan / "calib.npz"), "--out", str(tmp_path / "v.tif"))
    assert code != 0 and "--out must be an OME-Zarr folder" in err
