"""The BRRDF table: binning, diffusion and multilinear lookup against analytic materials sampled
as the goniometer samples them."""
from __future__ import annotations

import math

import numpy as np
import pytest

from processing.brrdf.errors import BrrdfError
from processing.brrdf.geometry import half_difference, sphere_angles
from processing.brrdf.grid import BispectralGrid, default_grid
from processing.brrdf.table import BrrdfTable, bin_centres, diffuse, fold_phi

#: The seed's specular acquisition: β = 0 … 150° in 5° steps.
BETAS_DEG = np.arange(0.0, 150.1, 5.0)
SMALL_GRID = BispectralGrid([500, 600], [600])            # (600, 500) and (600, 600)


def goniometer_table(grid, material, bins=(32, 32, 32), resolution=256, betas=BETAS_DEG):
    """Bin a material as the goniometer sees it: every pixel of the sphere at every β."""
    table = BrrdfTable(grid, bins)
    for beta in betas:
        angles = sphere_angles(math.radians(beta), resolution)
        table.accumulate(angles, material(*angles.samples()))
    return table


def random_angles(count, seed=0, theta_max=math.pi / 2):
    rng = np.random.default_rng(seed)
    return (rng.uniform(0, theta_max, count), rng.uniform(0, theta_max, count),
            rng.uniform(0, math.pi, count))


def test_a_lambertian_material_is_reproduced_exactly_everywhere():
    grid = default_grid()
    albedo = np.linspace(0.02, 0.98, grid.n_pairs)            # a different value per pair
    table = goniometer_table(
        grid, lambda to, ti, pd: np.broadcast_to(albedo, to.shape + albedo.shape), resolution=128)
    finished = table.finish()
    assert 0.3 < finished.measured.mean() < 1.0               # gaps were filled by diffusion
    angles = random_angles(20000)                             # anywhere, measured or not
    looked_up = finished.lookup(*angles)
    assert looked_up.shape == (20000, grid.n_pairs)
    assert np.max(np.abs(looked_up - albedo) / albedo) < 1e-12
    one = finished.lookup(*angles, pair=37)
    assert np.max(np.abs(one - albedo[37])) < 1e-12


WARD_ALPHA, RHO_D, RHO_S = 0.25, np.array([0.05, 0.5]), np.array([0.0, 0.1])


def ward_lobe(theta_o, theta_i, phi_d):
    """Isotropic Ward lobe as a radiance factor (π f) per unit ρ_s."""
    theta_h, _, _ = half_difference(theta_o, theta_i, phi_d)
    return (np.exp(-np.tan(theta_h) ** 2 / WARD_ALPHA ** 2)
            / (4 * WARD_ALPHA ** 2 * np.sqrt(np.cos(theta_i) * np.cos(theta_o))))


def ward_material(theta_o, theta_i, phi_d):
    return RHO_D + RHO_S * ward_lobe(theta_o, theta_i, phi_d)[..., None]


@pytest.fixture(scope="module")
def ward_table():
    return goniometer_table(SMALL_GRID, ward_material).finish()


def test_a_ward_lobe_is_reproduced_within_2_percent_outside_the_peak(ward_table):
    theta_o, theta_i, phi_d = random_angles(200_000, seed=3)
    # Where the turntable took the configuration (β' = angle between ω_i and ω_o within the
    # measured 0–150°, 5° in from the ends), away from grazing (θ ≤ 70°) and within the bin
    # centres (half a bin from θ = 0, where the table is held constant): the test domain.
    cos_beta = (np.cos(theta_i) * np.cos(theta_o)
                + np.sin(theta_i) * np.sin(theta_o) * np.cos(phi_d))
    beta = np.degrees(np.arccos(np.clip(cos_beta, -1, 1)))
    half_bin = math.radians(90 / 32 / 2)
    domain = ((beta >= 5) & (beta <= 145) & (np.minimum(theta_o, theta_i) >= half_bin)
              & (np.maximum(theta_o, theta_i) <= math.radians(70)))
    # Outside the peak: the specular term below 2.5 % of its maximum ρ_s / (4 α²) (the mirror
    # configuration at normal incidence), i.e. below 2 % of the diffuse term.
    specular = RHO_S[1] * ward_lobe(theta_o, theta_i, phi_d)
    peak_max = RHO_S[1] / (4 * WARD_ALPHA ** 2)
    outside = domain & (specular < 0.025 * peak_max)
    inside_peak = domain & ~outside
    assert outside.sum() > 50_000 and inside_peak.sum() > 10_000
    truth = ward_material(theta_o, theta_i, phi_d)[:, 1]
    error = np.abs(ward_table.lookup(theta_o, theta_i, phi_d, pair=1) - truth) / truth
    assert error[outside].max() < 0.02
    assert np.median(error[outside]) < 1e-3
    # the peak itself is there, if blurred by the 2.8°/5.6° bins: its top is found within 15 %
    top = np.argmax(np.where(inside_peak, truth, 0))
    assert error[top] < 0.15
    # the Lambertian pair beside it is untouched by the lobe (no diffusion across pairs)
    assert np.max(np.abs(ward_table.lookup(theta_o, theta_i, phi_d, pair=0) - 0.05)) < 1e-12


def test_a_half_bin_shift_would_fail_the_ward_bound(ward_table):
    # the bound above is tight enough to see a lookup half a bin off
    theta_o, theta_i, phi_d = random_angles(50_000, seed=5, theta_max=math.radians(70))
    specular = RHO_S[1] * ward_lobe(theta_o, theta_i, phi_d)
    outside = ((specular < 0.025 * RHO_S[1] / (4 * WARD_ALPHA ** 2))
               & (theta_o > 0.1) & (theta_i > 0.1))
    truth = ward_material(theta_o, theta_i, phi_d)[:, 1]
    shift = math.radians(90 / 32 / 2)
    shifted = ward_table.lookup(np.clip(theta_o - shift, 0, None),
                                np.clip(theta_i - shift, 0, None), phi_d, pair=1)
    assert (np.abs(shifted - truth) / truth)[outside].max() > 0.02


def test_diffusion_solves_laplace_with_the_known_bins_fixed():
    # a function linear in the bin indices is discrete-harmonic; with the hole away from the
    # faces, diffusion must return it exactly, each channel on its own
    bins = (12, 10, 9)
    i, j, k = np.meshgrid(*(np.arange(n) for n in bins), indexing="ij")
    values = np.stack([1 + 0.5 * i - 0.25 * j + 0.125 * k, 3 - i + 2 * k, np.zeros(bins)], axis=-1)
    known = np.ones(bins, bool)
    known[2:9, 3:8, 1:7] = False
    holed = np.where(known[..., None], values, np.nan)
    holed[..., 2] = np.where(known, 7.0, np.nan)
    filled = diffuse(holed, known)
    assert np.allclose(filled[..., :2], values[..., :2], rtol=0, atol=1e-12)
    assert np.allclose(filled[..., 2], 7.0, rtol=0, atol=1e-12)
    # each filled bin is the mean of its neighbours (the mirror faces: fewer neighbours)
    one = np.zeros(bins)
    one[0, 0, 0] = 1.0
    single = np.zeros(bins, bool)
    single[0, 0, 0] = single[-1, -1, -1] = True
    field = diffuse(one[..., None], single)[..., 0]
    padded = np.pad(field, 1, mode="edge")                    # mirror: neighbour = itself
    mean = sum(np.roll(padded, s, axis=a) for a in range(3) for s in (1, -1))[1:-1, 1:-1, 1:-1] / 6
    assert np.allclose(field[~single], mean[~single], atol=1e-12)
    assert 0 < field[5, 5, 5] < 1


def test_lookup_interpolates_multilinearly_between_bin_centres():
    # a multilinear function of the angles is reproduced exactly inside the centres' hull
    grid = SMALL_GRID

    def linear(to, ti, pd):
        return np.stack([0.2 + 0.1 * to - 0.05 * ti + 0.03 * pd,
                         1.0 + 0.2 * to * ti + 0.01 * to * ti * pd], axis=-1)

    table = BrrdfTable.from_function(grid, linear, bins=(16, 8, 12))
    centres = bin_centres((16, 8, 12))
    rng = np.random.default_rng(2)
    points = [rng.uniform(c[0], c[-1], 5000) for c in centres]
    assert np.allclose(table.lookup(*points), linear(*points), rtol=0, atol=1e-13)
    # at a centre the lookup is the bin's value; beyond the last centre it is held
    assert np.array_equal(table.lookup(centres[0][3], centres[1][5], centres[2][7]),
                          table.values[3, 5, 7])
    assert np.allclose(table.lookup(math.pi / 2, centres[1][2], centres[2][0]),
                       table.values[-1, 2, 0], atol=1e-14)


def test_binning_takes_the_mean_of_each_bins_samples():
    table = BrrdfTable(SMALL_GRID, (4, 4, 4))
    # two samples in one bin, one in another, a background NaN and a NaN value skipped
    theta_o = np.array([0.1, 0.2, 1.5, np.nan, 0.1])
    theta_i = np.array([0.1, 0.15, 0.1, 0.3, 0.1])
    phi_d = np.array([0.1, 0.5, 3.0, 0.2, 0.2])
    values = np.array([[1.0, 2.0], [3.0, 6.0], [5.0, 5.0], [9.0, 9.0], [np.nan, 1.0]])
    assert table.accumulate((theta_o, theta_i, phi_d), values) == 3
    assert table.counts.sum() == 3 and table.counts[0, 0, 0] == 2 and table.counts[3, 0, 3] == 1
    means = table.means()
    assert means[0, 0, 0].tolist() == [2.0, 4.0] and means[3, 0, 3].tolist() == [5.0, 5.0]
    assert np.isnan(means[1, 1, 1]).all()
    assert table.bin_index(1.5, 0.1, 3.0) == (3, 0, 3)
    finished = table.finish()
    assert finished.finished and not table.finished
    assert finished.values[0, 0, 0].tolist() == [2.0, 4.0]
    assert np.all(np.isfinite(finished.values))
    assert np.array_equal(finished.counts, table.counts)


def test_azimuths_fold_into_zero_to_pi():
    assert fold_phi([0.5, -0.5, 2 * math.pi - 0.5, math.pi + 0.5, 4 * math.pi + 0.5]) == \
        pytest.approx([0.5, 0.5, 0.5, math.pi - 0.5, 0.5])
    table = BrrdfTable.from_function(SMALL_GRID, lambda to, ti, pd: np.stack([pd, pd], -1),
                                     bins=(4, 4, 16))
    assert table.lookup(0.5, 0.5, -1.0, pair=0) == pytest.approx(table.lookup(0.5, 0.5, 1.0,
                                                                              pair=0))


def test_nan_angles_look_up_as_nan():
    table = BrrdfTable.from_function(SMALL_GRID, lambda to, ti, pd: np.ones(to.shape + (2,)),
                                     bins=(4, 4, 4))
    out = table.lookup(np.array([0.2, np.nan]), 0.3, 0.4)
    assert np.all(out[0] == 1.0) and np.all(np.isnan(out[1]))


@pytest.mark.parametrize("call, message", [
    (lambda t: t.lookup(0.1, 0.1, 0.1), "not finished"),
    (lambda t: t.finish(), "no samples"),
    (lambda t: t.finish(fill="nearest"), "`fill` must be one of diffusion"),
    (lambda t: t.accumulate((np.zeros(3), np.zeros(3), np.zeros(3)), np.zeros((3, 5))),
     r"`values` must have shape \(3, 2\)"),
    (lambda t: t.accumulate((np.array([2.0]), np.zeros(1), np.zeros(1)), np.zeros((1, 2))),
     "`theta_o` must be within 0 … 1.5708"),
    (lambda t: t.accumulate((np.zeros(2), np.zeros(3), np.zeros(3)), np.zeros((3, 2))),
     "one shape"),
    (lambda t: t.accumulate("angles", np.zeros(2)), "SphereAngles or"),
])
def test_misuse_is_refused_by_name(call, message):
    with pytest.raises(BrrdfError, match=message):
        call(BrrdfTable(SMALL_GRID, (4, 4, 4)))


@pytest.mark.parametrize("bins", [(1, 4, 4), (4, 4), (4, 4, 4.5), "abc", (4, 4, 1000)])
def test_bad_bins_are_refused(bins):
    with pytest.raises(BrrdfError, match="bins"):
        BrrdfTable(SMALL_GRID, bins)


def test_bad_values_and_pairs_are_refused():
    with pytest.raises(BrrdfError, match="shape"):
        BrrdfTable.from_values(SMALL_GRID, np.zeros((4, 4, 4, 3)))
    with pytest.raises(BrrdfError, match="finite"):
        BrrdfTable.from_values(SMALL_GRID, np.full((4, 4, 4, 2), np.nan))
    with pytest.raises(BrrdfError, match="counts"):
        BrrdfTable.from_values(SMALL_GRID, np.zeros((4, 4, 4, 2)), counts=np.zeros((4, 4, 4)))
    table = BrrdfTable.from_values(SMALL_GRID, np.zeros((4, 4, 4, 2)))
    with pytest.raises(BrrdfError, match="`pair` must be an index 0 … 1"):
        table.lookup(0.1, 0.1, 0.1, pair=2)
    with pytest.raises(BrrdfError, match="finished"):
        table.accumulate((np.zeros(1), np.zeros(1), np.zeros(1)), np.zeros((1, 2)))


def test_sphere_images_accumulate_whole_or_as_masked_samples():
    angles = sphere_angles(math.radians(40), 32)
    whole, masked = BrrdfTable(SMALL_GRID, (8, 8, 8)), BrrdfTable(SMALL_GRID, (8, 8, 8))
    image = np.stack([angles.theta_o, angles.theta_i], axis=-1)   # NaN off the sphere
    assert whole.accumulate(angles, image) == angles.mask.sum()
    masked.accumulate(angles, image[angles.mask])
    assert np.array_equal(whole.counts, masked.counts)
    assert np.array_equal(whole.means(), masked.means(), equal_nan=True)


def test_a_lookup_in_blocks_equals_one_in_one_go(monkeypatch):
    from processing.brrdf import table as table_module
    rng = np.random.default_rng(9)
    table = BrrdfTable.from_values(SMALL_GRID, rng.uniform(0, 1, (6, 6, 6, 2)))
    angles = random_angles(1001, seed=4)
    whole = table.lookup(*angles)
    monkeypatch.setattr(table_module, "_LOOKUP_BLOCK", 14)        # 7 points per block
    assert np.array_equal(table.lookup(*angles), whole)
