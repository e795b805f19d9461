"""The captures a scanner calibration is fitted from, grouped by turntable orientation.

`OrientationCaptures` holds one orientation's frames: the target image (laser off, lit), the
sheet images on the target (laser on) and an optional background. `group_captures` groups
capture records (``{"frame": i, "metadata": {...}}``) into them, for a recorded session
(`read_session_captures`, `load_session_captures`: plan ``calibration_captures``) as for an
in-memory run (the sheet-range probe).

Frames are grouped by their step-log metadata: ``role`` (``target``, ``sheet``, optionally
``background``: laser off under the sheet frames' light), ``angle_index``, ``angle_rad`` and
``sheet``. The target definition is the session plan's ``target`` (written by the
calibration wizard), else the simulated rig's target from the ground truth, else the caller
must name one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from processing.calibration.errors import CalibrationError
from processing.calibration.laser import rig_from_profile
from processing.calibration.targets import TargetDefinition, definition_from_rig_target


@dataclass(frozen=True)
class OrientationCaptures:
    """The captures of one target orientation.

    ``sheets`` maps the sheet index t to its frame; ``background`` is an optional laser-off
    frame under the sheet frames' light (subtracted before the edge search).
    """

    angle_rad: float
    target_image: np.ndarray
    sheets: dict[float, np.ndarray]
    background: np.ndarray | None = None
    label: str = ""

    @property
    def name(self) -> str:
        return self.label or f"orientation {math.degrees(self.angle_rad):g}°"


@dataclass
class SessionCaptures:
    """A recorded session's captures and what the session says about them."""

    captures: list[OrientationCaptures]
    target: TargetDefinition | None
    full_scale: float | None
    resolution: tuple[int, int]           # (width, height) of the frames
    ground_truth: dict[str, Any] | None
    frames: dict[str, list[int]]          # orientation name → frame indices used
    sheet_count: int | None = None        # sheets of a full sweep (the plan's sheet_count)
    rig: dict[str, Any] | None = None     # the rig description the profile names (nominal)
    skipped: list[int] = field(default_factory=list)   # missing/damaged frames left out
    mode: str | None = None               # scan mode recorded ("surface"/"volume"), if known


def session_target(attributes: dict[str, Any]) -> TargetDefinition | None:
    """The target a session says it recorded (plan ``target`` or ground-truth rig target)."""
    plan = attributes.get("plan") or {}
    if isinstance(plan.get("target"), dict):
        return TargetDefinition.from_mapping(plan["target"], "session plan target")
    truth = attributes.get("ground_truth") or {}
    setup_target = (truth.get("setup") or {}).get("target")
    if isinstance(setup_target, dict):
        return definition_from_rig_target(setup_target)
    return None


class DamagedCaptures(CalibrationError):
    """A capture frame of the session is missing from its store or damaged."""


def read_session_captures(reader, *, skip_damaged: bool = False) -> SessionCaptures:
    """Group a session's frames into `OrientationCaptures` (``reader``: a SessionReader).

    A missing or damaged frame is refused with its index, or with ``skip_damaged`` left out
    (listed in ``SessionCaptures.skipped``).

    Raises
    ------
    CalibrationError
        No frames, no target frame, a missing or damaged frame, frames whose resolution differs
        from the camera's in the stored profile.
    """
    from processing.calibration.compatibility import session_mode
    from processing.io.session import FrameError

    skipped = reader.bad_frames() if skip_damaged else []
    records = [r for r in reader.frame_records if r["frame"] not in set(skipped)]
    if not records:
        raise CalibrationError(f"{reader.path}: the session has no frames")
    shape = reader.frame_shape
    height, width = int(shape[0]), int(shape[1])
    camera = (reader.attributes.get("profile") or {}).get("camera") or {}
    if "width" in camera and "height" in camera:
        expected = (int(camera["width"]), int(camera["height"]))
        if expected != (width, height):
            raise CalibrationError(f"{reader.path}: frames are {width}×{height} but the "
                                   f"session's camera is {expected[0]}×{expected[1]}: "
                                   "mismatched resolution")
    try:
        captures, used, bit_depth = group_captures(records, reader.read_frame, str(reader.path))
    except FrameError as exc:
        raise DamagedCaptures(str(exc)) from None
    full_scale = float(2 ** int(bit_depth) - 1) if bit_depth else None
    target = session_target(reader.attributes)
    params = (reader.attributes.get("plan") or {}).get("params") or {}
    sheet_count = params.get("sheet_count")
    return SessionCaptures(captures, target, full_scale, (width, height),
                           reader.attributes.get("ground_truth"), used,
                           int(sheet_count) if isinstance(sheet_count, int) else None,
                           rig_from_profile(reader.attributes.get("profile")), skipped,
                           session_mode(reader.attributes))


def load_session_captures(session: str | Path, *, skip_damaged: bool = False
                          ) -> SessionCaptures:
    """`SessionCaptures` of a session folder; one-line `CalibrationError` when unreadable."""
    from processing.io.session import SessionError, open_session  # Zarr only when needed

    try:
        reader = open_session(session)
    except (SessionError, OSError, ValueError) as exc:
        raise CalibrationError(f"{session}: not a readable session: {exc}") from None
    return read_session_captures(reader, skip_damaged=skip_damaged)


def group_captures(records: list[dict[str, Any]], read_frame, source: str = "captures"
                   ) -> tuple[list[OrientationCaptures], dict[str, list[int]], int | None]:
    """Group capture records (``{"frame": i, "metadata": {...}}``) into `OrientationCaptures`.

    ``read_frame(i)`` returns frame ``i``. Used for sessions and for in-memory runs (the
    sheet-range probe). Returns the captures, the frames used per orientation and the bit
    depth the camera reported (or None).
    """
    groups: dict[int, dict[str, Any]] = {}
    bit_depth = None
    for record in records:
        meta = record.get("metadata") or {}
        role = meta.get("role")
        if role not in ("target", "sheet", "background"):
            continue
        index = int(meta.get("angle_index", 0))
        group = groups.setdefault(index, {"angle": meta.get("angle_rad"), "target": None,
                                          "sheets": {}, "background": None, "frames": []})
        if group["angle"] is None:
            group["angle"] = meta.get("angle_rad")
        extra = meta.get("camera_extra") or {}
        bit_depth = extra.get("bit_depth", bit_depth)
        frame = int(record["frame"])
        group["frames"].append(frame)
        if role == "target":
            group["target"] = frame
        elif role == "background":
            group["background"] = frame
        else:
            sheet = meta.get("sheet", extra.get("sheet"))
            if sheet is None:
                raise CalibrationError(f"{source}: frame {frame} is a sheet capture "
                                       "without a sheet index")
            group["sheets"][float(sheet)] = frame
    if not groups:
        raise CalibrationError(f"{source}: no calibration captures (frames with role "
                               "target/sheet): record it with the calibration_captures plan")
    captures, used = [], {}
    for index in sorted(groups):
        group = groups[index]
        angle = group["angle"]
        if angle is None:
            raise CalibrationError(f"{source}: orientation {index} has no turntable angle")
        name = f"orientation {math.degrees(float(angle)):g}°"
        if group["target"] is None:
            raise CalibrationError(f"{source}: {name} has no target frame (laser off)")
        captures.append(OrientationCaptures(
            float(angle), np.asarray(read_frame(group["target"])),
            {t: np.asarray(read_frame(f)) for t, f in group["sheets"].items()},
            None if group["background"] is None
            else np.asarray(read_frame(group["background"])), name))
        used[name] = group["frames"]
    return captures, used, bit_depth
