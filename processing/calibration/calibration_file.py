"""The scanner calibration file (``.npz``): rays, sheet model, volume, metadata.

Arrays (`processing.io.files.read_npz_arrays` reads them; never unpickles):

=====================  ==========================  =========================================
key                    shape, dtype                meaning
=====================  ==========================  =========================================
``format_version``     (), int64                   1
``ray_origin``         (V, U, 3), float64          a point of each pixel's ray, mm (NaN:
                                                   uncalibrated pixel)
``ray_direction``      (V, U, 3), float64          unit direction, away from the camera
``ray_residual_mm``    (V, U), float64             RMS distance of the pixel's target points
                                                   from its ray
``sheet_exponents``    (n_terms, 2), int64         (ix, iy) of each term x^ix · y^iy
``sheet_coefficients`` (n_terms, T + 1), float64   b: column k multiplies t^(T − k); the
                                                   model is z = Σ_i (Σ_k b_ik t^(T−k)) x^ix y^iy
``volume_bounds_mm``   (2, 3), float64             min and max corner of the calibrated volume
``metadata_json``      (), str                     JSON: camera_resolution [width, height],
                                                   target, orientations_deg, residuals,
                                                   sheet_model, created, software_version,
                                                   mode ("surface"/"volume": the scan
                                                   geometry; files without it: "surface"), …
``laser_direction``    (V, U, 2), float32          optional: unit image direction (l_u, l_v)
                                                   of the laser ray at each pixel (NaN:
                                                   unknown), `processing.calibration.laser`
=====================  ==========================  =========================================

Writing is atomic (temporary file in the same folder, then ``os.replace``).
"""
from __future__ import annotations

import datetime as dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from processing.calibration.errors import CalibrationError
from processing.calibration.rays import RayField
from processing.calibration.sheets import SheetModel
from processing.io.atomic import atomic_path
from processing.io.files import one_line, read_npz_arrays
from processing.version import software_version

FORMAT_VERSION = 1
#: Largest total degree x^ix·y^iy of a sheet term (the triangulation solves up to a cubic)
#: and largest degree in t of a calibration file's sheet model.
MAX_SHEET_DEGREE = 3
MAX_SHEET_T_DEGREE = 6
_KEYS = ("format_version", "ray_origin", "ray_direction", "ray_residual_mm",
         "sheet_exponents", "sheet_coefficients", "volume_bounds_mm", "metadata_json")


def _version_tuple(text: str) -> tuple[int, ...]:
    parts = []
    for piece in text.split("+")[0].split("."):
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


@dataclass
class ScannerCalibration:
    """A scanner calibration: rays, sheet model, volume and metadata."""

    rays: RayField
    sheets: SheetModel
    volume_bounds_mm: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    laser_direction: np.ndarray | None = None      # (V, U, 2) float32, or None

    @property
    def resolution(self) -> tuple[int, int]:
        """(width, height) px."""
        height, width = self.rays.shape
        return (width, height)


def save_calibration(path: str | Path, calibration: ScannerCalibration) -> Path:
    """Write ``calibration`` to ``path`` atomically; returns the path.

    ``metadata`` is completed with ``camera_resolution``, ``sheet_model``, ``created`` and
    ``software_version``.
    """
    path = Path(path)
    rays = calibration.rays
    meta = dict(calibration.metadata)
    meta.setdefault("mode", "surface")
    meta.update(camera_resolution=list(calibration.resolution),
                sheet_model=calibration.sheets.name, sheet_t_degree=calibration.sheets.t_degree,
                software_version=software_version(),
                created=meta.get("created") or dt.datetime.now(dt.timezone.utc).isoformat())
    arrays = {
        "format_version": np.int64(FORMAT_VERSION),
        "ray_origin": np.asarray(rays.origin, np.float64),
        "ray_direction": np.asarray(rays.direction, np.float64),
        "ray_residual_mm": np.asarray(rays.residual_mm, np.float64),
        "sheet_exponents": np.asarray(calibration.sheets.exponents, np.int64),
        "sheet_coefficients": np.asarray(calibration.sheets.coefficients, np.float64),
        "volume_bounds_mm": np.asarray(calibration.volume_bounds_mm, np.float64),
        "metadata_json": np.str_(json.dumps(meta, default=float)),
    }
    if calibration.laser_direction is not None:
        arrays["laser_direction"] = np.asarray(calibration.laser_direction, np.float32)
    _check_arrays(arrays, str(path), None)
    with atomic_path(path) as temporary, open(temporary, "wb") as stream:
        np.savez(stream, **arrays)
    return path


def _check_arrays(arrays: dict[str, np.ndarray], source: str,
                  expected_resolution: tuple[int, int] | None) -> dict[str, Any]:
    def bad(key: str, expected: str, got: Any) -> CalibrationError:
        return CalibrationError(f"{source}: field {key!r}: expected {expected}, got {got}")

    missing = [k for k in _KEYS if k not in arrays]
    if missing:
        raise CalibrationError(f"{source}: not a scanner calibration: missing field(s) "
                               f"{', '.join(missing)}")
    version = arrays["format_version"]
    if version.shape != () or version.dtype.kind not in "iu" \
            or int(version) != FORMAT_VERSION:
        raise bad("format_version", f"{FORMAT_VERSION}", f"{version.dtype} {version.tolist()}")
    for key in ("ray_origin", "ray_direction", "ray_residual_mm", "sheet_coefficients",
                "volume_bounds_mm"):
        if arrays[key].dtype != np.float64:
            raise bad(key, "float64", arrays[key].dtype)
    origin = arrays["ray_origin"]
    if origin.ndim != 3 or origin.shape[2] != 3 or 0 in origin.shape:
        raise bad("ray_origin", "shape (V, U, 3), V and U ≥ 1", origin.shape)
    if arrays["ray_direction"].shape != origin.shape:
        raise bad("ray_direction", f"shape {origin.shape}", arrays["ray_direction"].shape)
    if arrays["ray_residual_mm"].shape != origin.shape[:2]:
        raise bad("ray_residual_mm", f"shape {origin.shape[:2]}", arrays["ray_residual_mm"].shape)
    with np.errstate(over="ignore", invalid="ignore"):   # a damaged file may hold anything
        norms = np.linalg.norm(arrays["ray_direction"], axis=-1)
    finite = np.isfinite(norms)
    if finite.any() and np.abs(norms[finite] - 1).max() > 1e-6:
        raise bad("ray_direction", "unit vectors", f"norms up to {norms[finite].max():.6g}")
    exponents = arrays["sheet_exponents"]
    if exponents.dtype.kind not in "iu" or exponents.ndim != 2 or exponents.shape[1] != 2 \
            or len(exponents) == 0:
        raise bad("sheet_exponents", "integer shape (n_terms ≥ 1, 2)",
                  f"{exponents.dtype} {exponents.shape}")
    if exponents.min() < 0 or exponents.sum(axis=1).max() > MAX_SHEET_DEGREE:
        raise bad("sheet_exponents", f"powers ≥ 0 of total degree ≤ {MAX_SHEET_DEGREE}",
                  exponents.tolist())
    coefficients = arrays["sheet_coefficients"]
    if coefficients.ndim != 2 or coefficients.shape[0] != len(exponents) \
            or not 1 <= coefficients.shape[1] <= MAX_SHEET_T_DEGREE + 1:
        raise bad("sheet_coefficients", f"shape ({len(exponents)}, T + 1), T ≤ "
                  f"{MAX_SHEET_T_DEGREE}", coefficients.shape)
    if not np.isfinite(coefficients).all():
        raise bad("sheet_coefficients", "finite numbers", "NaN or infinity")
    bounds = arrays["volume_bounds_mm"]
    if bounds.shape != (2, 3):
        raise bad("volume_bounds_mm", "shape (2, 3)", bounds.shape)
    if not (np.isfinite(bounds).all() and (bounds[0] < bounds[1]).all()):
        raise bad("volume_bounds_mm", "finite min < max corners", bounds.tolist())
    if "laser_direction" in arrays:
        laser = arrays["laser_direction"]
        if laser.dtype != np.float32 or laser.shape != (*origin.shape[:2], 2):
            raise bad("laser_direction", f"float32 shape {(*origin.shape[:2], 2)}",
                      f"{laser.dtype} {laser.shape}")
    text = arrays["metadata_json"]
    if text.dtype.kind != "U" or text.shape != ():
        raise bad("metadata_json", "a JSON string", f"{text.dtype} {text.shape}")
    try:
        meta = json.loads(str(text))
    except (ValueError, RecursionError) as exc:   # JSONDecodeError, bad surrogates, nesting
        raise bad("metadata_json", "valid JSON", f"error {one_line(exc)}") from None
    if not isinstance(meta, dict):
        raise bad("metadata_json", "a JSON object", type(meta).__name__)
    resolution = [origin.shape[1], origin.shape[0]]
    if meta.get("camera_resolution", resolution) != resolution:
        raise bad("metadata_json.camera_resolution", f"{resolution} (the ray arrays)",
                  meta.get("camera_resolution"))
    if expected_resolution is not None and tuple(resolution) != tuple(expected_resolution):
        raise bad("camera_resolution", f"{expected_resolution[0]}×{expected_resolution[1]} "
                  "(the camera's)", f"{resolution[0]}×{resolution[1]}")
    meta.setdefault("mode", "surface")            # files from before volume calibrations
    if meta["mode"] not in ("surface", "volume"):
        raise bad("metadata_json.mode", '"surface" or "volume"', repr(meta["mode"]))
    written = str(meta.get("software_version", "0"))
    if _version_tuple(written)[:2] > _version_tuple(software_version())[:2]:
        raise bad("metadata_json.software_version", f"≤ {software_version()} (this studio)",
                  f"{written}: update the studio to read it")
    return meta


def load_calibration(path: str | Path, *,
                     expected_resolution: tuple[int, int] | None = None) -> ScannerCalibration:
    """Read and check a calibration file (never unpickles).

    Parameters
    ----------
    expected_resolution
        (width, height) the calibration must have (the camera's), or None.

    Raises
    ------
    CalibrationError
        Unreadable file, missing field, wrong shape/dtype/version/resolution — the message
        names the file, the field and what was expected.
    """
    path = Path(path)
    arrays = read_npz_arrays(path, "calibration file", CalibrationError)
    meta = _check_arrays(arrays, str(path), expected_resolution)
    rays = RayField(arrays["ray_origin"], arrays["ray_direction"], arrays["ray_residual_mm"],
                    np.isfinite(arrays["ray_direction"]).all(axis=-1).astype(np.int64) * 2)
    sheets = SheetModel(arrays["sheet_exponents"].astype(np.int64), arrays["sheet_coefficients"],
                        str(meta.get("sheet_model", "unknown")))
    return ScannerCalibration(rays, sheets, arrays["volume_bounds_mm"], meta,
                              arrays.get("laser_direction"))
