"""The one check that a scanner calibration fits the frames it is used with.

A calibration holds a ray per pixel of one camera resolution, sheet indices t of one sweep
length (``metadata["sheet_count"]``) and the geometry of one scan mode (``metadata["mode"]``:
"surface" — projector through the front wall, water — or "volume" — projector through the side
wall, index-matched liquid; files without it are surface calibrations). Used by ``reconstruct surface``, ``calibrate validate``,
the space-time viewer and the wizard's validation, so every reader refuses a mismatch with the
same one-line reason.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from processing.calibration.errors import CalibrationError


MODES = ("surface", "volume")
#: What each scan mode's geometry is on the bench (the wizard and the reports say it).
MODE_GEOMETRY = {"surface": "projector through the front wall, water",
                 "volume": "projector through the side wall, index-matched liquid"}


class CalibrationMismatch(CalibrationError):
    """The calibration is for another camera resolution, sweep length or scan mode."""


def calibration_mode(calibration) -> str:
    """The scan mode a calibration was fitted for ("surface" for files without one)."""
    mode = calibration.metadata.get("mode")
    return mode if mode in MODES else "surface"


def session_mode(attributes: Mapping[str, Any]) -> str | None:
    """The scan mode a session was recorded in, if it says: the virtual rig's camera settings
    (``mode``), the ground truth's scene, or a ``mode`` plan parameter."""
    if not isinstance(attributes, Mapping):
        return None
    profile = attributes.get("profile")
    camera = profile.get("camera") if isinstance(profile, Mapping) else None
    truth = attributes.get("ground_truth")
    setup = truth.get("setup") if isinstance(truth, Mapping) else None
    plan = attributes.get("plan")
    params = plan.get("params") if isinstance(plan, Mapping) else None
    for source in (camera, setup, params):
        mode = source.get("mode") if isinstance(source, Mapping) else None
        if mode in MODES:
            return mode
    return None


def session_sheet_count(attributes: Mapping[str, Any]) -> int | None:
    """Sheets of a full sweep of a session's projector (from its stored profile), if known."""
    profile = attributes.get("profile") if isinstance(attributes, Mapping) else None
    projector = profile.get("sheet_projector") if isinstance(profile, Mapping) else None
    count = projector.get("sheet_count") if isinstance(projector, Mapping) else None
    return count if isinstance(count, int) and not isinstance(count, bool) else None


def calibration_mismatch(calibration, *, resolution: tuple[int, int] | None = None,
                         sheet_count: int | None = None, calibration_name: str = "the calibration",
                         data_name: str = "the frames", mode: str | None = None) -> str | None:
    """Why ``calibration`` does not fit frames of ``resolution`` (width, height) recorded with
    ``sheet_count`` sheets per sweep in scan ``mode`` ("surface"/"volume"), or ``None`` when it
    fits (unknown values are not checked)."""
    calibrated_mode = calibration_mode(calibration)
    if mode is not None and mode != calibrated_mode:
        return (f"{calibration_name} is a {calibrated_mode}-mode calibration but {data_name} "
                f"are a {mode}-mode scan (another projector and liquid): calibrate in "
                f"{mode} mode (`ltstudio simulate calibration --mode {mode}` on the virtual rig)")
    if resolution is not None and tuple(calibration.resolution) != tuple(resolution):
        cw, ch = calibration.resolution
        return (f"{calibration_name} is for a {cw}×{ch} camera but {data_name} are "
                f"{resolution[0]}×{resolution[1]}: use the calibration of this camera")
    calibrated = calibration.metadata.get("sheet_count")
    if sheet_count is not None and isinstance(calibrated, int) and calibrated != sheet_count:
        return (f"{calibration_name}'s sheet index t runs over a {calibrated}-sheet sweep but "
                f"{data_name} were scanned with {sheet_count} sheets per sweep; scan with the "
                "calibration's sheet count")
    return None


def check_calibration_fits(calibration, **options: Any) -> None:
    """`calibration_mismatch`, raised as `CalibrationMismatch`."""
    problem = calibration_mismatch(calibration, **options)
    if problem is not None:
        raise CalibrationMismatch(problem)
