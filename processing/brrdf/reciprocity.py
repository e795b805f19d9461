"""The reciprocity check of the goniometer's geometry (seed §4.4.2, after Havran et al.).

Helmholtz reciprocity makes a wavelength-preserving BRDF symmetric in its two directions:
f(θ_o, θ_i, φ_d) = f(θ_i, θ_o, φ_d). Fluorescence breaks it by nature, so the check runs on the
diagonal (wavelength-preserving) pairs of a non-fluorescent sample. What it measures is the
setup: a wrong sphere position, a wrong turntable zero or a forgotten cos θ_i in the
processing make the measured table asymmetric.

The figure is the relative RMS asymmetry over every bin (a, b, c) with a ≠ b whose mirror bin
(b, a, c) also holds samples:

    asymmetry = √(Σ (f_abc − f_bac)²) / √(Σ ((f_abc + f_bac) / 2)²)

(each unordered pair of bins counted once), 0 for a reciprocal material measured without
error.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from processing.brrdf.errors import BrrdfError
from processing.brrdf.table import BrrdfTable


@dataclass(frozen=True)
class ReciprocityReport:
    """The reciprocity figure of a table.

    Attributes
    ----------
    relative_rms_asymmetry
        Over all compared bins and pairs (module docstring).
    max_relative_asymmetry
        The largest |f_abc − f_bac| / ((|f_abc| + |f_bac|) / 2) of any compared bin and pair.
    per_pair
        (P,) the relative RMS asymmetry of each checked pair.
    pair_indices
        (P,) the checked pairs (indices into the grid).
    bins_compared
        Unordered bin pairs compared.
    """

    relative_rms_asymmetry: float
    max_relative_asymmetry: float
    per_pair: np.ndarray
    pair_indices: np.ndarray
    bins_compared: int

    def to_dict(self) -> dict[str, object]:
        """JSON-ready."""
        return {"relative_rms_asymmetry": self.relative_rms_asymmetry,
                "max_relative_asymmetry": self.max_relative_asymmetry,
                "per_pair": self.per_pair.tolist(), "pair_indices": self.pair_indices.tolist(),
                "bins_compared": self.bins_compared}


def reciprocity_check(table: BrrdfTable, *, pairs: Sequence[int] | None = None,
                      measured_only: bool = True, min_half_angle_rad: float = 0.0
                      ) -> ReciprocityReport:
    """Compare f(θ_o, θ_i, φ_d) with f(θ_i, θ_o, φ_d) over the table's bins.

    Parameters
    ----------
    table
        A table with as many θ_o as θ_i bins (accumulated or finished).
    pairs
        Pair indices to check; default the grid's diagonal (wavelength-preserving) pairs.
    measured_only
        Compare only bins that hold samples on both sides (default); False compares every bin
        of a finished table (diffusion-filled ones too).
    min_half_angle_rad
        Leave out bins whose centre's half angle θ_h is smaller (the highlight: a narrow lobe
        changes so much within a bin that a bin's mean depends on where its samples fall).

    Returns
    -------
    ReciprocityReport

    Raises
    ------
    BrrdfError
        θ_o and θ_i binned differently, bad pair indices, or no bin pair to compare.
    """
    n_o, n_i, _ = table.bins
    if n_o != n_i:
        raise BrrdfError(f"reciprocity needs as many θ_o as θ_i bins, the table has {n_o} and "
                         f"{n_i}")
    grid = table.grid
    if pairs is None:
        chosen = np.nonzero(grid.diagonal)[0]
    else:
        chosen = np.asarray(pairs)
        if chosen.ndim != 1 or not np.issubdtype(chosen.dtype, np.integer) or chosen.size == 0 \
                or chosen.min() < 0 or chosen.max() >= grid.n_pairs:
            raise BrrdfError(f"`pairs` must be pair indices 0 … {grid.n_pairs - 1}, got {pairs!r}")
    if chosen.size == 0:
        raise BrrdfError("the grid has no wavelength-preserving pair to check reciprocity on")
    if measured_only:
        values = table.means()[..., chosen]
        present = table.measured
    else:
        values = np.asarray(table.values)[..., chosen]          # refuses an unfinished table
        present = np.ones(table.bins, dtype=bool)
    mirrored = np.swapaxes(values, 0, 1)
    upper = np.triu(np.ones((n_o, n_o), dtype=bool), k=1)[..., None]   # a < b: once each
    compare = present & np.swapaxes(present, 0, 1) & upper
    if min_half_angle_rad > 0:
        from processing.brrdf.geometry import half_difference
        theta_o, theta_i, phi_d = np.meshgrid(*table.bin_centres(), indexing="ij")
        theta_h, _, _ = half_difference(theta_o, theta_i, phi_d)
        compare &= theta_h >= min_half_angle_rad
    count = int(compare.sum())
    if count == 0:
        raise BrrdfError("no bin and its mirror (θ_o ↔ θ_i) both hold samples: nothing to "
                         "compare")
    a, b = values[compare], mirrored[compare]                  # (count, P)
    difference = a - b
    mean = 0.5 * (a + b)

    def ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den > 0, np.sqrt(num) / np.sqrt(den), 0.0)

    per_pair = ratio(np.sum(difference ** 2, axis=0), np.sum(mean ** 2, axis=0))
    overall = float(ratio(np.sum(difference ** 2), np.sum(mean ** 2)))
    scale = 0.5 * (np.abs(a) + np.abs(b))
    with np.errstate(invalid="ignore", divide="ignore"):
        relative = np.where(scale > 0, np.abs(difference) / scale, 0.0)
    return ReciprocityReport(overall, float(relative.max()), per_pair, chosen, count)
