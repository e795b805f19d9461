"""Beer–Lambert absorption of the laser in the dye solution (seed §3.3.2, §3.4.1)."""
from __future__ import annotations

import numpy as np


def transmitted_fraction(path_mm: np.ndarray, attenuation_per_mm: float) -> np.ndarray:
    """Fraction exp(−μ·d) of the power left after ``path_mm`` of liquid.

    Raises
    ------
    ValueError
        If ``attenuation_per_mm`` is negative.
    """
    if not attenuation_per_mm >= 0:
        raise ValueError(f"`attenuation_per_mm` must be >= 0, got {attenuation_per_mm!r}")
    return np.exp(-attenuation_per_mm * np.asarray(path_mm, dtype=float))


def absorbed_density(path_mm: np.ndarray, attenuation_per_mm: float) -> np.ndarray:
    """Power absorbed per mm at depth ``path_mm`` (per unit entering power): μ·exp(−μ·d).

    The dye re-emits isotropically in proportion to this (fluorescence, seed §3.3.2).
    """
    return attenuation_per_mm * transmitted_fraction(path_mm, attenuation_per_mm)
