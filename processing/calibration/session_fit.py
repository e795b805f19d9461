"""Fit a recorded calibration session into a calibration file: what ``ltstudio calibrate
scanner`` and the wizard's fit step both run, and the report both show (`report_lines`).

Nothing is written unless the whole fit succeeds; the file is written atomically
(`calibration_file.save_calibration`), so a failed or interrupted fit never leaves a file
that looks like a calibration.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from processing.calibration.calibration_file import save_calibration
from processing.calibration.captures import SessionCaptures, load_session_captures
from processing.calibration.compatibility import MODE_GEOMETRY
from processing.calibration.errors import CalibrationError
from processing.calibration.evaluation import ground_truth_report
from processing.calibration.laser import laser_image_directions, projector_from_rig
from processing.calibration.scanner_fit import ScannerFit, calibrate_scanner
from processing.calibration.targets import TargetDefinition, load_target


def fit_captures(captures: SessionCaptures, *, target: str | Path | TargetDefinition | None = None,
                 sheet_edge: str = "falling", baseline: bool = True,
                 source: str = "") -> ScannerFit:
    """`scanner_fit.calibrate_scanner` on a session's captures, with the session's target."""
    if isinstance(target, TargetDefinition):
        definition = target
    elif target is not None:
        definition = load_target(target)
    elif captures.target is not None:
        definition = captures.target
    else:
        raise CalibrationError(f"{source or 'the session'} does not say which target it "
                               "recorded: pass --target NAME|FILE")
    metadata: dict = {"source_session": str(source)} if source else {}
    if captures.sheet_count is not None:
        metadata["sheet_count"] = captures.sheet_count      # the sweep the indices t refer to
    metadata["mode"] = captures.mode or "surface"           # the scan geometry calibrated
    try:
        fit = calibrate_scanner(captures.captures, definition, full_scale=captures.full_scale,
                                sheet_edge=sheet_edge, baseline=baseline,
                                metadata=metadata or None)
    except CalibrationError as exc:
        # the fit's reasons speak of images and sheets: say which session they are about
        if source and source not in str(exc):
            raise CalibrationError(f"{source}: {exc}") from None
        raise
    add_laser_directions(fit, captures)
    return fit


def add_laser_directions(fit: ScannerFit, captures: SessionCaptures) -> None:
    """Store the per-pixel laser direction in the calibration when the session's profile
    names the rig (its nominal projector geometry); otherwise the detector keeps its
    constant ``laser_direction`` parameter (recorded in the metadata either way)."""
    calibration = fit.calibration
    if not captures.rig:
        calibration.metadata["laser_direction"] = "none: the detection parameter applies"
        return
    width, height = captures.resolution
    projector, n_liquid = projector_from_rig(captures.rig, width, height,
                                             captures.mode or "surface")
    calibration.laser_direction = laser_image_directions(calibration.rays, projector, n_liquid)
    position = ", ".join(f"{c:.0f}" for c in projector.position_mm)
    calibration.metadata["laser_direction"] = (f"per pixel, from the rig's projector at "
                                               f"({position}) mm")


def fit_report(fit: ScannerFit, captures: SessionCaptures) -> dict[str, Any]:
    """The fit's summary plus, for a simulated session, its ground-truth errors."""
    data = fit.summary()
    data["laser_direction"] = fit.calibration.metadata.get("laser_direction")
    data["mode"] = fit.calibration.metadata.get("mode", "surface")
    if fit.baseline_camera is not None:
        data["baseline"] = {"model": "pinhole camera + planar sheets",
                            "pinhole_rms_px": fit.baseline_camera.rms_px,
                            "plane_rms_mm": fit.baseline.sheets.residual_rms_mm}
    if captures.ground_truth:
        start = time.perf_counter()
        data["ground_truth"] = ground_truth_report(fit.calibration, captures.ground_truth,
                                                   baseline=fit.baseline)
        data["ground_truth"]["evaluation_s"] = round(time.perf_counter() - start, 3)
    return data


def report_lines(report: Mapping[str, Any], *, emphasis: Callable[[str], str] | None = None,
                 escape: Callable[[str], str] | None = None,
                 with_mode: bool = True) -> list[str]:
    """The fit report (`fit_report`, `fit_session`) as lines of text, one label per line.

    ``ltstudio calibrate scanner`` prints them; the wizard shows them with the key figures
    emphasised. ``escape`` is applied to all text (the wizard: ``html.escape``), then
    ``emphasis`` wraps the key figures (the wizard: ``lambda s: f"<b>{s}</b>"``); both
    default to leaving the text as it is. ``with_mode=False`` leaves out the scan-mode line
    (the wizard names the mode in the page's title).
    """
    def unchanged(text: str) -> str:
        return text

    plain, key = escape or unchanged, emphasis or unchanged

    def line(*parts: str) -> str:
        # parts alternate: plain text, key figure, plain text, …
        return "".join(key(plain(part)) if k % 2 else plain(part) for k, part in enumerate(parts))

    two = len(report["orientations_deg"]) == 2
    lines = [line(f"calibration  {report['calibration']}")] if "calibration" in report else []
    if with_mode and report.get("mode") in MODE_GEOMETRY:   # reports without one predate them
        lines.append(line("mode         ", f"{report['mode']}",
                          f" scan ({MODE_GEOMETRY[report['mode']]})"))
    lines += [line("pixels       ", f"{report['pixels_calibrated']}", " calibrated"),
              line(f"ray fit      RMS {report['ray_rms_mm']:.4f} mm" +
                   ("  (0 with two orientations: a line through two points)" if two else "")),
              line(f"sheets       {report['sheets']} used, model ", f"{report['model']}",
                   f", RMS {report['sheet_rms_mm']:.4f} mm"),
              line(f"             {report['model_reason']}"),
              line(f"fit          {report['fit_s']:.2f} s")]
    lines += [line(f"warning      {warning}") for warning in report["warnings"]]
    if report.get("skipped_frames"):
        lines.append(line(f"left out     missing or damaged frame(s) {report['skipped_frames']}"))
    truth = report.get("ground_truth")
    if truth:
        lines.append(line("ground truth ray error ", f"{truth['ray_error_mm']:.4f} mm",
                          ", triangulation error ", f"{truth['triangulation_error_mm']:.4f} mm"))
        base = truth.get("baseline")
        if base:
            lines.append(line(f"baseline     (pinhole + planar sheets) ray error "
                              f"{base['ray_error_mm']:.4f} mm, triangulation error "
                              f"{base['triangulation_error_mm']:.4f} mm "
                              f"({base.get('triangulation_error_ratio', float('nan')):.1f}×)"))
    return lines


def fit_session(session: str | Path, out: str | Path, *,
                target: str | Path | TargetDefinition | None = None, sheet_edge: str = "falling",
                baseline: bool = True, skip_damaged: bool = False) -> dict[str, Any]:
    """Calibrate from ``session``, write ``out`` (``.npz``), return the report.

    Report keys: ``ray_rms_mm``, ``sheet_rms_mm``, ``pixels_calibrated``, ``sheets``,
    ``model`` (and ``model_reason``, residuals per sheet, warnings, ``fit_s``), ``baseline``
    (pinhole RMS px, plane RMS mm), ``calibration`` (the path written) and for a simulated
    session ``ground_truth`` (`evaluation.ground_truth_report`).
    """
    out = Path(out)
    if out.suffix != ".npz":
        raise CalibrationError(f"--out {out}: the calibration file must end in .npz")
    if out.is_dir():
        raise CalibrationError(f"--out {out}: is a folder")
    start = time.perf_counter()
    captures = load_session_captures(session, skip_damaged=skip_damaged)
    read_s = time.perf_counter() - start
    fit = fit_captures(captures, target=target, sheet_edge=sheet_edge, baseline=baseline,
                       source=str(session))
    data = fit_report(fit, captures)
    data["skipped_frames"] = list(captures.skipped)
    data["read_s"] = round(read_s, 3)
    save_calibration(out, fit.calibration)
    data["calibration"] = str(out)
    return data
