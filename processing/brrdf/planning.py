"""The PCA-steered measurement's decisions (seed §4.5), shared by the plan that takes them and
the reconstruction that repeats them: the key angles' samples, their PCA, the pair choice.

The plan (`devices.plans.brrdf`) records the decision (pairs, components); the reconstruction
recomputes the same basis from the same stored frames (`key_pca`), so nothing but the frames
and the plan's parameters is needed to rebuild the result.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from processing.brrdf.pairs import (PairReconstruction, choose_pair_count, relative_rms,
                                    residual_curve, select_pairs)
from processing.brrdf.pca import BispectralPCA, fit_pca

#: PCA samples: every n-th usable pixel of the key captures (plenty for 170 pairs).
PCA_PIXEL_STEP = 3
MAX_AUTO_PAIRS = 24


def key_pca(samples: np.ndarray, highlight: np.ndarray, saturate: bool) -> BispectralPCA:
    """The PCA of the key samples (the highlight's left out when it is masked)."""
    return fit_pca(samples, saturated=saturate, mask=~highlight if highlight.any() else None)


def decide_pairs(setup, key_scaled: dict[float, np.ndarray], keys: list[float], *,
                 pairs: int | None, target_error: float | None, method: str, saturate: bool,
                 mask_highlight_deg: float, oversample: int) -> dict[str, Any]:
    """The PCA of the key angles' samples and the pairs to measure elsewhere (JSON-able)."""
    samples, highlight = pca_samples(setup, key_scaled, keys, mask_highlight_deg)
    pca = key_pca(samples, highlight, saturate)
    if target_error is not None:
        curve = residual_curve(pca, samples[::4], min(MAX_AUTO_PAIRS, setup.grid.n_pairs),
                               method=method, oversample=oversample)
        count = choose_pair_count(curve, float(target_error))
    else:
        count = int(pairs)
        curve = None
    components = max(1, min(count - oversample, pca.components))
    truncated = pca.truncated(components)
    chosen = select_pairs(truncated.basis, count, method=method)
    reconstruction = PairReconstruction(truncated, tuple(chosen))
    predicted = relative_rms(reconstruction.reconstruct(samples[:, chosen]), samples)
    decision = {"pairs": [int(k) for k in chosen], "components": int(components),
                "wavelength_pairs_nm": [[float(v) for v in setup.grid.pairs[k]] for k in chosen],
                "predicted_error": round(float(predicted), 6),
                "energy": [round(float(e), 8) for e in pca.residual_energy()[:16]]}
    if curve is not None:
        decision["residual_curve"] = [round(float(e), 6) for e in curve]
    return decision


def pca_samples(setup, key_scaled: dict[float, np.ndarray], keys: list[float],
                mask_highlight_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The key angles' per-pixel bispectral vectors (every `PCA_PIXEL_STEP`-th pixel) and which
    of them lie in the highlight (half angle below ``mask_highlight_deg``)."""
    from processing.brrdf.geometry import half_difference

    rows, highlight = [], []
    for beta in keys:
        values = key_scaled[beta]
        mask = setup.geometry.usable(beta)
        angles = setup.geometry.angles(beta)
        theta_h, _, _ = half_difference(angles.theta_o[mask], angles.theta_i[mask],
                                        angles.phi_d[mask])
        rows.append(values[::PCA_PIXEL_STEP])
        highlight.append(np.degrees(theta_h[::PCA_PIXEL_STEP]) < mask_highlight_deg)
    return np.concatenate(rows).astype(np.float64), np.concatenate(highlight)
