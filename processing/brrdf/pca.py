"""The bispectral PCA of seed §4.5: a low-rank basis of bispectral BRRDF samples.

Samples are rows of a matrix F (N samples × K wavelength pairs), e.g. the pixels of the full
bispectral captures at the key turntable angles. The mean f̄ is subtracted and the SVD gives
the basis B (K × n) of the n components with the largest singular values; any sample is then
f ≈ f̄ + B x. Optionally the values are *saturated* first (seed Fig. 4.10): x̃ = sat(x), the
inverse of x = sign(x̃)(x̃² + |x̃|), i.e. x̃ = sign(x)(√(¼ + |x|) − ½) — linear for small |x|,
O(√x) for large — so a bright highlight no longer draws the first components to itself; the
inverse is applied after reconstruction. Samples can also be masked (the highlight, Fig. 4.9).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from processing.brrdf.errors import BrrdfError


def saturate(x: np.ndarray) -> np.ndarray:
    """x̃ = sign(x)(√(¼ + |x|) − ½): the inverse of `unsaturate`."""
    x = np.asarray(x, dtype=np.float64)
    return np.sign(x) * (np.sqrt(0.25 + np.abs(x)) - 0.5)


def unsaturate(x_tilde: np.ndarray) -> np.ndarray:
    """x = sign(x̃)(x̃² + |x̃|)."""
    t = np.asarray(x_tilde, dtype=np.float64)
    return np.sign(t) * (t * t + np.abs(t))


@dataclass(frozen=True)
class BispectralPCA:
    """A PCA basis of bispectral samples.

    ``mean`` (K,) and ``basis`` (K × n, orthonormal columns) live in the saturated domain when
    ``saturated``; ``singular_values`` are all of them (for the energy curve).
    """

    mean: np.ndarray
    basis: np.ndarray
    singular_values: np.ndarray
    saturated: bool = False

    @property
    def components(self) -> int:
        return self.basis.shape[1]

    @property
    def pairs(self) -> int:
        return self.basis.shape[0]

    def residual_energy(self) -> np.ndarray:
        """Fraction of the (centred) energy left after 0, 1, … all components."""
        energy = self.singular_values ** 2
        total = energy.sum()
        if total <= 0:
            return np.zeros(len(energy) + 1)
        return np.concatenate([[1.0], 1.0 - np.cumsum(energy) / total]).clip(0.0, 1.0)

    def truncated(self, components: int) -> BispectralPCA:
        if not 1 <= components <= self.basis.shape[1]:
            raise BrrdfError(f"components must be 1 … {self.basis.shape[1]}, got {components}")
        return BispectralPCA(self.mean, self.basis[:, :components], self.singular_values,
                             self.saturated)

    def to_domain(self, values: np.ndarray) -> np.ndarray:
        """Values in the basis' domain (saturated if the PCA was)."""
        return saturate(values) if self.saturated else np.asarray(values, float)

    def from_domain(self, values: np.ndarray) -> np.ndarray:
        return unsaturate(values) if self.saturated else np.asarray(values, float)

    def project(self, samples: np.ndarray) -> np.ndarray:
        """Samples (…, K) reconstructed from all kept components (for the energy check)."""
        d = self.to_domain(samples) - self.mean
        return self.from_domain(self.mean + (d @ self.basis) @ self.basis.T)


def fit_pca(samples: np.ndarray, *, components: int | None = None, saturated: bool = False,
            mask: np.ndarray | None = None) -> BispectralPCA:
    """The PCA of ``samples`` (N × K, e.g. the key-angle pixels' bispectral vectors).

    Parameters
    ----------
    samples
        One bispectral vector (K values, radiance factors) per row; rows with a NaN are left out.
    components
        Components kept (default: all with a singular value above 1e-12 of the largest).
    saturated
        Saturate the values first (seed Fig. 4.10).
    mask
        (N,) bool: the samples to use (e.g. False on the highlight, Fig. 4.9).

    Raises
    ------
    BrrdfError
        Fewer than 2 usable samples, or not a 2-D array.
    """
    samples = np.asarray(samples, dtype=np.float64)
    if samples.ndim != 2:
        raise BrrdfError(f"samples must be a 2-D array (samples × pairs), got shape "
                         f"{samples.shape}")
    keep = np.isfinite(samples).all(axis=1)
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != keep.shape:
            raise BrrdfError(f"mask has shape {mask.shape}, the samples {keep.shape}")
        keep &= mask
    data = samples[keep]
    if len(data) < 2:
        raise BrrdfError(f"the PCA needs at least 2 samples with every pair measured, got "
                         f"{len(data)}")
    domain = saturate(data) if saturated else data
    mean = domain.mean(axis=0)
    _, sigma, vt = np.linalg.svd(domain - mean, full_matrices=False)
    rank = int((sigma > 1e-12 * max(sigma[0], 1e-300)).sum()) if len(sigma) else 0
    n = rank if components is None else int(components)
    if not 1 <= n <= len(sigma):
        raise BrrdfError(f"components must be 1 … {len(sigma)}, got {components}")
    return BispectralPCA(mean, vt[:n].T.copy(), sigma, saturated)
