"""The scanner calibration's plan (seed §3.4.2): probe which sheets cross the target, then
capture the target and the calibration sheets at every orientation — one adaptive plan that
the wizard and ``ltstudio simulate calibration`` both run.

With ``probe_sheets`` > 0 the plan first captures, per orientation, the target and a few sheets
spread over the whole sweep; from those images alone (`processing.calibration.sheet_range`) it
decides which sheets cross the target at each orientation, records the decision
(``sheet_probe`` in the session's plan record) and spreads each orientation's calibration sheets
over the range that crosses the target there, so none is wasted. The probe's frames stay in
the session (roles ``probe-target`` / ``probe-sheet``), so a resumed run decides the same.

The per-mode defaults of a calibration (`calibration_defaults`: the target's orientations and
the exposure for surface and volume scans) live here too, the one definition the wizard and
``ltstudio simulate calibration`` use.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from devices.plans.library import (PlanError, _angles, _optional_exposure, _positive_int,
                                   register_plan)
from devices.plans.steps import (Capture, CaptureResult, Checkpoint, Decision, MoveTurntable,
                                 Plan, PlanAborted, SetExposure, SetLaser, SetLight, SetSheet)

PROBE_ROLES = {"probe-target": "target", "probe-sheet": "sheet"}
SHEET_EDGES = ("falling", "rising")
SCAN_MODES = ("surface", "volume")   # = processing.calibration.compatibility.MODES


@dataclass(frozen=True)
class CalibrationDefaults:
    """What a calibration for one scan mode captures unless told otherwise."""

    mode: str
    orientations_deg: tuple[float, ...]     # turntable angles of the target
    exposure_s: float | None                # None: the camera's own exposure

    @property
    def orientations_text(self) -> str:
        """``"340,320,160,140"``: the orientations as the wizard and the CLI write them."""
        return ",".join(f"{a:g}" for a in self.orientations_deg)

    def plan_params(self) -> dict[str, Any]:
        """The plan parameters the mode fixes: ``mode`` (recorded for the fit) and the
        exposure when the mode has its own."""
        params: dict[str, Any] = {"mode": self.mode}
        if self.exposure_s is not None:
            params["exposure_s"] = self.exposure_s
        return params


#: Surface mode: the plate faces the camera at 0° and its back at 180°; the sheets come
#: through the front wall and reach both faces.
#:
#: Volume mode: the sheets enter from the side (+x), nearly parallel to the plate's faces at
#: 0° and 180°, which they would reach from behind (the plate's own shadow hides the line).
#: Turned clockwise by 20° and 40°, the front face (340°, 320°) and the back face (160°, 140°)
#: meet the sheets from the camera's side, and each plate crosses a sheet along one vertical
#: line, at one x: with one plate per side (340°, 160°) a sheet's tilt in x is never observed
#: and the sheet model interpolates it between the front and back sheets (triangulation
#: 0.17 mm RMS off the rig truth at 320×240). Two plates per side see the same sheets at two
#: x 5–20 mm apart, which determines the tilt (0.025 mm). Steeper plates (300°, 120°) see more
#: sheets but their foreshortened dots are located 4× worse (0.08 mm); every pixel's ray still
#: runs through a front and a back plate (`scanner_fit.MIN_RAY_EXTENT_FRACTION`). Turned far
#: from the camera the plate catches less of the room light: 20 ms keeps its dot contrast
#: above the detector's 8 % floor, the sheet frames (the glowing sheet seen face-on) stay
#: below 60 % of full scale.
CALIBRATION_DEFAULTS = {
    "surface": CalibrationDefaults("surface", (0.0, 180.0), None),
    "volume": CalibrationDefaults("volume", (340.0, 320.0, 160.0, 140.0), 0.02),
}


def calibration_defaults(mode: str) -> CalibrationDefaults:
    """The calibration defaults of scan ``mode`` ("surface" or "volume").

    Raises
    ------
    PlanError
        If ``mode`` is not a scan mode.
    """
    try:
        return CALIBRATION_DEFAULTS[mode]
    except (KeyError, TypeError):
        raise PlanError(f"scan mode must be one of {', '.join(SCAN_MODES)}, got {mode!r}") \
            from None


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
                         sheet_edge: str = "falling", mode: str | None = None) -> Plan:
    """Captures for the scanner calibration (seed §3.4.2), per turntable angle: the target
    under ``target_light`` with the laser off, then ``sheets`` sheets spread evenly over
    ``first_sheet`` … ``last_sheet`` (default 0 … ``sheet_count`` − 1) with the light off and
    the laser on.

    With ``probe_sheets`` > 0 a probe of that many sheets per angle runs first and decides the
    range (``first_sheet``/``last_sheet`` must then be left at their defaults); it needs the
    ``target`` definition (`processing.calibration.targets.TargetDefinition.to_json`) and the
    ``sheet_edge`` (which way the glow ends on the target).

    ``mode`` ("surface"/"volume", optional) is the scan geometry the captures calibrate: no
    step depends on it, it is recorded in the session's plan so the fit stores it in the
    calibration (`processing.calibration.compatibility.session_mode`) also on a bench, whose
    camera settings do not say.
    """
    if mode is not None and mode not in SCAN_MODES:
        raise PlanError(f"parameter 'mode' must be one of {', '.join(SCAN_MODES)} or null, "
                        f"got {mode!r}")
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
