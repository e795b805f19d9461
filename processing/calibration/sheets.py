"""Laser sheets: sheet/target curves in images, and the sheet model z = f(x, y, t) (Eq. 3.3–3.4).

`detect_sheet_curve` finds the bright intersection curve of a laser sheet with the target,
row by row, with sub-pixel (Gaussian three-point) peaks. `fit_sheet_model` fits

    z = f(x, y, t) = Σ_i a_i(t) · x^ix_i · y^iy_i,   a_i(t) = Σ_k b_ik t^(T−k)

by linear least squares; the thesis model (Eq. 3.4) has the six terms y²x, y², yx, y, x, 1
and T = 2 (18 coefficients b). `select_sheet_model` compares richer models (higher order in
t, full cubic in x, y) on held-out sheets and keeps one only when it predicts them better.
The planar baseline (a plane per sheet, linear in t) is the model ``plane`` with T = 1.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from processing.calibration.errors import CalibrationError
from processing.calibration.rays import sample_bilinear

log = logging.getLogger(__name__)

#: Spatial term sets (ix, iy): every one keeps ix + iy ≤ 3, so a ray gives a cubic in s.
SPATIAL_TERMS: dict[str, tuple[tuple[int, int], ...]] = {
    "eq3.4": ((1, 2), (0, 2), (1, 1), (0, 1), (1, 0), (0, 0)),
    "cubic": tuple((ix, iy) for iy in range(3, -1, -1) for ix in range(3, -1, -1)
                   if ix + iy <= 3),
    "plane": ((1, 0), (0, 1), (0, 0)),
}

#: Models tried by `select_sheet_model`, the thesis model first: (spatial terms, t degree).
CANDIDATE_MODELS: tuple[tuple[str, int], ...] = (
    ("eq3.4", 2), ("eq3.4", 3), ("eq3.4", 4), ("cubic", 2), ("cubic", 3))


@dataclass(frozen=True)
class SheetModel:
    """A fitted sheet model.

    Attributes
    ----------
    exponents
        ``(n_terms, 2)`` int: (ix, iy) of each spatial term.
    coefficients
        ``(n_terms, T + 1)`` mm-based b: column k multiplies t^(T − k) (Eq. 3.4's b_i0, b_i1, b_i2
        for T = 2).
    name
        ``"<terms>-t<T>"`` (``eq3.4-t2`` is the thesis model).
    residual_rms_mm
        RMS of z − f over the fitted points.
    per_sheet_rms_mm
        Sheet index t → RMS residual of its points.
    """

    exponents: np.ndarray
    coefficients: np.ndarray
    name: str
    residual_rms_mm: float = float("nan")
    per_sheet_rms_mm: dict[float, float] = field(default_factory=dict)

    @property
    def t_degree(self) -> int:
        return self.coefficients.shape[1] - 1

    @property
    def ray_degree(self) -> int:
        """Degree in s of f(p + s d) − z along a ray."""
        return max(1, int(self.exponents.sum(axis=1).max()))

    def term_coefficients(self, t: np.ndarray) -> np.ndarray:
        """a_i(t), ``(n_terms, *t.shape)``."""
        t = np.asarray(t, dtype=np.float64)
        result = np.zeros((len(self.exponents), *t.shape))
        for column in self.coefficients.T:      # Horner in t
            result = result * t + column.reshape(-1, *([1] * t.ndim))
        return result

    def evaluate(self, x, y, t) -> np.ndarray:
        """z = f(x, y, t)."""
        x, y, t = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (x, y, t)))
        a = self.term_coefficients(t)
        return sum(a[i] * x ** ix * y ** iy for i, (ix, iy) in enumerate(self.exponents))


def _sheet_design(x, y, t, exponents, t_degree) -> np.ndarray:
    spatial = np.stack([x ** ix * y ** iy for ix, iy in exponents], axis=1)
    powers = np.stack([t ** (t_degree - k) for k in range(t_degree + 1)], axis=1)
    return (spatial[:, :, None] * powers[:, None, :]).reshape(len(x), -1)


def _check_points(points: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(points, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).ravel()
    if points.ndim != 2 or points.shape[1] != 3:
        raise CalibrationError(f"points must be (N, 3) x, y, z, not shape {points.shape}")
    if len(t) != len(points):
        raise CalibrationError(f"t has {len(t)} values for {len(points)} points")
    keep = np.isfinite(points).all(axis=1) & np.isfinite(t)
    return points[keep], t[keep]


def fit_sheet_model(points: np.ndarray, t: np.ndarray, *, terms: str = "eq3.4",
                    t_degree: int = 2) -> SheetModel:
    """Least-squares fit of z = f(x, y, t) to sheet points (Eq. 3.4).

    Parameters
    ----------
    points
        World points ``(N, 3)`` mm on the sheets (non-finite rows are ignored).
    t
        Sheet index of each point ``(N,)``.
    terms
        Spatial term set: ``eq3.4`` (thesis), ``cubic`` (every x^i y^j, i + j ≤ 3), ``plane``.
    t_degree
        Polynomial degree of each a_i in t (2 in the thesis; 1 for the planar baseline).

    Raises
    ------
    CalibrationError
        Unknown terms, too few points or sheets for the model.
    """
    if terms not in SPATIAL_TERMS:
        raise CalibrationError(f"terms must be one of {', '.join(SPATIAL_TERMS)}, not {terms!r}")
    if not isinstance(t_degree, int) or not 0 <= t_degree <= 6:
        raise CalibrationError(f"t_degree must be an integer 0…6, not {t_degree!r}")
    points, t = _check_points(points, t)
    exponents = np.array(SPATIAL_TERMS[terms], dtype=np.int64)
    sheets = np.unique(t)
    unknowns = len(exponents) * (t_degree + 1)
    if len(sheets) < t_degree + 1:
        raise CalibrationError(f"{len(sheets)} sheet(s) with points; a model of degree "
                               f"{t_degree} in t needs ≥ {t_degree + 1}")
    if len(points) < 2 * unknowns:
        raise CalibrationError(f"{len(points)} sheet points for {unknowns} coefficients; need "
                               f"≥ {2 * unknowns}")
    x, y, z = points.T
    design = _sheet_design(x, y, t, exponents, t_degree)
    # Equilibrated columns (y²x reaches 1e5 mm³) keep the solve well conditioned.
    scale = np.linalg.norm(design, axis=0)
    scale[scale == 0] = 1.0
    solution, *_ = np.linalg.lstsq(design / scale, z, rcond=None)
    coefficients = (solution / scale).reshape(len(exponents), t_degree + 1)
    residual = z - design @ (solution / scale)
    per_sheet = {float(s): float(np.sqrt(np.mean(residual[t == s] ** 2))) for s in sheets}
    return SheetModel(exponents, coefficients, f"{terms}-t{t_degree}",
                      float(np.sqrt(np.mean(residual ** 2))), per_sheet)


def fit_sheet_planes(points: np.ndarray, t: np.ndarray) -> SheetModel:
    """Baseline: a plane z = c0 + c1 x + c2 y per sheet, each c linear in t."""
    return fit_sheet_model(points, t, terms="plane", t_degree=1)


def select_sheet_model(points: np.ndarray, t: np.ndarray, *,
                       candidates: Sequence[tuple[str, int]] = CANDIDATE_MODELS,
                       min_gain: float = 0.1, max_x_degree: int | None = None
                       ) -> tuple[SheetModel, dict[str, Any]]:
    """Choose the sheet model by leave-one-sheet-out prediction error.

    Each candidate is fitted without one sheet and predicts that sheet's points, for every
    sheet in turn (held-out RMS). The thesis model (the first candidate) is kept unless
    another lowers the held-out RMS by more than ``min_gain`` (a fraction).

    ``max_x_degree`` excludes models of higher degree in x: sheet points that lie on only
    k target planes determine a sheet's depth profile to degree k − 1 (with the target at
    0° and 180° the points of a sheet lie on two curves, and a model with x² or x³ can pass
    through both while bending anywhere between them — held-out sheets, on the same two
    planes, cannot reveal it). Excluded models are listed with the reason.

    Returns
    -------
    (SheetModel, dict)
        The chosen model fitted on all sheets, and a report: ``chosen``, ``reason`` and per
        candidate ``model``, ``fit_rms_mm``, ``heldout_rms_mm`` (None if it cannot be fitted).
    """
    points, t = _check_points(points, t)
    if not 0 <= min_gain < 1:
        raise CalibrationError(f"min_gain must be in [0, 1), not {min_gain!r}")
    sheets = np.unique(t)
    rows = []
    for terms, degree in candidates:
        name = f"{terms}-t{degree}"
        x_degree = max(ix for ix, _ in SPATIAL_TERMS[terms]) if terms in SPATIAL_TERMS else 0
        if max_x_degree is not None and x_degree > max_x_degree and rows:
            rows.append({"model": name, "fit_rms_mm": None, "heldout_rms_mm": None,
                         "error": f"degree {x_degree} in x is not determined by points on "
                                  f"{max_x_degree + 1} target plane(s)", "_model": None})
            continue
        try:
            full = fit_sheet_model(points, t, terms=terms, t_degree=degree)
            errors = []
            for sheet in sheets:
                held = t == sheet
                model = fit_sheet_model(points[~held], t[~held], terms=terms, t_degree=degree)
                errors.append(points[held, 2] - model.evaluate(*points[held, :2].T, t[held]))
            heldout = float(np.sqrt(np.mean(np.concatenate(errors) ** 2)))
            rows.append({"model": name, "fit_rms_mm": full.residual_rms_mm,
                         "heldout_rms_mm": heldout, "_model": full})
        except CalibrationError as exc:
            rows.append({"model": name, "fit_rms_mm": None, "heldout_rms_mm": None,
                         "error": str(exc), "_model": None})
    baseline = rows[0]
    if baseline["_model"] is None:
        raise CalibrationError(f"the sheet model {baseline['model']} cannot be fitted: "
                               f"{baseline['error']}")
    usable = [r for r in rows if r["heldout_rms_mm"] is not None]
    best = min(usable, key=lambda r: r["heldout_rms_mm"])
    if best is not baseline and best["heldout_rms_mm"] < (1 - min_gain) * baseline["heldout_rms_mm"]:
        chosen = best
        reason = (f"{best['model']} predicts held-out sheets with RMS "
                  f"{best['heldout_rms_mm']:.4f} mm against {baseline['heldout_rms_mm']:.4f} mm "
                  f"for {baseline['model']} (Eq. 3.4)")
    else:
        chosen = baseline
        reason = (f"{baseline['model']} (Eq. 3.4): held-out RMS "
                  f"{baseline['heldout_rms_mm']:.4f} mm; no other model lowers it by more than "
                  f"{100 * min_gain:.0f} %")
    report = {"chosen": chosen["model"], "reason": reason, "sheets": len(sheets),
              "candidates": [{k: v for k, v in r.items() if k != "_model"} for r in rows]}
    log.info("sheet model: %s", reason)
    return chosen["_model"], report


def _grey_image(image: np.ndarray) -> np.ndarray:
    """``image`` as float32, or `CalibrationError` unless it is 2-D."""
    values = np.asarray(image, dtype=np.float32)
    if values.ndim != 2:
        raise CalibrationError(f"image must be 2-D, not shape {values.shape}")
    return values


def _minus_background(values: np.ndarray, background: np.ndarray) -> np.ndarray:
    """``values`` − ``background`` (float32): a laser-off frame of the same view subtracted."""
    background = np.asarray(background, dtype=np.float32)
    if background.shape != values.shape:
        raise CalibrationError(f"background shape {background.shape} differs from the "
                               f"image's {values.shape}")
    return values - background


def detect_sheet_curve(image: np.ndarray, *, background: np.ndarray | None = None,
                       line_width_px: float = 3.0, min_snr: float = 8.0,
                       max_deviation_px: float = 3.0) -> np.ndarray:
    """Sub-pixel points ``(N, 2)`` (u, v) of a bright, roughly vertical laser curve.

    Parameters
    ----------
    image
        Grey frame with the sheet on the target.
    background
        The same view without the laser (removes the target pattern exactly). Without it a
        row-wise white top-hat (wider than the line) removes the pattern and the lit plate.
    line_width_px
        Approximate full width of the line.
    min_snr
        A row's peak must exceed ``min_snr`` × its robust noise (MAD) and half of the
        median peak of the curve.
    max_deviation_px
        Points farther than this from a smooth curve u(v) through the others are dropped
        (specks, dot edges).

    Raises
    ------
    CalibrationError
        When fewer than 10 rows show the line (sheet not visible).
    """
    values = _grey_image(image)
    if not line_width_px > 0:
        raise CalibrationError(f"line_width_px must be > 0, not {line_width_px!r}")
    if background is not None:
        signal = _minus_background(values, background)
    else:
        width = int(2 * np.ceil(2 * line_width_px) + 1)
        signal = values - cv2.morphologyEx(values, cv2.MORPH_OPEN, np.ones((1, width), np.uint8))
    signal = cv2.GaussianBlur(signal, (0, 0), sigmaX=max(line_width_px / 4, 0.5), sigmaY=0.5)
    rows = np.arange(signal.shape[0])
    peak_u = np.argmax(signal, axis=1)
    peak = signal[rows, peak_u]
    median = np.median(signal, axis=1)
    noise = 1.4826 * np.median(np.abs(signal - median[:, None]), axis=1) + 1e-6
    strong = (peak - median > min_snr * noise) & (peak_u > 0) & (peak_u < signal.shape[1] - 1)
    if strong.sum() >= 10:
        strong &= peak > 0.5 * np.median(peak[strong])
    if strong.sum() < 10:
        raise CalibrationError(f"laser line not visible: {int(strong.sum())} image rows show a "
                               "peak above the noise (need ≥ 10); is the laser on the target?")
    v = rows[strong]
    u0 = peak_u[strong]
    left, centre, right = (signal[v, u0 - 1], signal[v, u0], signal[v, u0 + 1])
    positive = (left > 0) & (centre > 0) & (right > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ll, lc, lr = (np.log(np.where(positive, a, 1.0)) for a in (left, centre, right))
        gauss = 0.5 * (ll - lr) / (ll - 2 * lc + lr)
        parab = 0.5 * (left - right) / (left - 2 * centre + right)
    offset = np.where(positive, gauss, parab)
    offset = np.where(np.isfinite(offset), np.clip(offset, -0.5, 0.5), 0.0)
    u = u0 + offset
    keep = np.ones(len(v), bool)
    for _ in range(5):   # smooth u(v) through the points, outliers out
        degree = min(4, max(1, keep.sum() // 10))
        coefficients = np.polyfit(v[keep], u[keep], degree)
        deviation = np.abs(u - np.polyval(coefficients, v))
        new_keep = deviation <= max_deviation_px
        if (new_keep == keep).all():
            break
        keep = new_keep
    if keep.sum() < 10:
        raise CalibrationError("laser line not visible: no smooth curve through the bright "
                               "points")
    return np.column_stack([u[keep], v[keep]]).astype(np.float64)


def map_curve_to_world(curve_px: np.ndarray, target_map: np.ndarray) -> np.ndarray:
    """World points ``(N, 3)`` of curve pixels through T_α (bilinear; NaN outside the map)."""
    curve_px = np.asarray(curve_px, dtype=np.float64).reshape(-1, 2)
    return sample_bilinear(target_map, curve_px[:, 0], curve_px[:, 1])


SHEET_EDGES = ("falling", "rising")


def detect_sheet_edge(image: np.ndarray, region: np.ndarray, *, edge: str = "falling",
                      background: np.ndarray | None = None, min_snr: float = 8.0,
                      min_rows: int = 10, max_deviation_px: float = 1.5) -> np.ndarray:
    """Sub-pixel points ``(N, 2)`` (u, v) where a fluorescing sheet ends on an opaque target.

    In a fluorescent-immersion scanner (seed §3.4.1) the camera sees the sheet glow in the
    liquid up to where it meets the target and dark beyond; the sheet/target curve is that
    step edge. Per image row inside ``region``, the steepest step of the chosen sign is
    located and refined to where the profile crosses halfway between the glowing and the
    dark level (linear interpolation: sub-pixel, unbiased for a symmetric sheet profile).

    Parameters
    ----------
    image
        Grey frame with the laser on.
    region
        ``(V, U)`` bool: pixels where the target is calibrated (its map T_α is defined).
    edge
        ``falling``: the glow ends towards +u (sheet travelling towards image right; the
        virtual rig's projector is on the image-left side); ``rising``: towards −u.
    background
        Optional laser-off frame of the same view under the same light, subtracted first.
    min_snr
        A step must exceed ``min_snr`` × the row noise (MAD of the pixel differences).
    min_rows
        Fewer detected rows than this: the sheet is reported as not visible.
    max_deviation_px
        Points farther than this from a smooth curve u(v) through the others are dropped.

    Raises
    ------
    CalibrationError
        Bad arguments, or the sheet edge is not visible on the target.
    """
    values = _grey_image(image)
    region = np.asarray(region, dtype=bool)
    if region.shape != values.shape:
        raise CalibrationError(f"region shape {region.shape} differs from the image's "
                               f"{values.shape}")
    if edge not in SHEET_EDGES:
        raise CalibrationError(f"edge must be one of {', '.join(SHEET_EDGES)}, not {edge!r}")
    if background is not None:
        values = _minus_background(values, background)
    if edge == "rising":
        values = values[:, ::-1]
        region = region[:, ::-1]
    width = values.shape[1]
    smooth = cv2.GaussianBlur(values, (0, 0), sigmaX=1.0, sigmaY=0.6)
    step = np.full_like(smooth, 0.0)
    step[:, 2:-2] = smooth[:, :-4] - smooth[:, 4:]          # drop across 4 px, > 0 falling
    inside = region.copy()
    inside[:, :4] = inside[:, -4:] = False
    rows = np.flatnonzero(inside.any(axis=1))
    if len(rows) < min_rows:
        raise CalibrationError(f"sheet not visible: the calibrated target region spans "
                               f"{len(rows)} image rows (need ≥ {min_rows})")
    noise = 1.4826 * np.median(np.abs(np.diff(values[rows], axis=1)), axis=1) + 1.0
    masked = np.where(inside[rows], step[rows], -np.inf)
    u0 = np.argmax(masked, axis=1)
    drop = masked[np.arange(len(rows)), u0]
    strong = np.isfinite(drop) & (drop > min_snr * noise) & (u0 >= 6) & (u0 < width - 6)
    if strong.sum() >= min_rows:
        strong &= drop > 0.3 * np.median(drop[strong])
    if strong.sum() < min_rows:
        raise CalibrationError(f"sheet not visible on the target: {int(strong.sum())} image "
                               f"rows show its edge (need ≥ {min_rows}); is the laser on and "
                               "the sheet crossing the target?")
    v = rows[strong]
    u0 = u0[strong]
    offsets = np.arange(-6, 7)
    profile = smooth[v[:, None], u0[:, None] + offsets[None, :]]       # (n, 13)
    bright = profile[:, :4].max(axis=1)
    dark = profile[:, -4:].min(axis=1)
    half = 0.5 * (bright + dark)
    centre = profile[:, 3:10]                                           # u0 − 3 … u0 + 3
    above = centre >= half[:, None]
    # last sample above half before the first one below it, from the left of the step
    crossing = np.full(len(v), np.nan)
    for k in range(centre.shape[1] - 1):
        hit = np.isnan(crossing) & above[:, k] & ~above[:, k + 1]
        a, b = centre[hit, k], centre[hit, k + 1]
        crossing[hit] = (k - 3) + (a - half[hit]) / np.where(a != b, a - b, 1.0)
    ok = np.isfinite(crossing)
    u = u0[ok] + crossing[ok]
    v = v[ok].astype(np.float64)
    keep = np.ones(len(v), bool)
    for _ in range(5):   # smooth u(v) through the points, outliers out
        if keep.sum() < min_rows:
            break
        degree = min(3, max(1, int(keep.sum()) // 20))
        coefficients = np.polyfit(v[keep], u[keep], degree)
        new_keep = np.abs(u - np.polyval(coefficients, v)) <= max_deviation_px
        if (new_keep == keep).all():
            break
        keep = new_keep
    if keep.sum() < min_rows:
        raise CalibrationError("sheet not visible on the target: no smooth curve through "
                               "its edge points")
    u = u[keep]
    if edge == "rising":
        u = (width - 1) - u
    return np.column_stack([u, v[keep]]).astype(np.float64)
