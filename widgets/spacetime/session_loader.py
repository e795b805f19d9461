"""Qt-free work of the viewer that runs in background tasks: loading a session's sweep into a
`SpaceTimeStack` chunk-wise from its Zarr store, checking a calibration against it, and
triangulating a depth map to world points."""
from __future__ import annotations

import threading

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from processing.spacetime import DetectionParams
from widgets.spacetime.stack import SpaceTimeStack

CHUNK_FRAMES = 16


class ViewerError(ValueError):
    """A session or calibration the viewer cannot use (message for the user)."""


@dataclass
class LoadedSweep:
    session: Path
    sheets: np.ndarray                  # sheet index of each stack frame
    angle_rad: float
    orientations: list[float] = field(default_factory=list)    # degrees, all of the session
    stack: SpaceTimeStack | None = None


def load_sweep(folder, orientation: int, params: DetectionParams, *,
               check: Callable[[], None] = lambda: None,
               progress: Callable[[float, str], None] | None = None,
               on_stack: Callable[[SpaceTimeStack], None] | None = None,
               laser_field: np.ndarray | None = None) -> LoadedSweep:
    """Read orientation ``orientation`` of a sweep session into a new stack, detecting as it goes.

    ``check()`` runs between chunks and may raise to stop. ``on_stack`` gets the stack as soon as it is allocated (the display can show it filling).

    Raises
    ------
    ViewerError
        Not a session, no frames, not a laser sweep, colour frames, a bad orientation.
    """
    import zarr

    from processing.io.session import FRAMES_NAME, SessionError, open_session
    from processing.mesh.surface import session_orientations
    from processing.spacetime import DetectionError

    try:
        reader = open_session(folder)
    except SessionError as exc:
        raise ViewerError(str(exc)) from None
    if reader.frames_written == 0 or reader.frame_shape is None:
        raise ViewerError(f"{folder}: the session has no frames")
    if len(reader.frame_shape) != 2:
        raise ViewerError(f"{folder}: frames of shape {reader.frame_shape} are not monochrome")
    try:
        orientations = session_orientations(reader.frame_records)
    except DetectionError as exc:
        raise ViewerError(f"{folder}: {exc}") from None
    if not 0 <= orientation < len(orientations):
        raise ViewerError(f"{folder}: orientation {orientation} does not exist "
                          f"({len(orientations)} in the session)")
    chosen = orientations[orientation]
    frames = zarr.open_array(Path(reader.path) / FRAMES_NAME, mode="r")
    numbers = chosen.frames
    if laser_field is not None and tuple(laser_field.shape[:2]) != tuple(reader.frame_shape):
        laser_field = None          # a calibration of another camera: the constant applies
    stack = SpaceTimeStack(len(numbers), reader.frame_shape, frames.dtype, params,
                           laser_field=laser_field)
    if on_stack is not None:
        on_stack(stack)
    try:
        contiguous = np.all(np.diff(numbers) == 1)
        for start in range(0, len(numbers), CHUNK_FRAMES):
            check()
            part = numbers[start:start + CHUNK_FRAMES]
            block = (np.asarray(frames[int(part[0]):int(part[-1]) + 1]) if contiguous
                     else np.stack([np.asarray(frames[int(i)]) for i in part]))
            for offset, image in enumerate(block):
                stack.add(start + offset, image)
            if progress is not None:
                progress(min(1.0, (start + len(part)) / len(numbers)),
                         f"frame {start + len(part)} of {len(numbers)}")
        if stack.count < 3:
            raise ViewerError(f"{folder}: the sweep has {stack.count} frame(s); detection "
                              "needs at least 3")
        stack.finish()
    except BaseException:
        stack.close()
        raise
    return LoadedSweep(Path(reader.path), chosen.sheets.astype(float), chosen.angle_rad,
                       [float(np.degrees(o.angle_rad)) for o in orientations], stack)


def check_calibration(path, shape: tuple[int, int] | None) -> str | None:
    """None if the calibration file loads and fits frames of ``shape`` (V, U); else why not."""
    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.errors import CalibrationError

    try:
        calibration = _cached_calibration(str(path), load_calibration)
    except (CalibrationError, OSError, ValueError) as exc:
        return f"calibration unusable: {exc}"
    if shape is not None and tuple(calibration.rays.shape) != tuple(shape):
        ch, cw = calibration.rays.shape
        return (f"the calibration {Path(path).name} is for a {cw}×{ch} camera but the frames "
                f"are {shape[1]}×{shape[0]}: choose the calibration of this camera")
    return None


def calibration_laser_field(path, shape: tuple[int, int] | None) -> np.ndarray | None:
    """The calibration's per-pixel laser directions if it is usable for frames of ``shape``."""
    from processing.calibration.calibration_file import load_calibration

    if not path or check_calibration(path, shape) is not None:
        return None
    return _cached_calibration(str(path), load_calibration).laser_direction


_CACHE: dict[str, tuple[float, object]] = {}
_CACHE_LOCK = threading.Lock()       # the GUI thread and sweep/loader threads read it


def _cached_calibration(path: str, loader):
    mtime = Path(path).stat().st_mtime
    with _CACHE_LOCK:
        cached = _CACHE.get(path)
        if cached is None or cached[0] != mtime:
            _CACHE.clear()
            _CACHE[path] = (mtime, loader(path))
        return _CACHE[path][1]


def triangulate_depth(path, depth: np.ndarray, sheets: np.ndarray,
                      angle_rad: float) -> np.ndarray:
    """(N, 3) object-frame points (mm) of the finite depth values, through the calibration."""
    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.triangulation import FrameTriangulator
    from processing.mesh.merge import to_object_frame
    from processing.mesh.surface import frames_to_sheets

    message = check_calibration(path, depth.shape)
    if message is not None:
        raise ViewerError(message)
    calibration = _cached_calibration(str(path), load_calibration)
    triangulator = FrameTriangulator(calibration.rays, calibration.sheets,
                                     calibration.volume_bounds_mm)
    points = triangulator(frames_to_sheets(depth, sheets))
    good = np.isfinite(points).all(axis=2)
    return to_object_frame(points[good], angle_rad)
