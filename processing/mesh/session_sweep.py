"""One orientation's laser sweep of a session, read into a `SpaceTimeStack` (the viewer's load).

A scan session holds one sweep per turntable orientation (`session_orientations`); the viewer
shows one at a time. `load_sweep` reads that orientation's frames through the session reader
(`SessionReader.read_frames`: one range read per chunk of frames, each frame checked against
the CRC-32 of its log line), pushes them into a new stack whose live detector follows, and
returns the stack with a `Sweep` saying where the frames came from and which sheet each one is.
A frame that is missing from the store or damaged stops the load with `FrameMissing` /
`FrameDamaged` (they carry ``.frame``): a sweep with a hole is never shown as if complete.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from processing.calibration.compatibility import session_mode, session_sheet_count
from processing.io.session import SessionError, SessionReader, open_session
from processing.mesh.surface import session_orientations
from processing.spacetime import DetectionError, DetectionParams
from processing.spacetime.stack import SpaceTimeStack

#: Frames read per range read: large enough for one read per chunk file batch, small enough
#: that a cancel takes effect quickly.
CHUNK_FRAMES = 16


class SweepError(ValueError):
    """A folder that holds no usable laser sweep (the message names the folder and why)."""


@dataclass(frozen=True)
class Sweep:
    """Where a stack's frames come from: the session, the orientation and each frame's sheet.

    ``sheet_count`` is the projector's sheets per full sweep (from the session's profile; None
    when the session does not say), which a calibration's sheet index t refers to; ``mode``
    the scan mode ("surface"/"volume") the session says it was recorded in, or None.
    """

    session: Path
    orientation: int
    orientations_deg: tuple[float, ...]
    angle_rad: float
    sheets: np.ndarray                      # sheet index of each stack frame
    sheet_count: int | None = None
    mode: str | None = None


@dataclass
class LoadedSweep:
    sweep: Sweep
    stack: SpaceTimeStack


def load_sweep(session: str | Path | SessionReader, orientation: int,
               params: DetectionParams | None, *, check: Callable[[], None] = lambda: None,
               progress: Callable[[float, str], None] | None = None,
               laser_field: np.ndarray | None = None) -> LoadedSweep:
    """Read orientation ``orientation`` of a sweep session into a new stack, detecting as it goes.

    Parameters
    ----------
    session
        The session folder, or a reader of it (`processing.io.session.open_session`).
    orientation
        Index into the session's orientations (ordered as recorded).
    params
        Detection parameters of the stack's live detector (None: no detection).
    check
        Called between chunks; may raise to stop (a job's ``raise_if_cancelled``).
    progress
        ``progress(fraction, message)`` after each chunk.
    laser_field
        The calibration's per-pixel laser directions, or None (``params.laser_direction``).

    Raises
    ------
    SweepError
        Not a session, no frames, not a laser sweep, colour frames, a bad orientation, fewer
        than 3 frames.
    FrameMissing, FrameDamaged
        A frame of the orientation is missing from the store or damaged (``.frame``).
    """
    try:
        reader = session if isinstance(session, SessionReader) else open_session(session)
    except SessionError as exc:
        raise SweepError(str(exc)) from None
    folder = reader.path
    if reader.frames_written == 0 or reader.frame_shape is None:
        raise SweepError(f"{folder}: the session has no frames")
    if len(reader.frame_shape) != 2:
        raise SweepError(f"{folder}: frames of shape {reader.frame_shape} are not monochrome")
    try:
        orientations = session_orientations(reader.frame_records)
    except DetectionError as exc:
        raise SweepError(f"{folder}: {exc}") from None
    if not 0 <= orientation < len(orientations):
        raise SweepError(f"{folder}: orientation {orientation} does not exist "
                         f"({len(orientations)} in the session)")
    chosen = orientations[orientation]
    numbers = [int(n) for n in chosen.frames]
    if len(numbers) < 3:
        raise SweepError(f"{folder}: the sweep has {len(numbers)} frame(s); detection needs "
                         "at least 3")
    missing = sorted(set(numbers) & set(reader.missing_frames))
    if missing:                   # found when the session was opened: refuse before reading
        reader.read_frame(missing[0])           # raises FrameMissing naming frame and chunk
    if laser_field is not None and tuple(laser_field.shape[:2]) != tuple(reader.frame_shape):
        laser_field = None          # a calibration of another camera: the constant applies
    stack = SpaceTimeStack(len(numbers), reader.frame_shape, reader.dtype, params,
                           laser_field=laser_field)
    try:
        for start in range(0, len(numbers), CHUNK_FRAMES):
            check()
            part = numbers[start:start + CHUNK_FRAMES]
            if part == list(range(part[0], part[0] + len(part))):
                block = reader.read_frames(part[0], part[0] + len(part))
            else:                   # frames of this orientation interleaved with others
                block = np.stack([reader.read_frame(i) for i in part])
            for offset, image in enumerate(block):
                stack.add(start + offset, image)
            if progress is not None:
                progress(min(1.0, (start + len(part)) / len(numbers)),
                         f"frame {start + len(part)} of {len(numbers)}")
        stack.finish()
    except BaseException:
        stack.close()
        raise
    sweep = Sweep(Path(folder), orientation,
                  tuple(float(np.degrees(o.angle_rad)) for o in orientations),
                  chosen.angle_rad, chosen.sheets.astype(float),
                  session_sheet_count(reader.attributes), session_mode(reader.attributes))
    return LoadedSweep(sweep, stack)
