"""The tabulated bispectral BRRDF: samples binned over (θ_o, θ_i, φ_d), holes filled by
diffusion, looked up by multilinear interpolation (seed §4.4.3).

Each of the K wavelength pairs of a `BispectralGrid` gets the same angular table of
n_θo × n_θi × n_φd bins (32³, or 64³ for specular materials): θ_o and θ_i split [0, π/2] into
equal bins, φ_d splits [0, π]. A bin holds the mean of the samples that fall in it. Bins no
sample reached (the turntable's coarse steps leave gaps between the slices each angle
covers, and some configurations are never reached) are filled by diffusion: the filled
values solve Laplace's equation over the bins with the measured bins held fixed (each empty
bin is the mean of its six neighbours; the table's faces are mirrors), for every pair
separately with the same operator — across bins, never across pairs.

`lookup` interpolates multilinearly between bin centres; beyond the outermost centres (within
half a bin of the domain's faces) values are held constant, which for φ_d at 0 and π is the
mirror symmetry of an isotropic BRDF.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import scipy.sparse as sparse
import scipy.sparse.linalg as sparse_linalg

from processing.brrdf.errors import BrrdfError
from processing.brrdf.geometry import SphereAngles
from processing.brrdf.grid import BispectralGrid

DEFAULT_BINS = (32, 32, 32)
SPECULAR_BINS = (64, 64, 64)
#: The upper end of each angle axis: θ_o, θ_i ∈ [0, π/2], φ_d ∈ [0, π].
AXIS_MAX = (math.pi / 2, math.pi / 2, math.pi)
AXIS_NAMES = ("theta_o", "theta_i", "phi_d")
#: Angles this far outside their range (rounding of arccos) count as on its edge.
ANGLE_SLACK = 1e-9
FILL_METHODS = ("diffusion",)
#: Values interpolated per block of a lookup (points × pairs), to bound its memory.
_LOOKUP_BLOCK = 2 ** 22


def _bins(bins: Any) -> tuple[int, int, int]:
    try:
        values = tuple(int(b) for b in bins)
        exact = all(float(b) == int(b) for b in bins)
    except (TypeError, ValueError):
        raise BrrdfError(f"`bins` must be three bin counts (n_θo, n_θi, n_φd), "
                         f"got {bins!r}") from None
    if len(values) != 3 or not exact or not all(2 <= b <= 512 for b in values):
        raise BrrdfError(f"`bins` must be three whole bin counts 2 … 512, got {bins!r}")
    return values  # type: ignore[return-value]


def bin_centres(bins: Any = DEFAULT_BINS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The centres of the θ_o, θ_i and φ_d bins (radians)."""
    counts = _bins(bins)
    return tuple((np.arange(n) + 0.5) * (top / n)                     # type: ignore[return-value]
                 for n, top in zip(counts, AXIS_MAX))


def fold_phi(phi_d: Any) -> np.ndarray:
    """Any azimuth difference folded into [0, π] (isotropy: φ and −φ, φ and 2π − φ agree)."""
    phi = np.asarray(phi_d, dtype=np.float64)
    return np.abs(np.mod(phi + math.pi, 2 * math.pi) - math.pi)


def _angle_arrays(theta_o, theta_i, phi_d, *, fold: bool) -> list[np.ndarray]:
    try:
        arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64)
                                       for a in (theta_o, theta_i, phi_d)))
    except ValueError:
        raise BrrdfError(f"theta_o, theta_i and phi_d must have one shape, got "
                         f"{np.shape(theta_o)}, {np.shape(theta_i)}, {np.shape(phi_d)}") from None
    arrays = list(arrays)
    if fold:
        arrays[2] = fold_phi(arrays[2])
    checked = []
    for name, array, top in zip(AXIS_NAMES, arrays, AXIS_MAX):
        finite = array[np.isfinite(array)]
        if finite.size and (finite.min() < -ANGLE_SLACK or finite.max() > top + ANGLE_SLACK):
            raise BrrdfError(f"`{name}` must be within 0 … {top:.6g} rad, got "
                             f"{finite.min():.6g} … {finite.max():.6g}")
        checked.append(np.clip(np.asarray(array, dtype=np.float64), 0.0, top))
    return checked


class BrrdfTable:
    """A bispectral BRRDF tabulated over (θ_o, θ_i, φ_d) bins × K wavelength pairs.

    Build one with `accumulate` (samples) and `finish` (fill empty bins), or from values
    (`from_values`, `from_function`). Values are in the radiance-factor convention of the grid.

    Parameters
    ----------
    grid
        The wavelength pairs.
    bins
        (n_θo, n_θi, n_φd), 2 … 512 each; `DEFAULT_BINS` = 32³, `SPECULAR_BINS` = 64³.
    metadata
        JSON-compatible description (material, provenance), kept with the table in a store.

    Raises
    ------
    BrrdfError
        Bad ``bins``.
    """

    def __init__(self, grid: BispectralGrid, bins: Any = DEFAULT_BINS, *,
                 metadata: Mapping[str, Any] | None = None) -> None:
        if not isinstance(grid, BispectralGrid):
            raise BrrdfError(f"`grid` must be a BispectralGrid, got {type(grid).__name__}")
        self.grid = grid
        self.bins = _bins(bins)
        self.metadata: dict[str, Any] = dict(metadata or {})
        self._sums = np.zeros(self.bins + (grid.n_pairs,))
        self._counts = np.zeros(self.bins, dtype=np.int64)
        self._values: np.ndarray | None = None

    # -- construction from values ---------------------------------------------------------------
    @classmethod
    def from_values(cls, grid: BispectralGrid, values: Any, counts: Any = None, *,
                    metadata: Mapping[str, Any] | None = None) -> BrrdfTable:
        """A finished table holding ``values`` (n_θo, n_θi, n_φd, K) as they are.

        Parameters
        ----------
        counts
            Samples per bin (n_θo, n_θi, n_φd), for the record (0 = a filled bin); default
            all ones.

        Raises
        ------
        BrrdfError
            Shapes that do not match each other or the grid, non-finite values, negative
            counts.
        """
        array = np.array(values, dtype=np.float64)
        if array.ndim != 4 or array.shape[-1] != grid.n_pairs:
            raise BrrdfError(f"`values` must have shape (n_θo, n_θi, n_φd, {grid.n_pairs}), "
                             f"got {array.shape}")
        table = cls(grid, array.shape[:3], metadata=metadata)
        if not np.all(np.isfinite(array)):
            raise BrrdfError("`values` must be finite (a finished table has no empty bins)")
        if counts is None:
            count_array = np.ones(table.bins, dtype=np.int64)
        else:
            count_array = np.asarray(counts)
            if count_array.shape != table.bins or not np.issubdtype(count_array.dtype,
                                                                    np.integer):
                raise BrrdfError(f"`counts` must be integers of shape {table.bins}, got "
                                 f"{count_array.dtype} {count_array.shape}")
            if count_array.size and count_array.min() < 0:
                raise BrrdfError("`counts` must not be negative")
            count_array = count_array.astype(np.int64)
        table._counts = count_array
        table._sums = None                                        # type: ignore[assignment]
        array.setflags(write=False)
        table._values = array
        return table

    @classmethod
    def from_function(cls, grid: BispectralGrid, function: Callable[..., Any],
                      bins: Any = DEFAULT_BINS, *, metadata: Mapping[str, Any] | None = None
                      ) -> BrrdfTable:
        """A finished table of ``function(theta_o, theta_i, phi_d) -> (…, K)`` at the bin
        centres (ground truth of a simulated material, analytic test materials)."""
        centres = bin_centres(bins)
        grids = np.meshgrid(*centres, indexing="ij")
        values = np.asarray(function(*grids), dtype=np.float64)
        shape = tuple(len(c) for c in centres) + (grid.n_pairs,)
        try:
            values = np.broadcast_to(values, shape)
        except ValueError:
            raise BrrdfError(f"`function` must return values of shape {shape}, got "
                             f"{values.shape}") from None
        return cls.from_values(grid, values, metadata=metadata)

    # -- properties -----------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        """True once every bin has a value (`finish`, `from_values`)."""
        return self._values is not None

    @property
    def counts(self) -> np.ndarray:
        """Samples per bin (n_θo, n_θi, n_φd) (a read-only view)."""
        view = self._counts.view()
        view.setflags(write=False)
        return view

    @property
    def measured(self) -> np.ndarray:
        """Bins that hold samples (the rest were filled)."""
        return self._counts > 0

    @property
    def values(self) -> np.ndarray:
        """The finished table (n_θo, n_θi, n_φd, K), read-only.

        Raises
        ------
        BrrdfError
            The table is not finished.
        """
        if self._values is None:
            raise BrrdfError("the BRRDF table is not finished: call finish() after accumulating")
        return self._values

    def bin_centres(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres of the θ_o, θ_i and φ_d bins (radians)."""
        return bin_centres(self.bins)

    def bin_index(self, theta_o, theta_i, phi_d) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The bin (i, j, k) of each angle triple (φ_d is folded into [0, π] first).

        Raises
        ------
        BrrdfError
            An angle outside its range.
        """
        arrays = _angle_arrays(theta_o, theta_i, phi_d, fold=True)
        return tuple(np.minimum((a * (n / top)).astype(np.int64), n - 1)  # type: ignore
                     for a, n, top in zip(arrays, self.bins, AXIS_MAX))

    # -- samples --------------------------------------------------------------------------------
    def accumulate(self, angles: SphereAngles | tuple[Any, Any, Any], values: Any) -> int:
        """Add samples to their bins.

        Parameters
        ----------
        angles
            A `SphereAngles` (its masked pixels), or a tuple (θ_o, θ_i, φ_d) of arrays of one
            shape S. Samples with a NaN angle are skipped (the background of a sphere image).
        values
            (…, K) pair values: S + (K,), or for a `SphereAngles` also (n_masked, K) in the
            order of `SphereAngles.samples`. Samples with any non-finite value are skipped
            (no valid exposure).

        Returns
        -------
        int
            The number of samples added.

        Raises
        ------
        BrrdfError
            The table is finished, shapes disagree, or an angle is out of range.
        """
        if self.finished:
            raise BrrdfError("the BRRDF table is finished; accumulate into a new table")
        data = np.asarray(values, dtype=np.float64)
        if isinstance(angles, SphereAngles):
            if data.ndim == 2 and data.shape[0] == int(angles.mask.sum()) \
                    and data.shape[:-1] != angles.shape:
                theta_o, theta_i, phi_d = angles.samples()
            else:
                theta_o, theta_i, phi_d = angles.theta_o, angles.theta_i, angles.phi_d
        else:
            try:
                theta_o, theta_i, phi_d = angles
            except (TypeError, ValueError):
                raise BrrdfError("`angles` must be SphereAngles or (theta_o, theta_i, phi_d)"
                                 ) from None
        arrays = _angle_arrays(theta_o, theta_i, phi_d, fold=True)
        shape = arrays[0].shape
        if data.shape != shape + (self.grid.n_pairs,):
            raise BrrdfError(f"`values` must have shape {shape + (self.grid.n_pairs,)} (the "
                             f"angles' shape, then the {self.grid.n_pairs} pairs), got "
                             f"{data.shape}")
        flat_values = data.reshape(-1, self.grid.n_pairs)
        keep = (np.all(np.isfinite(np.stack([a.ravel() for a in arrays])), axis=0)
                & np.all(np.isfinite(flat_values), axis=1))
        i, j, k = (np.minimum((a.ravel()[keep] * (n / top)).astype(np.int64), n - 1)
                   for a, n, top in zip(arrays, self.bins, AXIS_MAX))
        flat = np.ravel_multi_index((i, j, k), self.bins)
        # A sparse (touched bins × samples) indicator times the values: the per-bin sums of
        # all pairs at once, without a dense array of every bin.
        touched, row = np.unique(flat, return_inverse=True)
        indicator = sparse.csr_matrix((np.ones(flat.size), (row, np.arange(flat.size))),
                                      shape=(touched.size, flat.size))
        sums = self._sums.reshape(-1, self.grid.n_pairs)
        sums[touched] += indicator @ flat_values[keep]
        self._counts += np.bincount(flat, minlength=math.prod(self.bins)).reshape(self.bins)
        return int(flat.size)

    def means(self) -> np.ndarray:
        """The mean of each bin's samples (n_θo, n_θi, n_φd, K), NaN where a bin is empty (for
        a finished table: its values)."""
        if self._values is not None:
            return np.array(self._values)
        with np.errstate(invalid="ignore", divide="ignore"):
            return self._sums / np.where(self._counts > 0, self._counts, np.nan)[..., None]

    def finish(self, fill: str = "diffusion") -> BrrdfTable:
        """A finished copy: bin means, empty bins filled.

        Parameters
        ----------
        fill
            ``"diffusion"``: Laplace's equation over the bins with the measured bins fixed
            (module docstring).

        Raises
        ------
        BrrdfError
            No bin holds a sample, or an unknown ``fill``.
        """
        if fill not in FILL_METHODS:
            raise BrrdfError(f"`fill` must be one of {', '.join(FILL_METHODS)}, got {fill!r}")
        if self.finished:
            return self
        measured = self._counts > 0
        if not measured.any():
            raise BrrdfError("no samples in the BRRDF table: nothing to fill the bins from")
        filled = diffuse(self.means(), measured)
        return BrrdfTable.from_values(self.grid, filled, self._counts, metadata=self.metadata)

    # -- lookup ---------------------------------------------------------------------------------
    def lookup(self, theta_o, theta_i, phi_d, *, pair: int | None = None) -> np.ndarray:
        """f̃(θ_o, θ_i, φ_d) by multilinear interpolation between bin centres.

        Parameters
        ----------
        theta_o, theta_i, phi_d
            Arrays of one shape S (broadcast); φ_d is folded into [0, π]. NaN gives NaN.
        pair
            One pair's index in the grid; default all K.

        Returns
        -------
        numpy.ndarray
            S + (K,), or S for one ``pair``.

        Raises
        ------
        BrrdfError
            The table is not finished, an angle is out of range, or a bad ``pair``.
        """
        table = self.values
        if pair is not None:
            if isinstance(pair, bool) or not isinstance(pair, (int, np.integer)) \
                    or not 0 <= pair < self.grid.n_pairs:
                raise BrrdfError(f"`pair` must be an index 0 … {self.grid.n_pairs - 1}, "
                                 f"got {pair!r}")
            table = np.ascontiguousarray(table[..., int(pair)])[..., None]
        arrays = _angle_arrays(theta_o, theta_i, phi_d, fold=True)
        shape = arrays[0].shape
        flat = [a.ravel() for a in arrays]
        channels = table.shape[-1]
        result = np.empty((flat[0].size, channels))
        block = max(1, _LOOKUP_BLOCK // channels)       # bounds the temporaries' memory
        for start in range(0, flat[0].size, block):
            part = slice(start, start + block)
            result[part] = self._interpolate(table, [a[part] for a in flat])
        result = result.reshape(shape + (channels,))
        return result[..., 0] if pair is not None else result

    def _interpolate(self, table: np.ndarray, angles: list[np.ndarray]) -> np.ndarray:
        valid = np.all(np.isfinite(np.stack(angles)), axis=0)
        lower, fraction = [], []
        for a, n, top in zip(angles, self.bins, AXIS_MAX):
            position = np.where(valid, a, 0.0) * (n / top) - 0.5       # in bin-centre units
            base = np.clip(np.floor(position), 0, n - 2).astype(np.int64)
            lower.append(base)
            fraction.append(np.clip(position - base, 0.0, 1.0))
        result = np.zeros((valid.size, table.shape[-1]))
        for corner in range(8):
            offsets = ((corner >> 2) & 1, (corner >> 1) & 1, corner & 1)
            weight = np.ones(valid.size)
            for axis, offset in enumerate(offsets):
                weight *= fraction[axis] if offset else 1.0 - fraction[axis]
            result += weight[:, None] * table[lower[0] + offsets[0], lower[1] + offsets[1],
                                              lower[2] + offsets[2]]
        result[~valid] = np.nan
        return result


def _laplacian(bins: tuple[int, int, int]) -> sparse.csr_matrix:
    """The 6-neighbour adjacency of the bins (a face's missing neighbours: mirror faces)."""
    index = np.arange(math.prod(bins)).reshape(bins)
    rows, columns = [], []
    for axis in range(3):
        first = np.take(index, range(bins[axis] - 1), axis=axis).ravel()
        second = np.take(index, range(1, bins[axis]), axis=axis).ravel()
        rows += [first, second]
        columns += [second, first]
    rows_all, columns_all = np.concatenate(rows), np.concatenate(columns)
    return sparse.csr_matrix((np.ones(rows_all.size), (rows_all, columns_all)),
                             shape=(index.size, index.size))


def diffuse(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Fill the bins outside ``known`` by diffusion from the bins inside it.

    Solves the discrete Laplace equation — each unknown bin equals the mean of its six (fewer
    at the faces) neighbours — with the known bins as fixed values, for every trailing channel
    (wavelength pair) separately with the same operator.

    Parameters
    ----------
    values
        (n0, n1, n2, C) values; only the known bins are read.
    known
        (n0, n1, n2) bool, at least one True.

    Returns
    -------
    numpy.ndarray
        (n0, n1, n2, C): the known bins unchanged, the others filled.
    """
    bins = known.shape
    channels = values.shape[-1]
    flat_known = known.ravel()
    flat_values = values.reshape(-1, channels)
    out = np.array(flat_values)
    unknown = ~flat_known
    if not unknown.any():
        return out.reshape(values.shape)
    adjacency = _laplacian(bins)
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    operator = (sparse.diags(degree) - adjacency).tocsr()
    # Every unknown component touches a known bin (the bins are connected), so the
    # restricted operator is positive definite.
    system = operator[unknown][:, unknown].tocsc()
    coupling = adjacency[unknown][:, flat_known]
    rhs = np.asarray(coupling @ flat_values[flat_known])
    # Symmetric and positive definite: SuperLU's symmetric mode (minimum degree on A + Aᵀ, the
    # diagonal as pivots) fills the factors half as much as its default column ordering; all
    # channels in one solve. For a 32³ table with 170 channels: 2.4 s instead of 7.5 s, equal
    # to 1e-15 of the values.
    solver = sparse_linalg.splu(system, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                options={"SymmetricMode": True})
    out[unknown] = solver.solve(np.asfortranarray(rhs))
    return out.reshape(values.shape)
