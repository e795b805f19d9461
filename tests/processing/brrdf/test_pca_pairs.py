"""The bispectral PCA, the pair choice and the time model against analytic truth."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from processing.brrdf.errors import BrrdfError
from processing.brrdf.pairs import (PairReconstruction, choose_pair_count, relative_rms,
                                    residual_curve, select_pairs)
from processing.brrdf.pca import fit_pca, saturate, unsaturate
from processing.brrdf.timing import (GoniometerTiming, exposure_ladder, full_measurement_hours,
                                     measurement_hours, parse_angle_range, planned_exposures)


def low_rank_samples(rank: int, samples: int = 400, pairs: int = 170, seed: int = 0):
    rng = np.random.default_rng(seed)
    mean = rng.uniform(0.05, 0.9, pairs)
    spectra = rng.normal(size=(pairs, rank))
    weights = rng.normal(size=(samples, rank)) * np.array([1.0, 0.3, 0.1, 0.03][:rank])
    return mean + weights @ spectra.T


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_saturation_is_inverted_exactly_and_linear_near_zero(x):
    assert unsaturate(saturate(x)) == pytest.approx(x, rel=1e-9, abs=1e-9)


def test_saturation_shape():
    assert saturate(1e-4) == pytest.approx(1e-4, rel=1e-3)        # linear for small values
    assert saturate(1e6) == pytest.approx(np.sqrt(1e6), rel=1e-3)   # O(√x) for large ones
    assert saturate(-2.0) == -saturate(2.0)


def test_the_pca_finds_the_rank_and_the_residual_energy():
    data = low_rank_samples(3)
    pca = fit_pca(data)
    energy = pca.residual_energy()
    assert energy[0] == 1.0 and energy[3] < 1e-20 and energy[2] > 1e-6
    np.testing.assert_allclose(pca.truncated(3).project(data), data, atol=1e-10)
    np.testing.assert_allclose(pca.mean, data.mean(axis=0))


@pytest.mark.parametrize("method", ["greedy", "qr"])
def test_as_many_pairs_as_components_reconstruct_a_low_rank_material_exactly(method):
    data = low_rank_samples(3)
    pca = fit_pca(data, components=3)
    pairs = select_pairs(pca.basis, 3, method=method)
    assert len(set(pairs)) == 3
    rec = PairReconstruction(pca, tuple(pairs))
    np.testing.assert_allclose(rec.reconstruct(data[:, pairs]), data, atol=1e-9)
    assert rec.condition < 1e3


def test_greedy_starts_at_the_largest_basis_entry_and_minimises_the_condition():
    pca = fit_pca(low_rank_samples(3), components=3)
    pairs = select_pairs(pca.basis, 3, method="greedy")
    assert pairs[0] == int(np.argmax(np.abs(pca.basis).max(axis=1)))
    best = PairReconstruction(pca, tuple(pairs)).condition
    rng = np.random.default_rng(1)
    random_conds = [PairReconstruction(pca, tuple(rng.choice(170, 3, replace=False))).condition
                    for _ in range(200)]
    assert best <= np.percentile(random_conds, 5)


def seed_greedy(basis: np.ndarray, count: int, allowed=None) -> list[int]:
    """Seed §4.5 as written: from the largest basis entry, add the candidate whose rows have
    the smallest cond₂ (numpy's `cond`, one candidate at a time; the first of equal ones)."""
    candidates = list(range(len(basis))) if allowed is None else list(np.flatnonzero(allowed))
    chosen = [max(candidates, key=lambda c: (np.abs(basis[c]).max(), -c))]
    while len(chosen) < count:
        rest = [c for c in candidates if c not in chosen]
        conds = [np.linalg.cond(basis[chosen + [c]]) for c in rest]
        finite = [i for i, value in enumerate(conds) if np.isfinite(value)]
        if finite:
            chosen.append(rest[min(finite, key=lambda i: (conds[i], i))])
        else:
            chosen.append(max(rest, key=lambda c: (np.abs(basis[c]).max(), -c)))
    return [int(c) for c in chosen]


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(4, 60), st.integers(1, 6), st.integers(1, 8),
       st.sampled_from(["plain", "ties", "singular", "allowed"]))
def test_the_greedy_choice_is_the_seeds_one_candidate_at_a_time(seed, pairs, components,
                                                                 count, case):
    # all candidates' SVDs in one call must choose what the literal scan chooses, ties and
    # rank-deficient candidates included
    rng = np.random.default_rng(seed)
    basis = rng.standard_normal((pairs, components))
    allowed = None
    if case == "ties":
        basis[rng.integers(0, pairs, 3)] = basis[0]           # equal rows: equal conditions
    elif case == "singular":
        basis[:, -1] = 0.0                                     # every R is rank-deficient
    elif case == "allowed":
        allowed = rng.random(pairs) < 0.6
        allowed[0] = True
    count = min(count, pairs if allowed is None else int(allowed.sum()))
    assert select_pairs(basis, count, allowed=allowed) == seed_greedy(basis, count, allowed)


def test_oversampling_lowers_the_noise_of_the_reconstruction():
    clean = low_rank_samples(3, seed=2)
    pca = fit_pca(clean, components=3)
    noisy = clean + np.random.default_rng(3).normal(0, 0.01, clean.shape)
    errors = []
    for count in (3, 12):
        pairs = select_pairs(pca.basis, count, method="qr")
        rec = PairReconstruction(pca, tuple(pairs)).reconstruct(noisy[:, pairs])
        errors.append(relative_rms(rec, clean))
    assert errors[1] < 0.7 * errors[0]


def test_the_residual_curve_falls_and_picks_the_count_for_a_target():
    data = low_rank_samples(4, seed=4)
    pca = fit_pca(data, components=4)
    curve = residual_curve(pca, data, 6)
    assert curve[3] < 1e-8 < curve[2] and curve[0] > curve[1] > curve[2]
    assert choose_pair_count(curve, 1e-6) == 4
    with pytest.raises(BrrdfError, match="reaches the target"):
        choose_pair_count(curve[:2], 1e-6)


@pytest.mark.parametrize("method", ["greedy", "qr"])
@pytest.mark.parametrize("oversample", [0, 2])
def test_the_residual_curve_is_a_fresh_choice_of_pairs_for_every_count(method, oversample):
    # the curve takes each count's pairs as the first ones of one longer choice: equal to
    # choosing them afresh for every count, as the curve is defined
    data = low_rank_samples(4, samples=120, pairs=60, seed=5)
    data += np.random.default_rng(6).normal(0, 1e-3, data.shape)
    pca = fit_pca(data, components=4)
    expected = []
    for count in range(1, 13):
        truncated = pca.truncated(max(1, min(count - oversample, pca.components)))
        pairs = select_pairs(truncated.basis, count, method=method)
        rec = PairReconstruction(truncated, tuple(pairs)).reconstruct(data[:, pairs])
        expected.append(relative_rms(rec, data))
    curve = residual_curve(pca, data, 12, method=method, oversample=oversample)
    np.testing.assert_array_equal(curve, expected)


def test_asking_more_pairs_than_exist_is_refused():
    pca = fit_pca(low_rank_samples(2), components=2)
    with pytest.raises(BrrdfError, match="171 pairs: 170 wavelength pairs exist"):
        select_pairs(pca.basis, 171)


def test_the_time_model_gives_the_seeds_hours_for_the_full_measurement():
    ladder = exposure_ladder()
    assert len(ladder) == 15 and ladder[0] == 1e-3 and ladder[-1] == pytest.approx(16.384)
    hours = full_measurement_hours(parse_angle_range("0:150:5"), 170)
    light_hours = 31 * 170 * sum(ladder) / 3600
    assert light_hours == pytest.approx(48.0, abs=0.1)       # the seed: "approx. 45 hours"
    assert light_hours < hours < light_hours * 1.1
    assert measurement_hours([1], [90.0], 10.0, GoniometerTiming(turntable_speed_deg_per_s=9.0)) \
        == pytest.approx(20.0 / 3600)


def test_planned_exposures_bracket_the_signal():
    exposures = planned_exposures(100.0, 50_000.0, full_well=20_000.0, noise_floor=5.0)
    assert 50_000 * exposures[0] <= 0.8 * 20_000                 # the brightest unsaturated
    assert 100 * exposures[-1] >= 0.05 * 20_000                  # the dimmest well above noise
    assert all(b / a <= 16 for a, b in zip(exposures, exposures[1:]))
    assert planned_exposures(1000.0, 2000.0, full_well=20_000.0, noise_floor=5.0) == [4.096]


def test_angle_ranges():
    assert parse_angle_range("0:150:5")[-1] == 150 and len(parse_angle_range("0:150:5")) == 31
    assert parse_angle_range("0,70,150") == [0.0, 70.0, 150.0]
    for bad in ("a:b:c", "10:0:5", "", "0:10:0"):
        with pytest.raises(BrrdfError):
            parse_angle_range(bad)
