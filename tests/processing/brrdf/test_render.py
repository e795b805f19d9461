"""Rendering previews: each representation against analytic truth, the Fichet et al. reduction
against the seed's integration on the four measured materials, the sphere and its files."""
from __future__ import annotations

import math
import os

import cv2
import numpy as np
import pytest

from processing.brrdf import colour, render
from processing.brrdf.errors import BrrdfError
from processing.brrdf.geometry import sphere_angles
from processing.brrdf.grid import BispectralGrid, default_grid
from processing.brrdf.materials import builtin_material
from processing.brrdf.reradiation import ReradiationMatrix, read_bfc, resample
from processing.brrdf.table import BrrdfTable
from processing.io.atomic import WriteError

NAMES = ("CIBA12", "HERPIORA", "POLGREE", "TEXTYELL")
GRID = default_grid()
#: A small view keeps the tests quick; the metrics are over every lit, visible pixel.
VIEW = render.SphereView(resolution=(64, 64))


def material(shared_dir, name: str) -> ReradiationMatrix:
    return read_bfc(shared_dir / "data" / "bispectral" / f"{name}.BFC")


def diagonal_only(matrix: ReradiationMatrix) -> ReradiationMatrix:
    """The same reflectance without any fluorescence."""
    on_diagonal = np.abs(matrix.emission_nm[:, None] - matrix.excitation_nm[None, :]) < 1e-6
    return ReradiationMatrix(matrix.emission_nm, matrix.excitation_nm,
                             np.where(on_diagonal, matrix.values, 0.0), source="diagonal")


def white(reflectance: float = 1.0) -> ReradiationMatrix:
    wavelengths = np.arange(300.0, 781.0, 10.0)
    return ReradiationMatrix(wavelengths, wavelengths, reflectance * np.eye(wavelengths.size),
                             source="white")


# -- analytic truth --------------------------------------------------------------------------------
@pytest.mark.parametrize("illuminant", ["D65", "A", "F11", "blackbody:5600", "led:400"])
def test_a_non_fluorescent_material_renders_bispectral_as_spectral(shared_dir, illuminant):
    """Without fluorescence the row sums are the diagonal: the spectral BRDF is exact."""
    matte = diagonal_only(material(shared_dir, "TEXTYELL"))
    glossy = builtin_material("glossy-red")           # a clear-coat highlight, not Lambertian
    for sample in (matte, glossy):
        spheres = render.render_spheres(sample, illuminant, ("bispectral", "spectral"),
                                        view=VIEW)
        error = render.delta_e2000_to_bispectral(spheres["spectral"], spheres["bispectral"])
        assert error["mean"] < 0.5 and error["p95"] < 0.5          # the bar
        assert error["p95"] < 1e-6                                   # and in fact exact


def test_under_equal_energy_the_spectral_brdf_is_exact_even_for_fluorescence(shared_dir):
    """Row sums are what a material returns under equal energy in every band."""
    equal = colour.Illuminant("E", np.array([300.0, 800.0]), np.array([1.0, 1.0]))
    for name in NAMES:
        spheres = render.render_spheres(material(shared_dir, name), equal,
                                        ("bispectral", "spectral"), view=VIEW)
        error = render.delta_e2000_to_bispectral(spheres["spectral"], spheres["bispectral"])
        assert error["p95"] < 1e-6
    # … and under D65 the fluorescent yellow is not
    spheres = render.render_spheres(material(shared_dir, "TEXTYELL"), "A",
                                    ("bispectral", "spectral"), view=VIEW)
    assert render.delta_e2000_to_bispectral(spheres["spectral"],
                                            spheres["bispectral"])["mean"] > 2


def test_a_perfect_white_lambertian_under_d65_is_white_times_the_cosine():
    spheres = render.render_spheres(white(), "D65", render.REPRESENTATIONS, view=VIEW)
    angles = sphere_angles(VIEW.beta_rad, VIEW.resolution, **VIEW.geometry)
    mask = angles.mask
    cosine = -angles.normals[mask][:, 2]           # n · (direction to the light, −z)
    for representation, sphere in spheres.items():
        np.testing.assert_array_equal(sphere.mask, mask)
        if representation == "rgbxrgb":
            continue                           # not even a white survives it: below
        linear = sphere.linear_srgb()
        assert sphere.exposure == pytest.approx(1.0, abs=4e-3)
        np.testing.assert_allclose(linear[mask] / cosine[:, None], 1.0, atol=6e-3,
                                   err_msg=representation)
        assert np.all(linear[~mask] == 0.0)
        # the brightest pixel faces the light: encoded sRGB ≈ (1, 1, 1)
        brightest = sphere.srgb()[mask][np.argmax(cosine)]
        np.testing.assert_allclose(brightest, 1.0, atol=4e-3)
    # the seed's integration tints the white: its RGB curves overlap (Xᵀ X N⁻¹ ≠ I)
    tint = spheres["rgbxrgb"].linear_srgb()[mask] / cosine[:, None]
    assert np.ptp(tint.mean(axis=0)) > 0.2
    # the white's XYZ at normal incidence is the white point itself, by definition
    light = render.lighting(GRID, "D65")
    np.testing.assert_allclose(render.sample_xyz(resample(white(), GRID), light), light.white_xyz,
                               rtol=1e-12)


def test_the_reduction_of_a_grey_is_exactly_grey_and_the_integration_is_not():
    """Fichet et al.: (Tᵀ)⁺ makes the RGB round trip exact, so a wavelength-preserving flat
    reflectance ρ becomes ρ·I — the exact RGB of any input, flat spectra included."""
    shared = BispectralGrid.regular((400.0, 720.0), (400.0, 720.0), 20.0)
    grey = resample(white(0.6), shared)
    np.testing.assert_allclose(render.rgbxrgb_reduced(grey, shared), 0.6 * np.eye(4), atol=1e-12)
    np.testing.assert_allclose(render.rgbxrgb_reduced(grey, shared, uv_band=False),
                               0.6 * np.eye(3), atol=1e-12)
    integrated = render.rgbxrgb_integrated(grey, shared)
    assert np.max(np.abs(integrated - 0.6 * np.eye(3))) > 0.05
    # rendered: under a flat spectrum and under the LED the reduced grey equals the bispectral
    flat = colour.Illuminant("flat", np.array([300.0, 800.0]), np.array([1.0, 1.0]))
    for illuminant in (flat, "led:400", "A"):
        light = render.lighting(shared, illuminant)
        truth = render.sample_xyz(grey, light, "bispectral")
        np.testing.assert_allclose(render.sample_xyz(grey, light, "rgbxrgb-reduced"), truth,
                                   rtol=1e-10)
        assert colour.delta_e2000(render.sample_xyz(grey, light, "rgbxrgb"), truth,
                                  light.white_xyz) > 1.0


def test_the_reduction_is_exact_for_spectra_in_the_span_of_the_curves(shared_dir):
    """M (Tᵢᵀ s) = Tₒᵀ D s for every s = Tᵢ x — also for a fluorescent D."""
    values = resample(material(shared_dir, "TEXTYELL"), GRID)
    donaldson = np.nan_to_num(GRID.to_matrix(values))
    rng = np.random.default_rng(7)
    for uv_band in (True, False):
        t_in = (render.rgbu_cmfs if uv_band else colour.srgb_cmfs)(GRID.excitation_nm)
        t_out = (render.rgbu_cmfs if uv_band else colour.srgb_cmfs)(GRID.emission_nm)
        m = render.rgbxrgb_reduced(values, GRID, uv_band=uv_band)
        for _ in range(3):
            spectrum = t_in @ rng.normal(size=t_in.shape[1])
            np.testing.assert_allclose(m @ (t_in.T @ spectrum), t_out.T @ donaldson @ spectrum,
                                       rtol=1e-9, atol=1e-12)
    # invariant to the primaries: the same matrix from XYZ curves, brought to sRGB
    xyz_in, xyz_out = colour.xyz_cmfs(GRID.excitation_nm), colour.xyz_cmfs(GRID.emission_nm)
    m_xyz = xyz_out.T @ donaldson @ xyz_in @ np.linalg.inv(xyz_in.T @ xyz_in)
    np.testing.assert_allclose(render.rgbxrgb_reduced(values, GRID, uv_band=False),
                               colour.XYZ_TO_LINEAR_SRGB @ m_xyz @ colour.LINEAR_SRGB_TO_XYZ,
                               rtol=1e-9, atol=1e-12)


def test_the_seeds_integration_is_the_cmf_weighted_double_sum(shared_dir):
    """M_xyz[a, b] = Σ_o Σ_i x̄_a(λ_o) D(λ_o, λ_i) x̄_b(λ_i) / Σ_i x̄_b(λ_i), by loops."""
    values = resample(material(shared_dir, "POLGREE"), GRID)
    xyz_in, xyz_out = colour.xyz_cmfs(GRID.excitation_nm), colour.xyz_cmfs(GRID.emission_nm)
    truth = np.zeros((3, 3))
    for k, (o, i) in enumerate(zip(GRID.emission_index, GRID.excitation_index)):
        for a in range(3):
            for b in range(3):
                truth[a, b] += xyz_out[o, a] * values[k] * xyz_in[i, b] / xyz_in[:, b].sum()
    np.testing.assert_allclose(render.rgbxrgb_integrated(values, GRID),
                               colour.XYZ_TO_LINEAR_SRGB @ truth @ colour.LINEAR_SRGB_TO_XYZ,
                               rtol=1e-10)
    # the spectral and RGB reductions: row sums, and their CMF-weighted means
    rows = np.nansum(GRID.to_matrix(values), axis=1)
    np.testing.assert_allclose(render.spectral_reflectance(values, GRID), rows, rtol=1e-12)
    curves = colour.srgb_cmfs(GRID.emission_nm)
    np.testing.assert_allclose(render.rgb_reflectance(values, GRID),
                               rows @ curves / curves.sum(axis=0), rtol=1e-12)


# -- the four measured materials -------------------------------------------------------------------
@pytest.mark.parametrize("illuminant", ["D65", "A", "led:400"])
@pytest.mark.parametrize("name", NAMES)
def test_the_reduced_rgbxrgb_is_closer_than_the_integrated(shared_dir, name, illuminant):
    spheres = render.render_spheres(material(shared_dir, name), illuminant,
                                    ("bispectral", "rgbxrgb", "rgbxrgb-reduced"), view=VIEW)
    integrated = render.delta_e2000_to_bispectral(spheres["rgbxrgb"], spheres["bispectral"])
    reduced = render.delta_e2000_to_bispectral(spheres["rgbxrgb-reduced"],
                                               spheres["bispectral"])
    assert reduced["mean"] < integrated["mean"] and reduced["p95"] < integrated["p95"]


def test_without_its_uv_band_the_reduction_loses_under_the_led(shared_dir):
    """A 3×3 cannot tell a 400 nm LED's light from blue: on each of the four materials it is
    then further from the bispectral rendering than the seed's integration."""
    losses = []
    for name in NAMES:
        sample = material(shared_dir, name)
        spheres = render.render_spheres(sample, "led:400", ("bispectral", "rgbxrgb"), view=VIEW)
        plain = render.render_sphere(sample, "led:400", "rgbxrgb-reduced", view=VIEW,
                                     uv_band=False)
        integrated = render.delta_e2000_to_bispectral(spheres["rgbxrgb"], spheres["bispectral"])
        reduced = render.delta_e2000_to_bispectral(plain, spheres["bispectral"])
        losses.append(reduced["mean"] > integrated["mean"])
    assert losses == [True, True, True, True]


def test_the_fluorescent_yellow_under_d65(shared_dir):
    """Seed §4.6.2: the RGB×RGB integration cannot reproduce the yellow's reradiation sharply
    centred around 540 nm. The RGB BRDF, reduced under a uniform spectrum, is close under
    D65 (which is nearly uniform) and far under the non-white A and the LED."""
    sample = material(shared_dir, "TEXTYELL")
    errors = {}
    for illuminant in ("D65", "A", "led:400"):
        errors[illuminant] = render.errors_to_bispectral(
            render.render_spheres(sample, illuminant, view=VIEW))
    assert errors["D65"]["bispectral"] == {"mean": 0.0, "p95": 0.0}
    assert errors["D65"]["rgbxrgb"]["mean"] > 2                     # visibly different
    assert errors["D65"]["rgb"]["mean"] < 2                         # not visibly under D65
    for illuminant in ("A", "led:400"):
        assert errors[illuminant]["rgb"]["mean"] > 2
        assert errors[illuminant]["rgbxrgb"]["mean"] > 2
    assert errors["led:400"]["spectral"]["mean"] > 20               # no fluorescence at all


def test_a_table_renders_like_the_function_it_tabulates():
    """A table holding a Lambertian matrix renders as the matrix itself."""
    values = resample(white(0.5), GRID)
    values[GRID.index(560.0, 460.0)] = 0.2                           # some fluorescence
    table = BrrdfTable.from_function(GRID, lambda to, ti, pd: values, bins=(8, 8, 8))
    matrix = ReradiationMatrix.from_pairs(GRID, values)
    for illuminant in ("D65", "led:400"):
        a = render.render_spheres(table, illuminant, view=VIEW)
        b = render.render_spheres(matrix, illuminant, view=VIEW)
        for representation in render.REPRESENTATIONS:
            np.testing.assert_allclose(a[representation].xyz, b[representation].xyz,
                                       rtol=1e-12, atol=1e-15)


# -- views, files, refusals ------------------------------------------------------------------------
def test_mean_srgb_and_the_png(shared_dir, tmp_path):
    sphere = render.render_sphere(material(shared_dir, "HERPIORA"), "D65", "bispectral",
                                  view=render.SphereView(resolution=(80, 60)))
    image = sphere.srgb()
    assert image.shape == (60, 80, 3) and image.min() >= 0.0 and image.max() <= 1.0
    assert np.all(image[~sphere.mask] == 0.0)
    mean = render.mean_srgb(sphere)
    assert mean[0] > mean[1] > mean[2]                             # an orange
    path = render.write_png(tmp_path / "orange.png", sphere)
    read = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)[..., ::-1]
    np.testing.assert_array_equal(read, np.round(image * 255).astype(np.uint8))
    assert sorted(os.listdir(tmp_path)) == ["orange.png"]
    with pytest.raises(WriteError):
        render.write_png(tmp_path / "orange.png" / "below-a-file.png", sphere)
    assert sorted(os.listdir(tmp_path)) == ["orange.png"]


def test_the_view_moves_the_lit_side(shared_dir):
    sample = white()
    beside = render.render_sphere(sample, "D65", view=render.SphereView(0.0, (48, 48)))
    side = render.render_sphere(sample, "D65", view=render.SphereView(math.radians(90), (48, 48)))
    assert beside.mask.sum() > 1.8 * side.mask.sum()              # full disc vs. half of it
    # seen from the camera the light is on the left (geometry's convention)
    columns = np.nonzero(side.mask.any(axis=0))[0]
    assert columns.max() < 48 // 2 + 1


def test_bad_inputs_are_refused_in_one_line(shared_dir, tmp_path):
    sample = material(shared_dir, "CIBA12")
    problems = [
        lambda: render.render_sphere(sample, "D65", "hyperspectral", view=VIEW),
        lambda: render.render_sphere(sample, "D75", view=VIEW),
        lambda: render.render_sphere(sample, "D65", view=VIEW,
                                     grid=BispectralGrid.regular((500, 700), (500, 700), 20)),
        lambda: render.render_sphere(
            ReradiationMatrix(np.arange(450.0, 701.0, 10), np.arange(450.0, 701.0, 10),
                              np.eye(26), source="narrow.csv"), "D65", view=VIEW),
        lambda: render.render_sphere(object(), "D65", view=VIEW),
        lambda: render.lighting(GRID, colour.Illuminant("ir", np.array([800.0, 900.0]),
                                                        np.array([1.0, 1.0]))),
        lambda: render.sample_xyz(np.ones(5), render.lighting(GRID, "D65")),
        lambda: render.render_sphere(sample, "D65", view=render.SphereView(math.pi, (32, 32))),
    ]
    for problem in problems:
        with pytest.raises(BrrdfError) as info:
            problem()
        assert "\n" not in str(info.value)
    narrow = BrrdfTable.from_function(BispectralGrid.regular((500, 700), (500, 700), 20),
                                      lambda *a: 0.5, bins=(4, 4, 4))
    with pytest.raises(BrrdfError, match="500"):
        render.render_sphere(narrow, "D65", view=VIEW)
    a = render.render_sphere(sample, "D65", view=VIEW)
    b = render.render_sphere(sample, "A", view=VIEW)
    with pytest.raises(BrrdfError):
        render.delta_e2000_to_bispectral(a, b)
