"""Spectral calibration of the bispectral goniometer (seed §4.4.2) and HDR exposure merging.

**The nominal chain.** A capture of pair k = (λ_o, λ_i) collects (per pixel, per second)

    c_k = G · Σ_a Σ_b w_cam,k(a) · A(a, b) · w_light,k(b)

with A the material's reradiation matrix on a fine wavelength grid (diagonal = reflectance,
off-diagonal cells band-integrated over each fine excitation bin), w_cam the camera branch
(camera filter tuned to λ_o × QE × the photon count, summed over the fine bins), w_light the
light branch (spectral irradiance at the sample: the xenon lamp through the light filter tuned
to λ_i, or a UV LED) and G the unknown absolute scale (lamp power, geometry, exposure). The
`SpectralChain` holds w_cam and w_light of every pair (`processing.brrdf.optics` computes them
for the virtual goniometer; for a real bench they are the manufacturers' or measured curves).

From the chain, the *nominal response* r_k — the signal per unit radiance factor f̃_k on the
grid — is

- diagonal pairs (reflectance): r_k = Σ_a w_cam,k(a) w_light,k(a), the overlap of the two
  pass bands;
- fluorescence pairs: r_k = (Σ_a w_cam,k(a)) (Σ_b w_light,k(b)) Δ / W_i, the two branches'
  throughputs, with the fine step Δ and the grid's excitation band width W_i (f̃ is
  band-integrated over the excitation band).

**Spectralon normalisation** (`calibrate_spectralon`). A flat Spectralon target (99 %,
quasi-Lambertian, wavelength-preserving) is captured at every pair. Because neighbouring
filter bands overlap (crosstalk), the wavelength-preserving reflection also leaks into the
off-diagonal cells. The scaling is s_k = g(λ_o) / r_k with one factor g per emission row,
chosen so that the row of the scaled Spectralon capture s_k c_k sums to 0.99 (the seed's
normalisation; in the studio's radiance-factor convention a row sum is the response to light
of equal energy per band). Any captured value then becomes f̃_k = s_k c_k.

**Crosstalk correction** (`correct_crosstalk`). The scaled Spectralon tells, per
off-diagonal pair, how much of a unit reflectance leaks there: ℓ_k = S̃_k / 0.99. A sample's
reflectance ρ at the leaking wavelengths (the centroid of the two pass bands' overlap) comes
from its own diagonal, scaled up by the Spectralon's diagonal share 0.99 / S̃_oo; its predicted
leak ℓ_k ρ is subtracted from the off-diagonal cell and given back to the diagonal of the same
row, so row sums — what the normalisation fixed — are kept and the Spectralon itself becomes
0.99 on the diagonal and 0 elsewhere.

**HDR merge** (`merge_exposures`): per pixel, the rate (electrons per second) from an exposure
series, weighted by inverse variance over the unsaturated, above-noise exposures.

The captured values handed to the calibration are per-pair signals already corrected for
geometry (a sphere pixel's value divided by cos θ_i and the Spectralon's by the cosine of its
incidence angle, both at the same distances): the calibration is spectral only.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import BispectralGrid
from processing.optics.sensor import SensorModel

#: Spectralon's reflectance (seed §4.4.2: 99 %, quasi-Lambertian across the spectrum).
SPECTRALON_REFLECTANCE = 0.99


# -- the nominal chain -----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SpectralChain:
    """The detection and illumination weights of every capture of a grid.

    Parameters
    ----------
    wavelength_nm
        (M,) evenly spaced fine wavelengths (nm).
    detection
        (K, M) w_cam of each pair: the camera branch's signal per unit spectral radiance at
        each fine wavelength (filter × QE × photon factor × Δ), non-negative.
    illumination
        (K, M) w_light of each pair: the spectral irradiance at the sample per nm (source ×
        light filter, or an unfiltered LED), non-negative.

    Raises
    ------
    BrrdfError
        Shapes that disagree, uneven or non-increasing wavelengths, negative or non-finite
        weights.
    """

    wavelength_nm: np.ndarray
    detection: np.ndarray
    illumination: np.ndarray

    def __post_init__(self) -> None:
        wavelengths = np.array(self.wavelength_nm, dtype=np.float64)
        if wavelengths.ndim != 1 or wavelengths.size < 2:
            raise BrrdfError("`wavelength_nm` must hold at least two wavelengths")
        steps = np.diff(wavelengths)
        if not np.all(np.isfinite(wavelengths)) or steps.min() <= 0 \
                or not np.allclose(steps, steps[0], rtol=1e-9, atol=0):
            raise BrrdfError("`wavelength_nm` must be evenly spaced and increasing")
        arrays = {}
        for name in ("detection", "illumination"):
            array = np.array(getattr(self, name), dtype=np.float64)
            if array.ndim != 2 or array.shape[1] != wavelengths.size:
                raise BrrdfError(f"`{name}` must have shape (K, {wavelengths.size}), got "
                                 f"{array.shape}")
            if not np.all(np.isfinite(array)) or array.min() < 0:
                raise BrrdfError(f"`{name}` must be finite and non-negative")
            array.setflags(write=False)
            arrays[name] = array
        if arrays["detection"].shape != arrays["illumination"].shape:
            raise BrrdfError(f"`detection` {arrays['detection'].shape} and `illumination` "
                             f"{arrays['illumination'].shape} must have one shape")
        wavelengths.setflags(write=False)
        object.__setattr__(self, "wavelength_nm", wavelengths)
        object.__setattr__(self, "detection", arrays["detection"])
        object.__setattr__(self, "illumination", arrays["illumination"])

    @property
    def step_nm(self) -> float:
        return float(self.wavelength_nm[1] - self.wavelength_nm[0])

    def _check(self, grid: BispectralGrid) -> None:
        if self.detection.shape[0] != grid.n_pairs:
            raise BrrdfError(f"the spectral chain has {self.detection.shape[0]} captures, the "
                             f"grid {grid.n_pairs} pairs")

    def signal(self, fine_matrix: Any) -> np.ndarray:
        """(K,) signal per unit G of a material given on the fine wavelengths: (M, M) emission ×
        excitation, radiance-factor convention on the fine bins."""
        matrix = np.asarray(fine_matrix, dtype=np.float64)
        size = self.wavelength_nm.size
        if matrix.shape != (size, size):
            raise BrrdfError(f"`fine_matrix` must have shape ({size}, {size}), got {matrix.shape}")
        return np.einsum("ka,ab,kb->k", self.detection, matrix, self.illumination)

    def response(self, grid: BispectralGrid) -> np.ndarray:
        """(K,) nominal signal per unit radiance factor of each pair (module docstring)."""
        self._check(grid)
        overlap = np.sum(self.detection * self.illumination, axis=1)
        band = np.diff(grid.excitation_edges_nm)[grid.excitation_index]
        throughput = (self.detection.sum(axis=1) * self.illumination.sum(axis=1)
                      * self.step_nm / band)
        return np.where(grid.diagonal, overlap, throughput)

    def leak_wavelength_nm(self, grid: BispectralGrid) -> np.ndarray:
        """(K,) where the wavelength-preserving light of each pair leaks through: the centroid
        of the overlap of its two pass bands (the pair's midpoint where they do not overlap)."""
        self._check(grid)
        overlap = self.detection * self.illumination
        total = overlap.sum(axis=1)
        centroid = (overlap @ self.wavelength_nm) / np.where(total > 0, total, 1.0)
        return np.where(total > 0, centroid, grid.pairs.mean(axis=1))


def goniometer_chain(grid: BispectralGrid) -> SpectralChain:
    """The virtual goniometer's nominal chain (`processing.brrdf.optics`) for ``grid``: each
    pair lit by `processing.brrdf.optics.default_source` (the UV LED at its wavelength, else
    the xenon lamp through the light filter)."""
    from processing.brrdf import optics
    detection, illumination = [], []
    for emission, excitation in grid.pairs:
        w_cam, w_light = optics.capture_weights(float(emission), float(excitation),
                                                optics.default_source(float(excitation)))
        detection.append(w_cam)
        illumination.append(w_light)
    return SpectralChain(optics.WAVELENGTHS_NM, np.array(detection), np.array(illumination))


# -- Spectralon normalisation ----------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SpectralCalibration:
    """The spectral scaling s(λ_o, λ_i) of a goniometer and what crosstalk correction needs.

    Attributes
    ----------
    grid
        The pairs.
    scaling
        (K,) s_k: radiance factor per unit captured signal.
    spectralon
        (K,) the scaled Spectralon capture S̃_k = s_k c_k (each row sums to ``reflectance``).
    leak_wavelength_nm
        (K,) where each pair's crosstalk happens (`SpectralChain.leak_wavelength_nm`).
    reflectance
        The target's reflectance.
    """

    grid: BispectralGrid
    scaling: np.ndarray
    spectralon: np.ndarray
    leak_wavelength_nm: np.ndarray
    reflectance: float = SPECTRALON_REFLECTANCE

    def apply(self, captured: Any, *, crosstalk: bool = True) -> np.ndarray:
        """Radiance factors (…, K) of captured signals (…, K): s_k c_k, then
        `correct_crosstalk` unless ``crosstalk`` is False.

        Raises
        ------
        BrrdfError
            The last axis is not K long.
        """
        values = _pairs_last(captured, self.grid, "captured")
        scaled = values * self.scaling
        return correct_crosstalk(scaled, self) if crosstalk else scaled

    def leak_fraction(self) -> np.ndarray:
        """(K,) ℓ_k: the share of a unit reflectance that shows up in each off-diagonal pair
        (0 on the diagonal)."""
        return np.where(self.grid.diagonal, 0.0, self.spectralon / self.reflectance)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (for a session's attributes)."""
        return {"grid": self.grid.to_dict(), "scaling": self.scaling.tolist(),
                "spectralon": self.spectralon.tolist(),
                "leak_wavelength_nm": self.leak_wavelength_nm.tolist(),
                "reflectance": self.reflectance}


def _pairs_last(values: Any, grid: BispectralGrid, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != grid.n_pairs:
        raise BrrdfError(f"`{name}` must have {grid.n_pairs} pair values on its last axis, got "
                         f"shape {array.shape}")
    return array


def row_sums(values: Any, grid: BispectralGrid) -> np.ndarray:
    """(…, n_o) the sum over λ_i of each emission row of (…, K) pair values."""
    array = _pairs_last(values, grid, "values")
    rows = np.zeros((grid.n_pairs, grid.n_emission))
    rows[np.arange(grid.n_pairs), grid.emission_index] = 1.0
    return array @ rows


def _interpolation_matrix(at: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(len(at), len(nodes)) weights of linear interpolation at ``at`` (held beyond the ends),
    so that ``values @ matrix.T`` is ``np.interp(at, nodes, values)`` for every row at once."""
    matrix = np.zeros((at.size, nodes.size))
    if nodes.size == 1:
        matrix[:, 0] = 1.0
        return matrix
    position = np.clip(at, nodes[0], nodes[-1])
    upper = np.clip(np.searchsorted(nodes, position, side="right"), 1, nodes.size - 1)
    fraction = (position - nodes[upper - 1]) / (nodes[upper] - nodes[upper - 1])
    rows = np.arange(at.size)
    matrix[rows, upper - 1] = 1.0 - fraction
    matrix[rows, upper] += fraction
    return matrix


def calibrate_spectralon(captured: Any, grid: BispectralGrid, chain: SpectralChain, *,
                         reflectance: float = SPECTRALON_REFLECTANCE) -> SpectralCalibration:
    """The scaling s(λ_o, λ_i) from a bispectral capture of a Spectralon target.

    Parameters
    ----------
    captured
        (K,) mean signal of the target at each pair (e.g. electrons per second from
        `merge_exposures`, averaged over the target, corrected for its incidence angle).
    grid
        The pairs.
    chain
        The nominal spectral chain of the pairs.
    reflectance
        The target's reflectance; each row of the scaled capture sums to it.

    Returns
    -------
    SpectralCalibration

    Raises
    ------
    BrrdfError
        Values not finite, a pair the chain gives no response (no light or no camera
        transmission), or an emission row whose capture is not positive (dark or missing).
    """
    values = _pairs_last(captured, grid, "captured")
    if values.ndim != 1 or not np.all(np.isfinite(values)):
        raise BrrdfError(f"`captured` must be {grid.n_pairs} finite values, one per pair")
    if not (math.isfinite(reflectance) and 0 < reflectance <= 1.5):
        raise BrrdfError(f"`reflectance` must be within 0 … 1.5, got {reflectance!r}")
    response = chain.response(grid)
    dead = np.nonzero(~(response > 0))[0]
    if dead.size:
        lo, li = grid.pairs[dead[0]]
        raise BrrdfError(f"the spectral chain gives pair (λ_o, λ_i) = ({lo:g}, {li:g}) nm no "
                         "response (no light through or no camera transmission)")
    relative = values / response
    sums = row_sums(relative, grid)
    dark = np.nonzero(~(sums > 0))[0]
    if dark.size:
        raise BrrdfError(f"the Spectralon capture's row λ_o = {grid.emission_nm[dark[0]]:g} nm "
                         "is not positive (dark or missing captures)")
    row_factor = reflectance / sums
    scaling = row_factor[grid.emission_index] / response
    spectralon = scaling * values
    for array in (scaling, spectralon):
        array.setflags(write=False)
    leak = chain.leak_wavelength_nm(grid)
    leak.setflags(write=False)
    return SpectralCalibration(grid, scaling, spectralon, leak, float(reflectance))


def correct_crosstalk(values: Any, calibration: SpectralCalibration) -> np.ndarray:
    """Remove the wavelength-preserving light that leaked into off-diagonal pairs.

    Parameters
    ----------
    values
        (…, K) radiance factors scaled with the calibration (`SpectralCalibration.apply` with
        ``crosstalk=False``).
    calibration
        The Spectralon calibration (its leak fractions and leak wavelengths).

    Returns
    -------
    numpy.ndarray
        (…, K): each off-diagonal pair less its predicted leak ℓ_k ρ(λ_leak,k), the row
        divided by its diagonal share (module docstring). ρ is the sample's reflectance from
        its own diagonal, interpolated at the leak wavelength.
    """
    grid = calibration.grid
    array = _pairs_last(values, grid, "values")
    diagonal = np.nonzero(grid.diagonal)[0]
    if diagonal.size == 0:
        return np.array(array)
    diagonal_nm = grid.pairs[diagonal, 0]
    share = calibration.spectralon[diagonal] / calibration.reflectance
    reflectance = array[..., diagonal] / np.where(share > 0, share, np.nan)
    rho = reflectance @ _interpolation_matrix(calibration.leak_wavelength_nm, diagonal_nm).T
    leaks = np.where(grid.diagonal, 0.0, calibration.leak_fraction() * np.nan_to_num(rho))
    # The row normalisation counted the Spectralon's leaks into its row sum, so every value of
    # the row came out low by the row's diagonal share; undo it for the whole row: the
    # diagonal becomes the reflectance, the off-diagonal cells the fluorescence alone.
    row_share = np.ones(grid.n_emission)
    row_share[grid.emission_index[diagonal]] = np.where(share > 0, share, 1.0)
    return (array - leaks) / row_share[grid.emission_index]


# -- HDR merge -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HdrMerge:
    """The radiance estimate of an exposure series, per pixel.

    Attributes
    ----------
    rate
        Electrons per second (dark current removed); NaN where every exposure saturated.
    sigma
        Its predicted standard deviation (shot, read and quantisation noise).
    saturated
        No exposure below saturation.
    dark
        No exposure above the noise floor (``rate`` is the best estimate, but noise).
    used
        Exposures that contributed.
    """

    rate: np.ndarray
    sigma: np.ndarray
    saturated: np.ndarray
    dark: np.ndarray
    used: np.ndarray


def merge_exposures(frames: Sequence[Any] | np.ndarray, exposures_s: Sequence[float],
                    sensor: SensorModel, *, dark_current_e_per_s: float = 0.0,
                    saturation_fraction: float = 0.95, min_snr: float = 3.0) -> HdrMerge:
    """Merge an exposure series (e.g. 1 ms … 16 s doubling) into one radiance estimate.

    Each exposure j gives electrons e_j = (DN_j − black) / gain. Exposures at or above
    ``saturation_fraction`` of the sensor's range are dropped (so are those the first estimate
    predicts within three standard deviations of it: a clipped noise tail biases the mean);
    so are exposures whose predicted signal-to-noise ratio is below ``min_snr`` when a better
    one exists. The rest are combined with inverse-variance weights
    w_j = t_j² / (r t_j + σ²) (shot noise r t_j, read and quantisation noise σ²), r from a
    first pooled estimate Σ e_j / Σ t_j.

    Parameters
    ----------
    frames
        (n, …) digital numbers of the n exposures (any pixel shape).
    exposures_s
        (n,) exposure times, positive.
    sensor
        The camera's sensor model (gain, black level, bit depth, read noise).
    dark_current_e_per_s
        Dark current to subtract (e⁻/s).
    saturation_fraction
        Share of the range above the black level that counts as saturated.
    min_snr
        Signal-to-noise ratio an exposure needs to count as above the noise.

    Returns
    -------
    HdrMerge

    Raises
    ------
    BrrdfError
        Frames and exposures that disagree, exposures that are not positive, bad options.
    """
    data = np.asarray(frames, dtype=np.float64)
    times = np.asarray(exposures_s, dtype=np.float64)
    if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)) or times.min() <= 0:
        raise BrrdfError(f"`exposures_s` must be positive exposure times, got {exposures_s!r:.80}")
    if data.ndim == 0 or data.shape[0] != times.size:
        raise BrrdfError(f"`frames` must hold {times.size} exposures on its first axis, got "
                         f"shape {data.shape}")
    if not np.all(np.isfinite(data)):
        raise BrrdfError("`frames` must be finite digital numbers")
    if not 0 < saturation_fraction <= 1:
        raise BrrdfError(f"`saturation_fraction` must be within 0 … 1, got {saturation_fraction!r}")
    if not (math.isfinite(min_snr) and min_snr >= 0):
        raise BrrdfError(f"`min_snr` must be ≥ 0, got {min_snr!r}")
    if not (math.isfinite(dark_current_e_per_s) and dark_current_e_per_s >= 0):
        raise BrrdfError(f"`dark_current_e_per_s` must be ≥ 0, got {dark_current_e_per_s!r}")
    gain = sensor.gain_dn_per_e
    black = float(sensor.black_dn)
    limit_dn = black + saturation_fraction * (sensor.max_dn - black)
    limit_e = (limit_dn - black) / gain
    noise_variance = sensor.read_noise_e ** 2 + 1.0 / (12.0 * gain * gain)   # read + rounding
    t = times.reshape((-1,) + (1,) * (data.ndim - 1))
    electrons = (data - black) / gain - dark_current_e_per_s * t
    unsaturated = data < limit_dn
    saturated = ~unsaturated.any(axis=0)

    # First estimate: pooled over the unsaturated exposures (maximum likelihood for shot noise).
    with np.errstate(invalid="ignore", divide="ignore"):
        first = (np.where(unsaturated, electrons, 0.0).sum(axis=0)
                 / np.where(unsaturated, t, 0.0).sum(axis=0))
    first = np.where(saturated, 0.0, first)
    predicted = np.clip(first, 0.0, None) * t
    spread = np.sqrt(predicted + noise_variance)
    # The clipped tail of an exposure near saturation biases it: keep those the estimate says
    # are clear of the limit — but never drop the shortest unsaturated one.
    clear = unsaturated & (predicted + 3.0 * spread < limit_e)
    shortest = unsaturated & (np.cumsum(unsaturated, axis=0) == 1)
    usable = clear | (shortest & ~clear.any(axis=0))
    snr = predicted / spread
    above = usable & (snr >= min_snr)
    dark = ~saturated & ~above.any(axis=0)
    chosen = np.where(above.any(axis=0), above, usable)

    weight = np.where(chosen, t * t / (predicted + noise_variance), 0.0)
    total = weight.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = (weight * np.where(chosen, electrons / t, 0.0)).sum(axis=0) / total
        # Var(e_j / t_j) = (r t_j + σ²) / t_j² = 1 / w_j: the combination's variance is 1 / Σ w.
        sigma = 1.0 / np.sqrt(total)
    rate = np.where(saturated, np.nan, rate)
    sigma = np.where(saturated, np.nan, sigma)
    return HdrMerge(rate, sigma, saturated, dark, chosen.sum(axis=0))
