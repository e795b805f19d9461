"""The bispectral grid: the wavelength pairs (λ_o, λ_i) a bispectral BRRDF is sampled on.

A bispectral BRRDF sample is the lower triangle of a Donaldson matrix, emission λ_o (rows) ×
excitation λ_i (columns), with λ_o ≥ λ_i: light never gains energy (seed §4.3.2). The studio
stores it as a vector of K values, one per pair, ordered by λ_o, then λ_i (row-major over the
lower triangle). The default grid is the seed's (§4.4.3): λ_i 380–720 nm, λ_o 400–720 nm in
20 nm steps, K = 170 pairs; any other wavelengths make a grid too.

A grid wavelength is the centre of a band that reaches half-way to its neighbours; the outer
bands are as wide as the gap to their one neighbour (`band_edges`). The bands say which part of
the spectrum a grid cell stands for: resampling a reradiation matrix onto a grid integrates
over them (`processing.brrdf.reradiation.resample`).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from processing.brrdf.errors import BrrdfError

#: Two wavelengths closer than this (nm) are the same wavelength.
TOLERANCE_NM = 1e-6

DEFAULT_EXCITATION_RANGE_NM = (380.0, 720.0)
DEFAULT_EMISSION_RANGE_NM = (400.0, 720.0)
DEFAULT_STEP_NM = 20.0


def _wavelengths(name: str, values: Any) -> np.ndarray:
    """``values`` as a read-only, strictly increasing 1-D float array of positive wavelengths."""
    try:
        array = np.array(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise BrrdfError(f"`{name}` must be a list of wavelengths in nm, got {values!r}") from None
    if array.ndim != 1 or array.size == 0:
        raise BrrdfError(f"`{name}` must be a non-empty 1-D list of wavelengths, "
                         f"got shape {array.shape}")
    if not np.all(np.isfinite(array)) or not np.all(array > 0):
        raise BrrdfError(f"`{name}` must hold finite positive wavelengths (nm), got "
                         f"{_short(array)}")
    if array.size > 1 and not np.all(np.diff(array) > TOLERANCE_NM):
        raise BrrdfError(f"`{name}` must increase strictly, got {_short(array)}")
    array.setflags(write=False)
    return array


def _short(array: np.ndarray, limit: int = 6) -> str:
    shown = ", ".join(f"{v:g}" for v in array[:limit])
    return f"[{shown}{', …' if array.size > limit else ''}] nm"


def band_edges(centres_nm: Any, *, width_nm: float | None = None) -> np.ndarray:
    """The n + 1 edges of the bands centred on ``centres_nm``.

    Inner edges lie half-way between neighbours; an outer band is as wide as the gap to its
    one neighbour.

    Parameters
    ----------
    centres_nm
        Strictly increasing band centres (nm).
    width_nm
        The band width of a lone centre (required when there is only one).

    Returns
    -------
    numpy.ndarray
        ``(n + 1,)`` increasing edges (nm).

    Raises
    ------
    BrrdfError
        Not increasing, not finite, or a lone centre without ``width_nm``.
    """
    centres = _wavelengths("centres_nm", centres_nm)
    if centres.size == 1:
        if width_nm is None or not np.isfinite(width_nm) or width_nm <= 0:
            raise BrrdfError(f"a band at {centres[0]:g} nm alone needs a positive `width_nm`, "
                             f"got {width_nm!r}")
        return np.array([centres[0] - 0.5 * width_nm, centres[0] + 0.5 * width_nm])
    middle = 0.5 * (centres[1:] + centres[:-1])
    first = centres[0] - 0.5 * (centres[1] - centres[0])
    last = centres[-1] + 0.5 * (centres[-1] - centres[-2])
    return np.concatenate([[first], middle, [last]])


def _nearest_gap(*axes: np.ndarray) -> float | None:
    gaps = [np.min(np.diff(axis)) for axis in axes if axis.size > 1]
    return float(min(gaps)) if gaps else None


class BispectralGrid:
    """The wavelength pairs (λ_o, λ_i) with λ_o ≥ λ_i of a bispectral BRRDF.

    Parameters
    ----------
    excitation_nm
        Incident wavelengths λ_i (matrix columns), strictly increasing, nm.
    emission_nm
        Outgoing wavelengths λ_o (matrix rows), strictly increasing, nm.

    Attributes
    ----------
    excitation_nm, emission_nm
        The two axes (read-only float arrays).
    pairs
        ``(K, 2)`` array of (λ_o, λ_i), λ_o ≥ λ_i, ordered by λ_o then λ_i.
    diagonal
        ``(K,)`` bool: the pair is wavelength-preserving (λ_o = λ_i, reflectance).
    emission_index, excitation_index
        ``(K,)`` row and column of each pair in the (n_o, n_i) matrix.

    Raises
    ------
    BrrdfError
        An axis is empty, not increasing or not finite, or no pair has λ_o ≥ λ_i.

    Examples
    --------
    >>> grid = default_grid()
    >>> grid.n_pairs, grid.pairs[0].tolist(), int(grid.diagonal.sum())
    (170, [400.0, 380.0], 17)
    """

    def __init__(self, excitation_nm: Any, emission_nm: Any) -> None:
        self.excitation_nm = _wavelengths("excitation_nm", excitation_nm)
        self.emission_nm = _wavelengths("emission_nm", emission_nm)
        # λ_o ≥ λ_i up to the tolerance, so 400.0000000001 vs 400 is still the diagonal.
        below = self.excitation_nm[None, :] <= self.emission_nm[:, None] + TOLERANCE_NM
        rows, columns = np.nonzero(below)         # row-major: by λ_o, then λ_i
        if rows.size == 0:
            raise BrrdfError(f"no wavelength pair has λ_o ≥ λ_i: emission "
                             f"{_short(self.emission_nm)}, excitation "
                             f"{_short(self.excitation_nm)}")
        self.emission_index = rows
        self.excitation_index = columns
        self.pairs = np.stack([self.emission_nm[rows], self.excitation_nm[columns]], axis=1)
        self.diagonal = np.abs(self.pairs[:, 0] - self.pairs[:, 1]) <= TOLERANCE_NM
        for array in (self.emission_index, self.excitation_index, self.pairs, self.diagonal):
            array.setflags(write=False)
        gap = _nearest_gap(self.excitation_nm, self.emission_nm)
        if gap is None:
            raise BrrdfError("a grid of one excitation and one emission wavelength has no band "
                             "width; give one axis at least two wavelengths")
        self.excitation_edges_nm = band_edges(self.excitation_nm, width_nm=gap)
        self.emission_edges_nm = band_edges(self.emission_nm, width_nm=gap)
        self.excitation_edges_nm.setflags(write=False)
        self.emission_edges_nm.setflags(write=False)

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def regular(cls, excitation_range_nm: tuple[float, float] = DEFAULT_EXCITATION_RANGE_NM,
                emission_range_nm: tuple[float, float] = DEFAULT_EMISSION_RANGE_NM,
                step_nm: float = DEFAULT_STEP_NM) -> BispectralGrid:
        """A grid of evenly spaced wavelengths ``start, start + step, … ≤ stop`` on each axis.

        Raises
        ------
        BrrdfError
            A non-positive step, or a range whose stop is below its start.
        """
        if not np.isfinite(step_nm) or step_nm <= 0:
            raise BrrdfError(f"`step_nm` must be a positive number of nm, got {step_nm!r}")

        def axis(name: str, bounds: tuple[float, float]) -> np.ndarray:
            try:
                start, stop = (float(v) for v in bounds)
            except (TypeError, ValueError):
                raise BrrdfError(f"`{name}` must be (start, stop) in nm, got {bounds!r}") from None
            if not (np.isfinite(start) and np.isfinite(stop)) or stop < start:
                raise BrrdfError(f"`{name}` must be (start, stop) with stop ≥ start, "
                                 f"got {bounds!r}")
            count = int(np.floor((stop - start) / step_nm + 1e-9)) + 1
            return start + step_nm * np.arange(count)

        return cls(axis("excitation_range_nm", excitation_range_nm),
                   axis("emission_range_nm", emission_range_nm))

    @classmethod
    def from_dict(cls, document: Any, *, where: str = "grid") -> BispectralGrid:
        """The grid of a `to_dict` document (e.g. a store's attribute); ``where`` names it in
        errors."""
        if not isinstance(document, Mapping):
            raise BrrdfError(f"{where}: expected a table with excitation_nm and emission_nm, "
                             f"got {type(document).__name__}")
        for key in ("excitation_nm", "emission_nm"):
            value = document.get(key)
            if not isinstance(value, list) or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                raise BrrdfError(f"{where}.{key}: expected a list of wavelengths (nm), "
                                 f"got {value!r:.60}")
        try:
            return cls(document["excitation_nm"], document["emission_nm"])
        except BrrdfError as exc:
            raise BrrdfError(f"{where}: {exc}") from None

    def to_dict(self) -> dict[str, list[float]]:
        """``{"excitation_nm": […], "emission_nm": […]}`` (JSON/TOML-ready)."""
        return {"excitation_nm": self.excitation_nm.tolist(),
                "emission_nm": self.emission_nm.tolist()}

    # -- sizes ----------------------------------------------------------------------------------
    @property
    def n_pairs(self) -> int:
        """K, the number of pairs."""
        return int(self.pairs.shape[0])

    @property
    def n_emission(self) -> int:
        return int(self.emission_nm.size)

    @property
    def n_excitation(self) -> int:
        return int(self.excitation_nm.size)

    def __len__(self) -> int:
        return self.n_pairs

    # -- vectors and matrices -------------------------------------------------------------------
    def to_matrix(self, values: Any) -> np.ndarray:
        """The (…, n_o, n_i) Donaldson matrix of (…, K) pair values, NaN where λ_o < λ_i.

        Raises
        ------
        BrrdfError
            The last axis of ``values`` is not K long.
        """
        vector = np.asarray(values, dtype=np.float64)
        if vector.ndim == 0 or vector.shape[-1] != self.n_pairs:
            raise BrrdfError(f"`values` must have {self.n_pairs} pair values on its last axis, "
                             f"got shape {vector.shape}")
        matrix = np.full(vector.shape[:-1] + (self.n_emission, self.n_excitation), np.nan)
        matrix[..., self.emission_index, self.excitation_index] = vector
        return matrix

    def from_matrix(self, matrix: Any) -> np.ndarray:
        """The (…, K) pair values of a (…, n_o, n_i) matrix (its upper triangle is ignored).

        Raises
        ------
        BrrdfError
            The last two axes of ``matrix`` are not (n_o, n_i).
        """
        array = np.asarray(matrix, dtype=np.float64)
        if array.ndim < 2 or array.shape[-2:] != (self.n_emission, self.n_excitation):
            raise BrrdfError(f"`matrix` must end in ({self.n_emission}, {self.n_excitation}) "
                             f"(emission × excitation), got shape {array.shape}")
        return array[..., self.emission_index, self.excitation_index].copy()

    def index(self, emission_nm: float, excitation_nm: float) -> int:
        """The position in the K pairs of (λ_o, λ_i).

        Raises
        ------
        BrrdfError
            (λ_o, λ_i) is not a pair of this grid.
        """
        hits = np.nonzero((np.abs(self.pairs[:, 0] - emission_nm) <= TOLERANCE_NM)
                          & (np.abs(self.pairs[:, 1] - excitation_nm) <= TOLERANCE_NM))[0]
        if hits.size == 0:
            raise BrrdfError(f"(λ_o, λ_i) = ({emission_nm!r}, {excitation_nm!r}) nm is not a "
                             f"pair of the grid (λ_o ≥ λ_i on {self.describe()})")
        return int(hits[0])

    def describe(self) -> str:
        """One line: the two ranges, steps if regular, and K."""
        def axis(values: np.ndarray) -> str:
            if values.size == 1:
                return f"{values[0]:g} nm"
            steps = np.diff(values)
            step = f", {steps[0]:g} nm" if np.allclose(steps, steps[0]) else ", uneven"
            return f"{values[0]:g}–{values[-1]:g} nm{step}"
        return (f"λ_i {axis(self.excitation_nm)}, λ_o {axis(self.emission_nm)}: "
                f"{self.n_pairs} pairs")

    # -- identity -------------------------------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BispectralGrid):
            return NotImplemented
        return (np.array_equal(self.excitation_nm, other.excitation_nm)
                and np.array_equal(self.emission_nm, other.emission_nm))

    def __hash__(self) -> int:
        return hash((self.excitation_nm.tobytes(), self.emission_nm.tobytes()))

    def __repr__(self) -> str:
        return f"BispectralGrid({self.describe()})"


def default_grid() -> BispectralGrid:
    """The seed's grid (§4.4.3): λ_i 380–720 nm, λ_o 400–720 nm, 20 nm steps, 170 pairs."""
    return BispectralGrid.regular(DEFAULT_EXCITATION_RANGE_NM, DEFAULT_EMISSION_RANGE_NM,
                                  DEFAULT_STEP_NM)
