"""Which laser sheets cross the calibration target: the sheet range from a coarse probe.

The calibration sheets must hit the target at every orientation, or they are wasted (a sheet
that passes beside the target leaves no curve to fit). Before the calibration captures, a
coarse probe — the target image and a few sheets spread over the whole sweep, per
orientation — shows where the sheets meet the target: `probe_sheet_range` finds each probe
sheet's edge on the detected target region (the same detector as the fit) and returns the
range from the first to the last probe sheet seen clearly at any orientation (the target
face moves in depth between orientations, so the sheets crossing it shift; the sheet model
joins them in t). It uses only the images, so it works the same on the virtual rig and on a
real bench.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from processing.calibration.captures import OrientationCaptures, group_captures
from processing.calibration.dots import image_quality
from processing.calibration.errors import CalibrationError
from processing.calibration.rays import region_mask
from processing.calibration.scanner_fit import detect_target_grid
from processing.calibration.sheets import SHEET_EDGES, detect_sheet_edge
from processing.calibration.targets import TargetDefinition

#: A probe sheet counts as crossing the target when its edge is found in at least this
#: fraction of the target region's image rows, away from the region's left and right borders.
MIN_ROW_FRACTION = 0.5
BORDER_MARGIN_PX = 4.0


@dataclass
class SheetRange:
    """The sheets to calibrate with, and the evidence.

    ``ranges`` holds, per orientation (in capture order), the first and last probe sheet seen
    crossing the target there: the calibration spreads each orientation's sheets over its own
    range, so every sheet it captures crosses the target. ``first`` … ``last`` (inclusive) is
    their union.
    """

    first: int
    last: int
    hits: dict[str, list[int]] = field(default_factory=dict)      # orientation → probe sheets
    probed: list[int] = field(default_factory=list)
    ranges: list[tuple[int, int]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"first_sheet": self.first, "last_sheet": self.last, "probed": list(self.probed),
                "hits": {k: list(v) for k, v in self.hits.items()},
                "ranges": [list(r) for r in self.ranges]}


def probe_sheets(sheet_count: int, probes: int) -> list[int]:
    """``probes`` sheet indices spread evenly over 0 … ``sheet_count`` − 1."""
    if sheet_count < 1 or probes < 2:
        raise CalibrationError(f"probe needs sheet_count ≥ 1 and probes ≥ 2, got "
                               f"{sheet_count} and {probes}")
    probes = min(probes, sheet_count)
    return sorted({round(k * (sheet_count - 1) / (probes - 1)) for k in range(probes)})


def sheet_crosses_target(image: np.ndarray, region: np.ndarray, *, edge: str = "falling",
                         background: np.ndarray | None = None,
                         min_row_fraction: float = MIN_ROW_FRACTION,
                         border_margin_px: float = BORDER_MARGIN_PX) -> bool:
    """Whether the sheet's edge runs across the target region (not only along its border)."""
    try:
        curve = detect_sheet_edge(image, region, edge=edge, background=background)
    except CalibrationError:
        return False
    rows = np.flatnonzero(region.any(axis=1))
    if len(curve) < min_row_fraction * len(rows):
        return False
    v = np.clip(np.round(curve[:, 1]).astype(int), 0, region.shape[0] - 1)
    u = curve[:, 0]
    inside = np.zeros(len(v), bool)
    for i, (row, col) in enumerate(zip(v, u)):
        columns = np.flatnonzero(region[row])
        if len(columns):
            inside[i] = columns[0] + border_margin_px <= col <= columns[-1] - border_margin_px
    return bool(inside.mean() >= 0.5) and inside.sum() >= min_row_fraction * len(rows)


def probe_sheet_range(probes: Sequence[OrientationCaptures], target: TargetDefinition, *,
                      sheet_count: int, full_scale: float | None = None,
                      sheet_edge: str = "falling", sheets_needed: int = 4) -> SheetRange:
    """The range of sheets crossing the target at every orientation, from probe captures.

    Parameters
    ----------
    probes
        Per orientation: the target image and probe sheet images (`probe_sheets`).
    target
        The target definition (for the grid detection).
    sheet_count
        Sheets of a full sweep (the result is clipped to 0 … ``sheet_count`` − 1).
    full_scale
        Saturation value of the camera.
    sheet_edge
        Which way the glow ends on the target (`sheets.detect_sheet_edge`).
    sheets_needed
        The range must hold at least this many sheets.

    Returns
    -------
    SheetRange
        From the first to the last probe sheet seen crossing the target at any orientation.

    Raises
    ------
    CalibrationError
        The target is not found at an orientation, or fewer than two probe sheets cross it at
        some orientation (with what was seen where).
    """
    if sheet_edge not in SHEET_EDGES:
        raise CalibrationError(f"sheet_edge must be one of {', '.join(SHEET_EDGES)}, not "
                               f"{sheet_edge!r}")
    if not probes:
        raise CalibrationError("no probe captures")
    hits: dict[str, list[int]] = {}
    probed: set[int] = set()
    for capture in probes:
        grid = detect_target_grid(capture.target_image, target, full_scale=full_scale)
        if not grid.found:
            raise CalibrationError(f"{capture.name}: target not found: {grid.reason}")
        region = region_mask(grid.points.reshape(-1, 2), np.asarray(capture.target_image).shape,
                             grid_shape=grid.points.shape[:2])
        seen = []
        for t, image in sorted(capture.sheets.items()):
            probed.add(int(t))
            if image_quality(np.asarray(image), full_scale=full_scale).saturated_fraction > 0.02:
                continue
            if sheet_crosses_target(image, region, edge=sheet_edge,
                                    background=capture.background):
                seen.append(int(t))
        hits[capture.name] = seen
    if any(len(seen) < 2 for seen in hits.values()):
        summary = "; ".join(f"{name}: {', '.join(map(str, s)) or 'none'}"
                            for name, s in hits.items())
        raise CalibrationError(f"the laser sheets do not cross the target at every orientation "
                               f"(probe sheets seen: {summary}); centre the target on the "
                               "turntable, check the laser, or give the sheet range by hand")
    ranges = [(max(min(seen), 0), min(max(seen), sheet_count - 1)) for seen in hits.values()]
    for (name, _seen), (low, high) in zip(hits.items(), ranges):
        if high - low + 1 < sheets_needed:
            raise CalibrationError(f"{name}: only sheets {low} … {high} cross the target "
                                   f"(need ≥ {sheets_needed}); use more sheets in the sweep "
                                   "or a larger target")
    first, last = min(r[0] for r in ranges), max(r[1] for r in ranges)
    if last - first + 1 < sheets_needed:
        raise CalibrationError(f"only sheets {first} … {last} cross the target at every "
                               f"orientation (need ≥ {sheets_needed}); use more sheets in the "
                               "sweep or a larger target")
    return SheetRange(first, last, hits, sorted(probed), ranges)


def describe_range(result: SheetRange) -> str:
    """One line: the range and the probe evidence."""
    parts = [f"{name}: {len(s)} of {len(result.probed)}" + (
        f", sheets {r[0]} … {r[1]}" if r else "")
        for (name, s), r in zip(result.hits.items(),
                                result.ranges or [None] * len(result.hits))]
    return (f"sheets {result.first} … {result.last} cross the target (probe sheets seen — "
            + "; ".join(parts) + ")")


def probe_range_from_frames(images: Sequence[np.ndarray], metadata: Sequence[dict[str, Any]],
                            target: TargetDefinition, *, sheet_count: int,
                            sheet_edge: str = "falling", sheets_needed: int = 4) -> SheetRange:
    """`probe_sheet_range` on the frames of an in-memory probe run (`processing.io.memory`).

    ``metadata`` are the runner's per-frame metadata of a ``calibration_captures`` plan.
    """
    records = [{"frame": i, "metadata": m} for i, m in enumerate(metadata)]
    captures, _, bit_depth = group_captures(records, lambda i: images[i], "sheet probe")
    full_scale = float(2 ** int(bit_depth) - 1) if bit_depth else None
    return probe_sheet_range(captures, target, sheet_count=sheet_count, full_scale=full_scale,
                             sheet_edge=sheet_edge, sheets_needed=sheets_needed)
