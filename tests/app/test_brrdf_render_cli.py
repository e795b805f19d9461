"""``ltstudio brrdf render`` and ``brrdf export``: the JSON contract, the files, and one-line
refusals (exit 2) of bad input that leave nothing behind."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from processing.brrdf.geometry import sphere_angles
from processing.brrdf.grid import BispectralGrid, default_grid
from processing.brrdf.render import DEFAULT_MARGIN, REPRESENTATIONS
from processing.brrdf.reradiation import read_bfc, read_csv, resample

RENDER_KEYS = {"mean_srgb", "delta_e2000_to_bispectral"}


def bfc(shared_dir: Path, name: str = "TEXTYELL") -> Path:
    return shared_dir / "data" / "bispectral" / f"{name}.BFC"


def run(capsys, *argv: str) -> tuple[int, dict, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    data = json.loads(captured.out) if "--json" in argv and code == 0 else {}
    return code, data, captured.err


def render(capsys, material, out, *extra, illuminant="D65", representation="bispectral"):
    return run(capsys, "brrdf", "render", material, "--illuminant", illuminant,
               "--representation", representation, "--out", out, "--resolution", "96x80",
               *extra, "--json")


def test_render_json_contract_and_png(shared_dir, tmp_path, capsys):
    results = {}
    for representation in REPRESENTATIONS:
        out = tmp_path / f"{representation}.png"
        code, data, err = render(capsys, bfc(shared_dir), out, representation=representation)
        assert code == 0, err
        assert set(data) == RENDER_KEYS
        assert set(data["delta_e2000_to_bispectral"]) == {"mean", "p95"}
        results[representation] = data
        # the PNG: 8-bit sRGB of the size asked for; black off the lit, visible sphere, and
        # its mean over the sphere is `mean_srgb`
        image = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
        assert image.shape == (80, 96, 3) and image.dtype == np.uint8
        mask = sphere_angles(math.radians(45.0), (96, 80), margin=DEFAULT_MARGIN).mask
        assert np.all(image[~mask] == 0)
        mean = image[..., ::-1][mask].mean(axis=0) / 255.0
        np.testing.assert_allclose(mean, data["mean_srgb"], atol=1.0 / 255)
    assert results["bispectral"]["delta_e2000_to_bispectral"] == {"mean": 0.0, "p95": 0.0}
    error = {r: d["delta_e2000_to_bispectral"]["mean"] for r, d in results.items()}
    assert error["rgbxrgb-reduced"] < error["rgbxrgb"] and error["rgbxrgb"] > 2
    assert sorted(os.listdir(tmp_path)) == sorted(f"{r}.png" for r in REPRESENTATIONS)


def test_render_text_output_and_illuminants(shared_dir, tmp_path, capsys):
    code = main(["brrdf", "render", str(bfc(shared_dir, "CIBA12")), "--illuminant", "led:400",
                 "--representation", "spectral", "--out", str(tmp_path / "a.png"),
                 "--resolution", "32x32", "--beta", "0"])
    out = capsys.readouterr().out
    assert code == 0 and "ΔE2000" in out and out.count("\n") == 1
    for illuminant in ("A", "F11", "blackbody:5600"):
        code, data, err = render(capsys, bfc(shared_dir, "CIBA12"), tmp_path / "b.png",
                                 illuminant=illuminant, representation="rgb")
        assert code == 0, err
        assert all(0.0 <= v <= 1.0 for v in data["mean_srgb"])


def test_render_takes_a_csv_matrix(shared_dir, tmp_path, capsys):
    """A CSV export of the same matrix renders the same."""
    from processing.brrdf.reradiation import write_csv

    csv_path = write_csv(tmp_path / "yellow.csv", read_bfc(bfc(shared_dir)))
    _, from_bfc, _ = render(capsys, bfc(shared_dir), tmp_path / "a.png", representation="rgb")
    code, from_csv, err = render(capsys, csv_path, tmp_path / "b.png", representation="rgb")
    assert code == 0, err
    assert from_csv == from_bfc


def _one_line_refusal(code: int, err: str) -> None:
    assert code == 2
    assert err.startswith("ltstudio: error: ") and err.count("\n") == 1


@pytest.mark.parametrize("case", ["garbled", "truncated", "narrow", "illuminant",
                                  "representation", "unwritable", "not-png", "below-a-file",
                                  "missing", "suffix", "beta", "resolution"])
def test_render_refuses_bad_input_in_one_line(shared_dir, tmp_path, capsys, case):
    material, out = bfc(shared_dir), tmp_path / "out.png"
    illuminant, representation, extra = "D65", "bispectral", []
    if case == "garbled":
        material = tmp_path / "garbled.BFC"
        material.write_bytes(b"BFC-450 Matrix File\r\n380\t780\tten\t49\t300\t10\r\n")
    elif case == "truncated":
        material = tmp_path / "truncated.BFC"
        material.write_bytes(b"".join(bfc(shared_dir).read_bytes().splitlines(True)[:30]))
    elif case == "narrow":                 # a matrix on another wavelength range
        material = tmp_path / "narrow.csv"
        wl = list(range(450, 701, 10))
        rows = [",".join(["nm", *map(str, wl)])]
        rows += [",".join([str(o), *("0.5" if o == i else "0" for i in wl)]) for o in wl]
        material.write_text("\n".join(rows) + "\n")
    elif case == "illuminant":
        illuminant = "D75"
    elif case == "representation":
        representation = "hyperspectral"
    elif case == "unwritable":
        out = Path("/proc/brrdf-render.png")
    elif case == "not-png":
        out = tmp_path / "out.jpg"
    elif case == "below-a-file":
        (tmp_path / "file").write_text("x")
        out = tmp_path / "file" / "out.png"
    elif case == "missing":
        material = tmp_path / "nowhere.BFC"
    elif case == "suffix":
        material = tmp_path / "material.json"
        material.write_text("{}")
    elif case == "beta":
        extra = ["--beta", "200"]
    elif case == "resolution":
        extra = ["--resolution", "big"]
    before = sorted(os.listdir(tmp_path))
    code, _, err = render(capsys, material, out, *extra, illuminant=illuminant,
                          representation=representation)
    _one_line_refusal(code, err)
    assert sorted(os.listdir(tmp_path)) == before                  # nothing half-written


# -- tables ----------------------------------------------------------------------------------------
def lambertian_store(path: Path, values: np.ndarray, grid: BispectralGrid) -> Path:
    from processing.brrdf.store import write_brrdf
    from processing.brrdf.table import BrrdfTable

    table = BrrdfTable.from_function(grid, lambda *angles: values, bins=(6, 6, 6),
                                     metadata={"material": {"name": "test"}})
    return write_brrdf(path, table)


def test_render_a_table_as_its_matrix(shared_dir, tmp_path, capsys):
    """A table that holds a BFC's matrix at every angle renders as the BFC itself."""
    grid = default_grid()
    values = resample(read_bfc(bfc(shared_dir)), grid)
    store = lambertian_store(tmp_path / "BRRDF.zarr", values, grid)
    for representation in ("bispectral", "rgbxrgb", "rgbxrgb-reduced"):
        code, from_table, err = render(capsys, store, tmp_path / "t.png", illuminant="led:400",
                                       representation=representation)
        assert code == 0, err
        _, from_bfc, _ = render(capsys, bfc(shared_dir), tmp_path / "b.png",
                                illuminant="led:400", representation=representation)
        np.testing.assert_allclose(from_table["mean_srgb"], from_bfc["mean_srgb"], atol=1e-6)
        for key in ("mean", "p95"):
            assert from_table["delta_e2000_to_bispectral"][key] == pytest.approx(
                from_bfc["delta_e2000_to_bispectral"][key], abs=1e-3)


def test_render_refuses_a_table_on_another_wavelength_range(tmp_path, capsys):
    grid = BispectralGrid.regular((500.0, 700.0), (500.0, 700.0), 20.0)
    store = lambertian_store(tmp_path / "narrow.zarr", np.full(grid.n_pairs, 0.1), grid)
    before = sorted(os.listdir(tmp_path))
    code, _, err = render(capsys, store, tmp_path / "out.png")
    _one_line_refusal(code, err)
    assert str(store) in err and "400–700 nm" in err
    assert sorted(os.listdir(tmp_path)) == before


def test_render_refuses_a_damaged_store(shared_dir, tmp_path, capsys):
    grid = default_grid()
    store = lambertian_store(tmp_path / "BRRDF.zarr", np.full(grid.n_pairs, 0.1), grid)
    (store / "zarr.json").write_text("{not json")
    code, _, err = render(capsys, store, tmp_path / "out.png")
    _one_line_refusal(code, err)
    assert not (tmp_path / "out.png").exists()


# -- export ----------------------------------------------------------------------------------------
def angular_store(path: Path, grid: BispectralGrid) -> tuple[Path, object]:
    """A table whose pairs vary with the angles: f̃_k = (k + 1)/K · (1 + cos θ_o sin θ_i) + φ_d/10."""
    from processing.brrdf.store import read_brrdf, write_brrdf
    from processing.brrdf.table import BrrdfTable

    scale = (np.arange(grid.n_pairs) + 1.0) / grid.n_pairs

    def function(theta_o, theta_i, phi_d):
        return (scale * (1 + np.cos(theta_o) * np.sin(theta_i))[..., None]
                + (phi_d / 10)[..., None])

    write_brrdf(path, BrrdfTable.from_function(grid, function, bins=(6, 6, 6)))
    return path, read_brrdf(path)


@pytest.mark.parametrize("suffix, reader", [(".BFC", read_bfc), (".csv", read_csv)])
def test_export_one_angle(tmp_path, capsys, suffix, reader):
    grid = default_grid()
    store, table = angular_store(tmp_path / "BRRDF.zarr", grid)
    out = tmp_path / f"matrix{suffix}"
    # 37.5°, 52.5°, 75°: bin centres of the 6³ table, so the lookup is the stored bin
    code, data, err = run(capsys, "brrdf", "export", store, "--angle", "37.5,52.5,75",
                          "--out", out, "--json")
    assert code == 0, err
    assert data["angle_deg"] == [37.5, 52.5, 75.0] and data["pairs"] == grid.n_pairs
    matrix = reader(out)
    np.testing.assert_array_equal(matrix.emission_nm, grid.emission_nm)
    np.testing.assert_array_equal(matrix.excitation_nm, grid.excitation_nm)
    theta_o, theta_i, phi_d = np.radians([37.5, 52.5, 75.0])
    truth = ((np.arange(grid.n_pairs) + 1.0) / grid.n_pairs
             * (1 + math.cos(theta_o) * math.sin(theta_i)) + phi_d / 10)
    np.testing.assert_allclose(grid.from_matrix(matrix.values), truth, rtol=1e-6)
    np.testing.assert_array_equal(grid.from_matrix(matrix.values),
                                  table.lookup(theta_o, theta_i, phi_d))
    upper = grid.excitation_nm[None, :] > grid.emission_nm[:, None]
    assert np.all(matrix.values[upper] == 0.0)
    assert sorted(os.listdir(tmp_path)) == sorted(["BRRDF.zarr", out.name])


@pytest.mark.parametrize("case", ["two-angles", "theta-range", "phi-range", "words", "suffix",
                                  "not-a-table", "missing", "unwritable"])
def test_export_refuses_bad_input_in_one_line(shared_dir, tmp_path, capsys, case):
    store, _ = angular_store(tmp_path / "BRRDF.zarr", default_grid())
    angle, out = "10,20,30", tmp_path / "out.BFC"
    if case == "two-angles":
        angle = "10,20"
    elif case == "theta-range":
        angle = "95,0,0"
    elif case == "phi-range":
        angle = "0,0,-5"
    elif case == "words":
        angle = "a,b,c"
    elif case == "suffix":
        out = tmp_path / "out.txt"
    elif case == "not-a-table":
        store = bfc(shared_dir)
    elif case == "missing":
        store = tmp_path / "nowhere.zarr"
    elif case == "unwritable":
        out = Path("/proc/brrdf-export.BFC")
    before = sorted(os.listdir(tmp_path))
    code, _, err = run(capsys, "brrdf", "export", store, "--angle", angle, "--out", out)
    _one_line_refusal(code, err)
    assert sorted(os.listdir(tmp_path)) == before
