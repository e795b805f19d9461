"""Which wavelength pairs to measure at the sparse angles (seed §4.5, Eqs. 4.8–4.11).

With a PCA basis B (K × n), measuring the pairs p gives the rows R = B[p] of the basis; the
mixture coefficients of a sample follow from its measured values m by the pseudoinverse,
x = R⁺ (m − f̄[p]), and the whole bispectral vector is f̄ + B x. The pairs must keep R well
conditioned:

- ``greedy`` (the seed): start with the pair of the largest basis entry, then add the pair that
  minimises cond(R) at each step;
- ``qr``: QR with column pivoting of Bᵀ (Q-DEIM), the pivots in order.

More pairs than components (oversampling) make the least-squares solve more robust to noise.
`residual_curve` gives the reconstruction error of known samples against the number of pairs
and `choose_pair_count` the smallest count reaching a target error.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from processing.brrdf.errors import BrrdfError
from processing.brrdf.pca import BispectralPCA

METHODS = ("greedy", "qr")


def _condition(rows: np.ndarray) -> float:
    return float(_conditions(rows[None])[0])


def _conditions(stacked: np.ndarray) -> np.ndarray:
    """cond₂ of each matrix of a (B, m, n) stack; inf where the smallest singular value is 0."""
    sigma = np.linalg.svd(stacked, compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(sigma[:, -1] > 0, sigma[:, 0] / sigma[:, -1], np.inf)


def select_pairs(basis: np.ndarray, count: int, *, method: str = "greedy",
                 allowed: np.ndarray | None = None) -> list[int]:
    """``count`` pair indices (rows of ``basis``, K × n) in the order they were chosen.

    Parameters
    ----------
    basis
        The PCA basis (K × n).
    count
        Pairs to choose (≥ 1; more than n oversamples).
    method
        ``greedy`` (minimum cond(R), seed §4.5) or ``qr`` (column-pivoted QR of Bᵀ).
    allowed
        (K,) bool: pairs that may be chosen (e.g. those the hardware can measure).

    Raises
    ------
    BrrdfError
        An unknown method, or more pairs asked than there are.
    """
    basis = np.asarray(basis, dtype=np.float64)
    k_pairs = basis.shape[0]
    candidates = np.arange(k_pairs) if allowed is None else np.flatnonzero(allowed)
    if method not in METHODS:
        raise BrrdfError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if not 1 <= count <= len(candidates):
        raise BrrdfError(f"cannot choose {count} pairs: {len(candidates)} wavelength pairs "
                         "exist")
    if method == "qr":
        return _qr_pairs(basis, count, candidates)
    chosen = [int(candidates[np.argmax(np.abs(basis[candidates]).max(axis=1))])]
    while len(chosen) < count:
        rest = candidates[~np.isin(candidates, chosen)]
        # R with each remaining candidate appended, all SVDs in one call (LAPACK per matrix,
        # so the same singular values as one at a time); the first candidate of the smallest
        # finite condition number wins, as in a scan that keeps only strict improvements
        stacked = np.concatenate([np.broadcast_to(basis[chosen], (len(rest), len(chosen),
                                                                  basis.shape[1])),
                                  basis[rest][:, None, :]], axis=1)
        conds = _conditions(stacked)
        finite = np.flatnonzero(conds < np.inf)
        if len(finite):
            best = int(rest[finite[np.argmin(conds[finite])]])
        else:                   # every candidate makes R singular: take the largest remaining
            best = int(rest[np.argmax(np.abs(basis[rest]).max(axis=1))])
        chosen.append(best)
    return chosen


def _qr_pairs(basis: np.ndarray, count: int, candidates: np.ndarray) -> list[int]:
    sub = basis[candidates]
    _, _, pivots = scipy.linalg.qr(sub.T, mode="economic", pivoting=True)
    order = [int(candidates[p]) for p in pivots]
    if count > len(order):
        order += [int(c) for c in candidates if int(c) not in order]
    chosen = order[:min(count, basis.shape[1])]
    # oversampling beyond n: continue greedily by the residual of the projection (QR of the
    # remaining rows after deflating the chosen ones)
    while len(chosen) < count:
        rows = basis[chosen]
        q, _ = np.linalg.qr(rows.T)
        rest = [int(c) for c in candidates if int(c) not in chosen]
        residual = basis[rest] - (basis[rest] @ q) @ q.T
        scores = np.linalg.norm(residual, axis=1) + 1e-12 * np.linalg.norm(basis[rest], axis=1)
        chosen.append(rest[int(np.argmax(scores))])
    return chosen


@dataclass(frozen=True)
class PairReconstruction:
    """Reconstruct full bispectral vectors from the values measured at ``pairs``."""

    pca: BispectralPCA
    pairs: tuple[int, ...]

    @property
    def rows(self) -> np.ndarray:
        return self.pca.basis[list(self.pairs)]

    @property
    def condition(self) -> float:
        return _condition(self.rows)

    def reconstruct(self, measured: np.ndarray) -> np.ndarray:
        """(…, len(pairs)) measured values → (…, K) full bispectral vectors (x = R⁺(m − f̄_p))."""
        measured = np.asarray(measured, dtype=np.float64)
        if measured.shape[-1] != len(self.pairs):
            raise BrrdfError(f"measured values have {measured.shape[-1]} pairs, the plan "
                             f"measures {len(self.pairs)}")
        pca = self.pca
        d = pca.to_domain(measured) - pca.mean[list(self.pairs)]
        coefficients = d @ np.linalg.pinv(self.rows).T
        return pca.from_domain(pca.mean + coefficients @ pca.basis.T)


def relative_rms(reconstructed: np.ndarray, truth: np.ndarray) -> float:
    """‖reconstructed − truth‖ / ‖truth‖ over all finite entries."""
    reconstructed, truth = np.asarray(reconstructed, float), np.asarray(truth, float)
    good = np.isfinite(reconstructed) & np.isfinite(truth)
    norm = np.sqrt(np.sum(truth[good] ** 2))
    return float(np.sqrt(np.sum((reconstructed[good] - truth[good]) ** 2)) / norm) if norm \
        else 0.0


def residual_curve(pca: BispectralPCA, samples: np.ndarray, max_pairs: int, *,
                   method: str = "greedy", oversample: int = 0) -> np.ndarray:
    """Relative RMS error of reconstructing ``samples`` (N × K) from 1 … ``max_pairs`` pairs.

    With p pairs the basis keeps min(p − oversample, n) ≥ 1 components.

    Both methods choose pairs one after another without looking at ``count`` (it only says
    when to stop), so the pairs for p are the first p of those for any larger count on the
    same basis: one `select_pairs` per distinct number of components, with the largest count
    that keeps it, gives every point of the curve (24 pairs from 6 components: 39 greedy
    steps instead of 300).
    """
    counts = np.arange(1, max_pairs + 1)
    components = np.maximum(1, np.minimum(counts - oversample, pca.components))
    errors = np.empty(len(counts))
    for kept in np.unique(components):
        truncated = pca.truncated(int(kept))
        group = counts[components == kept]
        order = select_pairs(truncated.basis, int(group[-1]), method=method)
        for count in group:
            pairs = tuple(order[:count])
            rec = PairReconstruction(truncated, pairs).reconstruct(samples[:, list(pairs)])
            errors[count - 1] = relative_rms(rec, samples)
    return errors


def choose_pair_count(curve: np.ndarray, target_error: float) -> int:
    """The smallest number of pairs whose error in ``curve`` (index 0: one pair) ≤ target."""
    if not target_error > 0:
        raise BrrdfError(f"target_error must be > 0, got {target_error!r}")
    below = np.flatnonzero(np.asarray(curve) <= target_error)
    if not len(below):
        raise BrrdfError(f"no number of pairs up to {len(curve)} reaches the target error "
                         f"{target_error:g} (best {float(np.min(curve)):.3g})")
    return int(below[0]) + 1
