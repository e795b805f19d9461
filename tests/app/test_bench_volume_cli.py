"""``ltstudio bench volume`` at a small size: the JSON contract, the accuracy against the
analytic object in memory and out of core (a Zarr store, downsampled), refused options."""
from __future__ import annotations

import json

import pytest
import zarr

from app.cli import main

KEYS = {"size", "stack_mvoxel", "stack_gb", "out_of_core", "store", "write_seconds", "cpu_seconds",
        "stage_seconds", "seconds", "mvoxel_per_s", "peak_rss_mb", "rss_before_mb",
        "peak_is_of_reconstruction_only", "shape", "voxel_mm", "downsample", "object_voxels",
        "mesh_triangles", "shadows", "accuracy", "load_average", "cpus"}


def _bench(capsys, *argv) -> dict:
    code = main(["bench", "volume", *argv, "--json"])
    out = capsys.readouterr().out
    assert code == 0, out
    return json.loads(out)


def test_in_memory_against_the_analytic_object(capsys):
    data = _bench(capsys, "--size", "160x96x128")
    assert KEYS <= set(data)
    assert data["size"] == {"u": 160, "v": 96, "t": 128} and not data["out_of_core"]
    assert set(data["stage_seconds"]) == {"reference", "segmentation", "shadows", "horizontal",
                                          "resampling", "isosurface"}
    assert data["mvoxel_per_s"] == pytest.approx(data["stack_mvoxel"] / data["seconds"], rel=1e-2)
    assert data["shadows"] == 2                              # both inclusions traced
    # the box fills ~80 % of the field in each axis: about that many voxels of the volume
    z, y, x = data["shape"]
    assert 0.8 * 128 < z < 128 and 0.8 * 96 < y < 96 and 0.8 * 160 < x < 160
    assert data["accuracy"]["surface_rms_voxels"] < 0.2
    assert data["accuracy"]["iou"] > 0.99
    assert data["peak_rss_mb"] >= data["rss_before_mb"] > 0


def test_out_of_core_from_a_store_downsampled(capsys, tmp_path):
    store = tmp_path / "frames.zarr"
    data = _bench(capsys, "--size", "160x96x128", "--out-of-core", "--store", str(store))
    assert data["out_of_core"] and data["downsample"] == 2 and data["voxel_mm"] == 0.2
    assert zarr.open_array(str(store), mode="r").shape == (128, 96, 160)
    z, y, x = data["shape"]
    assert 0.4 * 128 < z < 64 and 0.4 * 96 < y < 48 and 0.4 * 160 < x < 80
    assert data["accuracy"]["iou"] > 0.98
    assert data["accuracy"]["surface_rms_voxels"] < 0.3


def test_bad_options_are_refused(capsys, tmp_path):
    assert main(["bench", "volume", "--size", "500x300"]) != 0
    assert "UxVxT" in capsys.readouterr().err
    assert main(["bench", "volume", "--store", str(tmp_path / "s")]) != 0
    assert "--out-of-core" in capsys.readouterr().err
