"""The bispectral BRRDF measurements of seed §4.4–4.5 as adaptive plans.

``brrdf_spectralon`` captures a Spectralon sphere at every wavelength pair and decides the
spectral calibration s(λ_o, λ_i) from it (`processing.brrdf.calibration`). ``brrdf`` measures a
sample: every pair at the key turntable angles, then — decided from those captures — the PCA
basis and the few pairs worth measuring (`processing.brrdf.pca`, `pairs`), and only those at
the other angles (``mode="pca"``); or every pair everywhere (``mode="full"``).

Each capture (one pair at one angle) is an exposure series decided frame by frame from what
the camera saw (`processing.brrdf.measurement.next_exposure`): shorter while the sphere's
pixels saturate, longer while the dim ones are noisy — at the sparse angles starting from the
exposure the key angles predict, so most captures need one or two frames instead of the
seed's fifteen (1 ms … 16 s). Every decision comes from stored frames, so a resumed plan
re-measures nothing and chooses the same pairs. A dry run has no frames: it plans the
exposures from the calibration's nominal response and says that the counts are estimates.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from devices.plans.library import PlanError, register_plan
from devices.plans.steps import (Capture, CaptureResult, Checkpoint, Decision, MoveTurntable,
                                 Plan, PlanAborted, SetExposure, SetFilter, SetLight)

MODES = ("pca", "full")
DEFAULT_ANGLES_DEG = [float(a) for a in range(0, 151, 5)]
DEFAULT_KEY_ANGLES_DEG = [0.0, 70.0, 150.0]


def _number_list(name: str, value: Any) -> list[float]:
    if not isinstance(value, (list, tuple)) or not value or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in value):
        raise PlanError(f"parameter {name!r} must be a non-empty list of angles in degrees, "
                        f"got {value!r}")
    return [float(v) for v in value]


def _setup(params: dict[str, Any]):
    from processing.brrdf.errors import BrrdfError
    from processing.brrdf.measurement import MeasurementSetup

    try:
        return MeasurementSetup.from_params(params)
    except BrrdfError as exc:
        raise PlanError(str(exc)) from None


def _capture_order(grid) -> list[int]:
    """Pairs by excitation, then emission: the light source changes least often."""
    return sorted(range(grid.n_pairs), key=lambda k: (grid.pairs[k, 1], grid.pairs[k, 0]))


def _dry_series(setup, pair: int, rate_max: float, rate_min: float) -> list[float]:
    from processing.brrdf.timing import planned_exposures

    return planned_exposures(rate_min, rate_max, full_well=setup.sensor.full_well_e,
                             noise_floor=setup.sensor.read_noise_e)


def capture_pair(setup, pair: int, beta_deg: float, role: str, capture_id: int,
                 source_state: dict[str, Any], *, rate_max: float | None,
                 rate_min: float | None, policy) -> Plan:
    """One capture: source and filters for ``pair``, then its exposure series; returns the
    merged electrons per second of the sphere's usable pixels (None in a dry run)."""
    from processing.brrdf import optics
    from processing.brrdf.measurement import first_exposure, next_exposure

    grid = setup.grid
    emission, excitation = (float(v) for v in grid.pairs[pair])
    source = optics.default_source(excitation)
    if source_state.get("source") != source:
        yield SetLight(source)
        source_state["source"] = source
    if source in optics.FILTERED_SOURCES and source_state.get("light_nm") != excitation:
        yield SetFilter("light_filter", excitation)
        source_state["light_nm"] = excitation
    if source_state.get("camera_nm") != emission:
        yield SetFilter("camera_filter", emission)
        source_state["camera_nm"] = emission
    metadata = {"role": role, "beta_deg": beta_deg, "pair": pair, "capture": capture_id,
                "emission_nm": emission, "excitation_nm": excitation}
    frames: list[np.ndarray] = []
    exposures: list[float] = []
    exposure: float | None = first_exposure(rate_max, setup.sensor.full_well_e)
    dry_series = None
    while exposure is not None:
        yield SetExposure(exposure)
        result: CaptureResult = yield Capture(label=f"{role} β {beta_deg:g}° "
                                                    f"({emission:g}, {excitation:g}) nm "
                                                    f"{exposure:g} s", metadata=metadata)
        exposures.append(exposure)
        if result.dry:
            if dry_series is None:
                dry_series = _dry_series(setup, pair, rate_max or 1.0, rate_min or 0.0)
            remaining = [t for t in dry_series if t not in exposures]
            exposure = remaining[0] if remaining else None
            continue
        frames.append(np.asarray(result.image))
        exposure = next_exposure(frames, exposures, pair, beta_deg, setup, policy)
        if exposure is not None and exposure in exposures:
            exposure = None                   # the ladder's end: nothing new to learn
    if len(frames) != len(exposures):
        return None         # a dry run, or one continuing a replayed series: no merge
    mask = setup.geometry.usable(beta_deg)
    return setup.merge(frames, exposures, mask)


def _nominal_rates(setup, pair: int) -> tuple[float, float]:
    """A dry run's model of a capture: head-on radiance factors 1.5 (a highlight) to 0.02."""
    unit = setup.rate_per_unit(pair)
    return 1.5 * unit, 0.02 * unit


@register_plan("brrdf_spectralon")
def brrdf_spectralon(*, grid: dict | None = None, beta_deg: float = 30.0,
                     geometry: dict | None = None, sensor: dict | None = None,
                     dark_current_e_per_s: float = 0.0, chain: str = "virtual-goniometer",
                     calibration: dict | None = None) -> Plan:
    """The spectral calibration (seed §4.4.2): a Spectralon sample at ``beta_deg`` captured at
    every pair; decides ``spectral_calibration`` (`SpectralCalibration.to_dict`).

    ``calibration`` (optional) only steers the exposures (an earlier calibration of the bench);
    without it every series starts in the middle of the ladder.
    """
    from processing.brrdf.calibration import calibrate_spectralon, goniometer_chain
    from processing.brrdf.errors import BrrdfError
    from processing.brrdf.grid import BispectralGrid, default_grid
    from processing.brrdf.measurement import ExposurePolicy

    if chain != "virtual-goniometer":
        raise PlanError(f"parameter 'chain' must be 'virtual-goniometer' (the bench's nominal "
                        f"filter, source and camera curves), got {chain!r}")
    try:
        the_grid = BispectralGrid.from_dict(grid) if grid else default_grid()
    except BrrdfError as exc:
        raise PlanError(str(exc)) from None
    nominal = goniometer_chain(the_grid)
    setup = _setup({"grid": the_grid.to_dict(), "calibration": calibration,
                    "geometry": geometry or {}, "sensor": sensor or {},
                    "dark_current_e_per_s": dark_current_e_per_s})
    policy = ExposurePolicy(precision=0.0)          # the leaks must be measured well too
    yield MoveTurntable(math.radians(beta_deg))
    state: dict[str, Any] = {}
    values = np.full(the_grid.n_pairs, np.nan)
    mask = setup.geometry.usable(beta_deg)
    cos_i = np.cos(setup.geometry.angles(beta_deg).theta_i[mask])
    dry = False
    for capture_id, pair in enumerate(_capture_order(the_grid)):
        steer = (setup.rate_per_unit(pair), None) if calibration is not None else (None, None)
        rates = yield from capture_pair(setup, pair, beta_deg, "spectralon", capture_id, state,
                                        rate_max=steer[0], rate_min=steer[1], policy=policy)
        if rates is None:
            dry = True
            continue
        usable = rates / cos_i
        if not np.isfinite(usable).any():       # every pixel saturated at every exposure
            emission, excitation = (float(v) for v in the_grid.pairs[pair])
            raise PlanAborted(f"spectral calibration: the Spectralon saturates at "
                              f"({emission:g}, {excitation:g}) nm even at the shortest "
                              "exposure: dim the light source or stop down the lens")
        values[pair] = float(np.nanmean(usable))
        if pair % 17 == 16:
            yield Checkpoint(f"spectralon pair {pair}")
    yield SetLight(None)
    if dry:
        yield Decision("spectral_calibration", {"pairs": the_grid.n_pairs}, estimated=True)
        return
    try:
        result = calibrate_spectralon(values, the_grid, nominal)
    except BrrdfError as exc:
        raise PlanAborted(f"spectral calibration: {exc}") from None
    yield Decision("spectral_calibration", result.to_dict())


@register_plan("brrdf")
def brrdf_measurement(*, calibration: dict, geometry: dict | None = None,
                      sensor: dict | None = None, dark_current_e_per_s: float = 0.0,
                      grid: dict | None = None, mode: str = "pca",
                      angles_deg: list[float] | None = None,
                      key_angles_deg: list[float] | None = None, pairs: int | None = 5,
                      target_error: float | None = None, method: str = "greedy",
                      saturate: bool = False, mask_highlight_deg: float = 0.0,
                      oversample: int = 0, precision: float = 0.0005) -> Plan:
    """A bispectral BRRDF measurement (seed §4.4.3, §4.5); see the module docstring.

    Parameters
    ----------
    calibration
        The spectral calibration (``brrdf_spectralon``'s decision).
    geometry, sensor, dark_current_e_per_s
        The sphere in the image and the camera (`processing.brrdf.measurement`).
    mode
        ``pca``: key angles, PCA, then the chosen pairs elsewhere; ``full``: every pair at
        every angle.
    angles_deg, key_angles_deg
        All turntable angles (default 0° … 150° in 5° steps) and the key ones (0°, 70°, 150°).
    pairs, target_error
        How many pairs to measure at the other angles, or the error of reconstructing the key
        angles' samples the chosen count must reach (then ``pairs`` is ignored).
    method
        ``greedy`` (min cond(R), the seed) or ``qr`` (Q-DEIM).
    saturate
        Saturate the values before the PCA (seed Fig. 4.10).
    mask_highlight_deg
        Leave pixels with a half angle θ_h below this out of the PCA (Fig. 4.9; 0: none).
    oversample
        Pairs beyond the number of PCA components.
    precision
        Noise of a radiance factor at which an exposure series stops lengthening.
    """
    from processing.brrdf.measurement import ExposurePolicy
    from processing.brrdf.pairs import METHODS

    if mode not in MODES:
        raise PlanError(f"parameter 'mode' must be one of {', '.join(MODES)}, got {mode!r}")
    if method not in METHODS:
        raise PlanError(f"parameter 'method' must be one of {', '.join(METHODS)}, got "
                        f"{method!r}")
    angles = _number_list("angles_deg", angles_deg or DEFAULT_ANGLES_DEG)
    keys = _number_list("key_angles_deg", key_angles_deg or DEFAULT_KEY_ANGLES_DEG)
    missing = [k for k in keys if not any(abs(k - a) < 1e-9 for a in angles)]
    if missing:
        raise PlanError(f"key angle(s) {', '.join(f'{m:g}°' for m in missing)} are not among "
                        "the angles")
    for name, value in (("oversample", oversample),):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise PlanError(f"parameter {name!r} must be an integer ≥ 0, got {value!r}")
    if target_error is None:
        if isinstance(pairs, bool) or not isinstance(pairs, int) or pairs < 1:
            raise PlanError(f"parameter 'pairs' must be a positive integer, got {pairs!r}")
    elif not (isinstance(target_error, (int, float)) and 0 < target_error < 1):
        raise PlanError(f"parameter 'target_error' must be within 0 … 1, got {target_error!r}")
    setup = _setup({"grid": grid, "calibration": calibration, "geometry": geometry or {},
                    "sensor": sensor or {}, "dark_current_e_per_s": dark_current_e_per_s})
    k_pairs = setup.grid.n_pairs
    if target_error is None and pairs > k_pairs:
        raise PlanError(f"parameter 'pairs' ({pairs}) asks more pairs than the grid has "
                        f"({k_pairs})")
    policy = ExposurePolicy(precision=float(precision))
    order = _capture_order(setup.grid)
    state: dict[str, Any] = {}
    capture_id = 0
    key_scaled: dict[float, np.ndarray] = {}
    key_rates: dict[float, np.ndarray] = {}
    dry = False
    # 1. every pair at the key angles (mode full: at every angle)
    full_angles = angles if mode == "full" else keys
    for beta in full_angles:
        yield MoveTurntable(math.radians(beta))
        rates = np.full((int(setup.geometry.usable(beta).sum()), k_pairs), np.nan, np.float32)
        for pair in order:
            rate_max, rate_min = _nominal_rates(setup, pair)
            merged = yield from capture_pair(setup, pair, beta, "key", capture_id, state,
                                             rate_max=rate_max, rate_min=rate_min,
                                             policy=policy)
            capture_id += 1
            if merged is None:
                dry = True
            else:
                rates[:, pair] = merged
        yield Checkpoint(f"angle {beta:g}° done")
        if not dry and beta in keys:
            key_rates[beta] = rates
            key_scaled[beta] = setup.scaled(rates, range(k_pairs), beta).astype(np.float32)
    if mode == "full":
        yield SetLight(None)
        return
    # 2. the PCA and the pairs, decided from the key angles
    if dry:
        count = pairs if target_error is None else 5
        chosen = [int(k) for k in np.flatnonzero(setup.grid.diagonal)[:count]]
        yield Decision("pca", {"pairs": chosen, "components": max(1, count - oversample)},
                       estimated=True)
    else:
        from processing.brrdf.errors import BrrdfError
        from processing.brrdf.planning import decide_pairs
        try:
            decision = decide_pairs(setup, key_scaled, keys, pairs=pairs,
                                    target_error=target_error, method=method,
                                    saturate=saturate, mask_highlight_deg=mask_highlight_deg,
                                    oversample=oversample)
        except BrrdfError as exc:
            raise PlanAborted(f"pair choice: {exc}") from None
        yield Decision("pca", decision)
        chosen = decision["pairs"]
    # 3. the chosen pairs at the other angles, exposures predicted from the key angles
    predicted = {}
    for pair in chosen:
        if dry:
            predicted[pair] = _nominal_rates(setup, pair)
        else:
            samples = np.concatenate([r[:, pair] for r in key_rates.values()])
            samples = samples[np.isfinite(samples)]
            predicted[pair] = ((float(np.percentile(samples, 99.9)) * 1.5,
                                float(np.percentile(samples, 10)))
                               if samples.size else _nominal_rates(setup, pair))
    for beta in angles:
        if any(abs(beta - k) < 1e-9 for k in keys):
            continue
        yield MoveTurntable(math.radians(beta))
        for pair in sorted(chosen, key=lambda k: (setup.grid.pairs[k, 1], setup.grid.pairs[k, 0])):
            rate_max, rate_min = predicted[pair]
            yield from capture_pair(setup, pair, beta, "sparse", capture_id, state,
                                    rate_max=rate_max, rate_min=rate_min, policy=policy)
            capture_id += 1
        yield Checkpoint(f"angle {beta:g}° done")
    yield SetLight(None)
