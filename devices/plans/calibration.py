"""The scanner calibration's plan (seed §3.4.2): probe which sheets cross the target, then
capture the target and the calibration sheets at every orientation — one adaptive plan that
the wizard and ``ltstudio simulate calibration`` both run.

With ``probe_sheets`` > 0 the plan first captures, per orientation, the target and a few sheets
spread over the whole sweep; from those images alone (`processing.calibration.sheet_range`) it
decides which sheets cross the target at each orientation, records the decision
(``sheet_probe`` in the session's plan record) and spreads each orientation's calibration sheets
over the range that crosses the target there, so none is wasted. The probe's frames stay in
the session (roles ``probe-target`` / ``probe-sheet``), so a resumed run decides the same.
"""
from __future__ import annotations

from typing import Any

from devices.plans.library import (PlanError, _angles, _optional_exposure, _positive_int,
                                   register_plan)
from devices.plans.steps import (Capture, CaptureResult, Checkpoint, Decision, MoveTurntable,
                                 Plan, PlanAborted, SetExposure, SetLaser, SetLight, SetSheet)

PROBE_ROLES = {"probe-target": "target", "probe-sheet": "sheet"}
SHEET_EDGES = ("falling", "rising")


def spread_sheets(first: int, last: int, sheets: int) -> list[int]:
    """``sheets`` sheet indices spread evenly over ``first`` … ``last`` (inclusive)."""
    if sheets == 1:
        return [first]
    return [first + round(k * (last - first) / (sheets - 1)) for k in range(sheets)]


def orientation_captures(angle_index: int, angle_rad: float, sheets: list[int],
                         target_light: str, *, probe: bool = False
                         ) -> Plan:
    """One orientation: the target (laser off, ``target_light`` on), then each sheet (light off,
    laser on). Returns the captures' results (the plan's readings)."""
    prefix = "probe-" if probe else ""
    label = "probe " if probe else ""
    results: list[CaptureResult] = []
    yield MoveTurntable(angle_rad)
    yield SetLaser(False)
    yield SetLight(target_light)
    results.append((yield Capture(label=f"{label}target",
                                  metadata={"angle_index": angle_index,
                                            "role": f"{prefix}target"})))
    yield SetLight(None)
    yield SetLaser(True)
    for index in sheets:
        yield SetSheet(index)
        results.append((yield Capture(label=f"{label}sheet {index}",
                                      metadata={"angle_index": angle_index,
                                                "role": f"{prefix}sheet"})))
    yield SetLaser(False)
    yield Checkpoint(f"{'probe ' if probe else ''}angle {angle_index} done")
    return results


def _check_range(first_sheet: Any, last_sheet: Any, sheet_count: int) -> tuple[int, int]:
    last = sheet_count - 1 if last_sheet is None else last_sheet
    if not (isinstance(first_sheet, int) and isinstance(last, int)
            and 0 <= first_sheet <= last <= sheet_count - 1):
        raise PlanError(f"parameters 'first_sheet' ({first_sheet!r}) and 'last_sheet' "
                        f"({last_sheet!r}) must satisfy 0 ≤ first ≤ last ≤ {sheet_count - 1}")
    return first_sheet, last


def probe_decision(results: list[CaptureResult], *, target: dict[str, Any], sheet_count: int,
                   sheets_needed: int, sheet_edge: str) -> dict[str, Any]:
    """The sheet range the probe images show (`processing.calibration.sheet_range`)."""
    from processing.calibration.errors import CalibrationError
    from processing.calibration.sheet_range import probe_range_from_frames
    from processing.calibration.targets import TargetDefinition

    images = [r.image for r in results]
    metadata = [{**r.metadata, "role": PROBE_ROLES[r.metadata["role"]]} for r in results]
    try:
        definition = TargetDefinition.from_mapping(target, "plan parameter 'target'")
        found = probe_range_from_frames(images, metadata, definition, sheet_count=sheet_count,
                                        sheets_needed=sheets_needed, sheet_edge=sheet_edge)
    except CalibrationError as exc:
        raise PlanAborted(f"sheet probe: {exc}") from None
    return found.to_json()


@register_plan("calibration_captures")
def calibration_captures(*, sheets: int, sheet_count: int, angles_rad: list[float] | float = (0.0,),
                         target_light: str = "room", exposure_s: float | None = None,
                         first_sheet: int = 0, last_sheet: int | None = None,
                         probe_sheets: int = 0, target: dict[str, Any] | None = None,
                         sheet_edge: str = "falling") -> Plan:
    """Captures for the scanner calibration (seed §3.4.2), per turntable angle: the target
    under ``target_light`` with the laser off, then ``sheets`` sheets spread evenly over
    ``first_sheet`` … ``last_sheet`` (default 0 … ``sheet_count`` − 1) with the light off and
    the laser on.

    With ``probe_sheets`` > 0 a probe of that many sheets per angle runs first and decides the
    range (``first_sheet``/``last_sheet`` must then be left at their defaults); it needs the
    ``target`` definition (`processing.calibration.targets.TargetDefinition.to_json`) and the
    ``sheet_edge`` (which way the glow ends on the target).
    """
    sheets = _positive_int("sheets", sheets)
    sheet_count = _positive_int("sheet_count", sheet_count)
    if isinstance(probe_sheets, bool) or not isinstance(probe_sheets, int) or probe_sheets < 0:
        raise PlanError(f"parameter 'probe_sheets' must be 0 (no probe) or ≥ 2, "
                        f"got {probe_sheets!r}")
    first, last = _check_range(first_sheet, last_sheet, sheet_count)
    if probe_sheets:
        if probe_sheets < 2:
            raise PlanError(f"parameter 'probe_sheets' must be 0 (no probe) or ≥ 2, "
                            f"got {probe_sheets!r}")
        if (first_sheet, last_sheet) != (0, None):
            raise PlanError("give either a sheet range (first_sheet, last_sheet) or "
                            "probe_sheets, not both")
        if not isinstance(target, dict):
            raise PlanError("parameter 'target' (the target definition) is needed by the "
                            f"sheet probe, got {target!r}")
        if sheet_edge not in SHEET_EDGES:
            raise PlanError(f"parameter 'sheet_edge' must be one of {', '.join(SHEET_EDGES)}, "
                            f"got {sheet_edge!r}")
    if sheets > last - first + 1:
        raise PlanError(f"parameter 'sheets' ({sheets}) exceeds the sheets in "
                        f"{first} … {last} ({last - first + 1})")
    if not isinstance(target_light, str) or not target_light:
        raise PlanError(f"parameter 'target_light' must be a light source name, "
                        f"got {target_light!r}")
    angles = _angles(angles_rad)
    exposure = _optional_exposure(exposure_s)
    if probe_sheets:
        # the analysis's code and the target are checked before anything moves
        from processing.calibration import sheet_range  # noqa: F401
        from processing.calibration.errors import CalibrationError
        from processing.calibration.targets import TargetDefinition
        try:
            TargetDefinition.from_mapping(target, "plan parameter 'target'")
        except CalibrationError as exc:
            raise PlanError(str(exc)) from None
    if exposure is not None:
        yield SetExposure(exposure)
    if probe_sheets:
        probe = spread_sheets(0, sheet_count - 1, min(probe_sheets, sheet_count))
        results: list[CaptureResult] = []
        for angle_index, angle in enumerate(angles):
            results += yield from orientation_captures(angle_index, angle, probe, target_light,
                                                       probe=True)
        if any(r.dry for r in results):
            # A dry run has no images: the range is assumed to be the whole sweep.
            found = {"first_sheet": 0, "last_sheet": sheet_count - 1}
            yield Decision("sheet_probe", found, estimated=True)
        else:
            found = probe_decision(results, target=target, sheet_count=sheet_count,
                                   sheets_needed=sheets, sheet_edge=sheet_edge)
            yield Decision("sheet_probe", found)
        first, last = int(found["first_sheet"]), int(found["last_sheet"])
        ranges = found.get("ranges") or [(first, last)] * len(angles)
    else:
        ranges = [(first, last)] * len(angles)
    # each orientation's sheets spread over the range that crosses the target there
    for angle_index, angle in enumerate(angles):
        low, high = (int(v) for v in ranges[angle_index])
        yield from orientation_captures(angle_index, angle, spread_sheets(low, high, sheets),
                                        target_light)


@register_plan("calibration_sheet_probe")
def calibration_sheet_probe(*, sheet_count: int, probes: int = 16,
                            angles_rad: list[float] | float = (0.0,), target_light: str = "room",
                            exposure_s: float | None = None) -> Plan:
    """The probe's captures alone: per angle the target (laser off) and ``probes`` sheets spread
    over the whole sweep, with the metadata roles of `calibration_captures`."""
    probes = _positive_int("probes", probes)
    sheet_count = _positive_int("sheet_count", sheet_count)
    yield from calibration_captures(sheets=min(max(probes, 2), sheet_count),
                                    sheet_count=sheet_count, angles_rad=angles_rad,
                                    target_light=target_light, exposure_s=exposure_s)
