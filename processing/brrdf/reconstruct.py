"""The bispectral BRRDF of a measurement session (seed §4.4.3, §4.5): ``brrdf reconstruct``.

Per capture the exposure series is merged (HDR); per pixel of the sphere the calibrated values
form, at the key angles, a whole bispectral vector; at the other angles the few measured pairs
are completed by the PCA basis the plan chose them from (x = R⁺(m − f̄), f = f̄ + B x — the
basis recomputed from the same key-angle frames). Crosstalk is corrected on the whole vectors,
every pixel's sample is binned by its (θ_o, θ_i, φ_d) and empty bins are filled by diffusion.

For a simulated session the result is compared with the truth at the angles that were not key
angles (`GroundTruthErrors`): the samples of those angles — reconstructed, and the truth at the
very same angles — are binned apart from the rest, and their bin means compared: the BRRDF
there, as the table holds it. Figures: the relative RMS error over every pair and bin, the same
outside the specular highlight ("diffuse": bins whose half angle θ_h is beyond three Ward
roughnesses), and the PSNR of the highlight and of the rest (peak: the truth's largest value in
the region). The same figures per pixel (noise not averaged by the bins) come along.
"""
from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from processing.brrdf.errors import BrrdfError
from processing.brrdf.geometry import half_difference
from processing.brrdf.measurement import MeasurementSetup
from processing.brrdf.pairs import PairReconstruction
from processing.brrdf.planning import key_pca, pca_samples
from processing.brrdf.table import DEFAULT_BINS, BrrdfTable

#: The highlight, for the error figures: half angle θ_h below this many Ward roughnesses α.
HIGHLIGHT_ALPHAS = 3.0


@dataclass
class Capture:
    """One pair at one angle: its frames (session indices) and exposures."""

    role: str
    beta_deg: float
    pair: int
    frames: list[int] = field(default_factory=list)
    exposures_s: list[float] = field(default_factory=list)


def session_captures(frame_records: list[dict[str, Any]], source: str = "the session"
                     ) -> dict[int, Capture]:
    """The captures of a measurement session by capture id (from the step log's metadata)."""
    captures: dict[int, Capture] = {}
    for record in frame_records:
        meta = record.get("metadata") or {}
        if meta.get("role") not in ("key", "sparse", "spectralon"):
            continue
        try:
            number = int(meta["capture"])
            capture = captures.setdefault(number, Capture(str(meta["role"]),
                                                          float(meta["beta_deg"]),
                                                          int(meta["pair"])))
            capture.frames.append(int(record["frame"]))
            capture.exposures_s.append(float(meta["exposure_s"]))
        except (KeyError, TypeError, ValueError):
            raise BrrdfError(f"{source}: frame {record.get('frame')} is not a BRRDF capture "
                             "(its metadata lacks role, capture, beta_deg, pair or exposure_s)"
                             ) from None
    return captures


@dataclass
class GroundTruthErrors:
    """Errors against the truth at the non-key angles (JSON keys of ``brrdf reconstruct``)."""

    relative_rms_error: float
    relative_rms_error_diffuse: float
    psnr_highlight_db: float | None
    psnr_rest_db: float
    bins: int
    pixels: int
    relative_rms_error_box_bands: float | None = None
    per_pixel: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in self.__dict__.items():
            if key in ("bins", "pixels"):
                out[key] = int(value)
            elif key == "per_pixel":
                out[key] = value
            else:
                out[key] = None if value is None else round(float(value), 6)
        return out


class _ErrorSums:
    def __init__(self) -> None:
        self.sums = defaultdict(float)
        self.peak = defaultdict(float)
        self.count = defaultdict(int)

    def add(self, region: str, estimate: np.ndarray, truth: np.ndarray) -> None:
        if not estimate.size:
            return
        good = np.isfinite(estimate) & np.isfinite(truth)
        self.sums[region + ":err"] += float(np.sum((estimate[good] - truth[good]) ** 2))
        self.sums[region + ":ref"] += float(np.sum(truth[good] ** 2))
        self.count[region] += int(good.sum())
        self.peak[region] = max(self.peak[region], float(np.max(np.abs(truth[good]), initial=0)))

    def relative(self, region: str) -> float:
        ref = self.sums[region + ":ref"]
        return math.sqrt(self.sums[region + ":err"] / ref) if ref > 0 else 0.0

    def psnr(self, region: str) -> float | None:
        if not self.count[region]:
            return None
        mse = self.sums[region + ":err"] / self.count[region]
        return 20.0 * math.log10(self.peak[region] / math.sqrt(mse)) if mse > 0 else math.inf


@dataclass
class Reconstruction:
    table: BrrdfTable
    pairs_measured: list[list[float]]
    captures: int
    frames: int
    key_angles_deg: list[float]
    sparse_angles_deg: list[float]
    ground_truth: GroundTruthErrors | None = None


def reconstruct_session(reader, *, bins=DEFAULT_BINS, material=None,
                        progress: Callable[[float, str], None] | None = None,
                        check: Callable[[], None] = lambda: None) -> Reconstruction:
    """Reconstruct the bispectral BRRDF of a ``brrdf`` measurement session.

    Parameters
    ----------
    reader
        `processing.io.session.SessionReader` of the session.
    bins
        The table's bins (32³; 64³ for specular samples).
    material
        The true material (`processing.brrdf.materials.GonioMaterial`) of a simulated
        session, for the error figures (default: the session's ground truth, if any).
    progress, check
        Progress callback (fraction, text) and a cancel check between captures.

    Raises
    ------
    BrrdfError
        Not a measurement session, no key angles, a key angle without every pair.
    """
    plan = reader.plan
    if plan.get("name") != "brrdf":
        raise BrrdfError(f"{reader.path}: not a BRRDF measurement (plan {plan.get('name')!r})")
    params = plan.get("params") or {}
    setup = MeasurementSetup.from_params(params)
    grid = setup.grid
    captures = session_captures(reader.frame_records, str(reader.path))
    by_role: dict[str, list[Capture]] = defaultdict(list)
    for capture in captures.values():
        by_role[capture.role].append(capture)
    keys = sorted({c.beta_deg for c in by_role["key"]})
    if not keys:
        raise BrrdfError(f"{reader.path}: the session has no key-angle captures (measure the "
                         "key angles first)")
    if material is None and reader.attributes.get("ground_truth"):
        from processing.brrdf.ground_truth import material_from_attributes
        material = material_from_attributes(reader.attributes["ground_truth"])
    table = BrrdfTable(grid, bins, metadata={"session": str(reader.path),
                                             "plan": {k: v for k, v in params.items()
                                                      if k not in ("calibration",)}})
    total = len(captures)
    done = [0]

    def rates_of(capture: Capture) -> np.ndarray:
        check()
        frames = [reader.read_frame(i) for i in capture.frames]
        done[0] += 1
        if progress is not None and done[0] % 25 == 0:
            progress(done[0] / total, f"capture {done[0]} of {total}")
        return setup.merge(frames, capture.exposures_s, setup.geometry.usable(capture.beta_deg))

    key_scaled: dict[float, np.ndarray] = {}
    for beta in keys:
        pixels = int(setup.geometry.usable(beta).sum())
        rates = np.full((pixels, grid.n_pairs), np.nan)
        for capture in (c for c in by_role["key"] if c.beta_deg == beta):
            rates[:, capture.pair] = rates_of(capture)
        missing = np.flatnonzero(~np.isfinite(rates).any(axis=0))
        if len(missing) and (by_role["sparse"] or plan.get("pca")):
            raise BrrdfError(f"{reader.path}: key angle {beta:g}° lacks "
                             f"{len(missing)} of its {grid.n_pairs} pairs (first "
                             f"{grid.pairs[missing[0]].tolist()} nm)")
        scaled = setup.scaled(rates, range(grid.n_pairs), beta)
        key_scaled[beta] = scaled
        table.accumulate(_samples(setup, beta), setup.corrected(scaled))
    sparse_angles = sorted({c.beta_deg for c in by_role["sparse"]})
    errors = _ErrorSums()
    estimated = BrrdfTable(grid, bins)           # the non-key angles' samples, apart
    truths = BrrdfTable(grid, bins)
    measured_pairs: list[int] = list(range(grid.n_pairs))
    if sparse_angles:
        decision = plan.get("pca")
        if not isinstance(decision, dict) or "pairs" not in decision:
            raise BrrdfError(f"{reader.path}: sparse captures but no PCA decision in the plan "
                             "record (an interrupted session: resume it first)")
        measured_pairs = [int(k) for k in decision["pairs"]]
        samples, highlight = pca_samples(setup, key_scaled, keys,
                                         float(params.get("mask_highlight_deg", 0.0)))
        pca = key_pca(samples, highlight, bool(params.get("saturate", False)))
        completion = PairReconstruction(pca.truncated(int(decision["components"])),
                                        tuple(measured_pairs))
        for beta in sparse_angles:
            pixels = int(setup.geometry.usable(beta).sum())
            rates = np.full((pixels, len(measured_pairs)), np.nan)
            for capture in (c for c in by_role["sparse"] if c.beta_deg == beta):
                rates[:, measured_pairs.index(capture.pair)] = rates_of(capture)
            scaled = setup.scaled(rates, measured_pairs, beta)
            full = setup.corrected(completion.reconstruct(scaled))
            table.accumulate(_samples(setup, beta), full)
            if material is not None:
                _compare(errors, setup, beta, full, material, estimated, truths)
    truth = None
    if material is not None and sparse_angles:
        truth = _bin_errors(estimated, truths, material)
        truth.pixels = errors.count["all"] // grid.n_pairs
        truth.relative_rms_error_box_bands = errors.relative("box")
        truth.per_pixel = {"relative_rms_error": round(errors.relative("all"), 6),
                           "relative_rms_error_diffuse": round(errors.relative("rest"), 6),
                           "psnr_highlight_db": _rounded(errors.psnr("highlight")),
                           "psnr_rest_db": _rounded(errors.psnr("rest"))}
    if progress is not None:
        progress(1.0, "filling empty bins")
    finished = table.finish(fill="diffusion")
    return Reconstruction(finished, [[float(v) for v in grid.pairs[k]] for k in measured_pairs],
                          len(captures), sum(len(c.frames) for c in captures.values()),
                          keys, sparse_angles, truth)


def _samples(setup: MeasurementSetup, beta: float):
    mask = setup.geometry.usable(beta)
    angles = setup.geometry.angles(beta)
    return angles.theta_o[mask], angles.theta_i[mask], angles.phi_d[mask]


def _rounded(value: float | None) -> float | None:
    return None if value is None else round(float(value), 6)


def _bin_errors(estimated: BrrdfTable, truths: BrrdfTable, material) -> GroundTruthErrors:
    """The errors of the non-key angles' bin means against the truth's bin means."""
    filled = estimated.counts > 0
    estimate, truth = estimated.means()[filled], truths.means()[filled]
    theta_o, theta_i, phi_d = np.meshgrid(*estimated.bin_centres(), indexing="ij")
    theta_h, _, _ = half_difference(theta_o[filled], theta_i[filled], phi_d[filled])
    highlight = theta_h < HIGHLIGHT_ALPHAS * float(material.angular.roughness)
    sums = _ErrorSums()
    sums.add("all", estimate, truth)
    sums.add("highlight", estimate[highlight], truth[highlight])
    sums.add("rest", estimate[~highlight], truth[~highlight])
    return GroundTruthErrors(sums.relative("all"), sums.relative("rest"), sums.psnr("highlight"),
                             sums.psnr("rest"), int(filled.sum()), 0)


def _compare(errors: _ErrorSums, setup: MeasurementSetup, beta: float, estimate: np.ndarray,
             material, estimated: BrrdfTable, truths: BrrdfTable) -> None:
    from processing.brrdf.ground_truth import true_values

    theta_o, theta_i, phi_d = _samples(setup, beta)
    truth = true_values(material, setup.grid, theta_o, theta_i, phi_d)
    box = true_values(material, setup.grid, theta_o, theta_i, phi_d, bands="box")
    theta_h, _, _ = half_difference(theta_o, theta_i, phi_d)
    alpha = float(material.angular.roughness)
    highlight = theta_h < HIGHLIGHT_ALPHAS * alpha
    angles = (theta_o, theta_i, phi_d)
    good = np.isfinite(estimate).all(axis=1)
    estimated.accumulate(tuple(a[good] for a in angles), estimate[good])
    truths.accumulate(tuple(a[good] for a in angles), truth[good])
    errors.add("all", estimate, truth)
    errors.add("box", estimate, box)
    errors.add("highlight", estimate[highlight], truth[highlight])
    errors.add("rest", estimate[~highlight], truth[~highlight])
