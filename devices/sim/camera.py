"""Simulated camera of the virtual rig, rendering a test pattern of the scene.

The pattern (until the rig issue brings the physically based renderer, behind the same
`render_frame`): a faint grid on a dim background; when the laser is on, a bright vertical
stripe (the light sheet), slightly curved like a sheet refracted at the tank wall, whose column
follows ``t / sheet_count``; and a dark elliptic "object" whose position and width follow the
turntable angle and which hides the stripe where it stands.

Determinism: a frame's noise is drawn from ``numpy.random.default_rng([seed, frame_seed])``,
where ``seed`` is the camera setting and ``frame_seed`` is, by default, the frame index (0 for
the first frame after `SimCamera.connect`). ``set_frame_seed(n)`` makes the next frame use
``n`` (and the following ones n + 1, …). The same scene state, settings and frame seed give a
bit-identical image, so an acquisition resumed after a crash can reproduce its frames.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from devices.worker import WorkerThread
from devices.protocols import Frame, FrameMetadata
from devices.sim.scene import SceneDevice, SceneSnapshot
from devices.validation import require_finite, validate_roi

log = logging.getLogger(__name__)

SUPPORTED_BIT_DEPTHS = (12, 14)
REFERENCE_EXPOSURE_S = 0.01
FULL_WELL_E = 20000.0
READ_NOISE_E = 3.0
# Collected electrons at the reference exposure.
SHEET_PEAK_E = 12000.0
BACKGROUND_E = 300.0
GRID_LINE_E = 300.0
OBJECT_E = 60.0
SHEET_SIGMA_PX = 2.0
GRID_SPACING_PX = 32


@dataclass(frozen=True)
class _PixelGrids:
    """Per-shape constants: pixel coordinates and the static background, computed once."""

    columns: np.ndarray        # (1, cols) float32 pixel column
    rows_norm: np.ndarray      # (rows, 1) float32 row / rows
    background_e: np.ndarray   # (rows, cols) float32 electrons at the reference exposure


@lru_cache(maxsize=8)
def _pixel_grids(rows: int, cols: int) -> _PixelGrids:
    columns = np.arange(cols, dtype=np.float32)[np.newaxis, :]
    rows_norm = (np.arange(rows, dtype=np.float32) / rows)[:, np.newaxis]
    on_grid = ((np.arange(rows) % GRID_SPACING_PX == 0)[:, np.newaxis]
               | (np.arange(cols) % GRID_SPACING_PX == 0)[np.newaxis, :])
    background = np.where(on_grid, BACKGROUND_E + GRID_LINE_E, BACKGROUND_E).astype(np.float32)
    background.setflags(write=False)
    return _PixelGrids(columns, rows_norm, background)


def sheet_column_px(sheet: float, sheet_count: int, row_norm: np.ndarray | float,
                    cols: int) -> np.ndarray | float:
    """Column of the sheet stripe's centre at normalised row(s) ``row_norm`` (0 top, 1 bottom)."""
    straight = 0.1 + 0.8 * sheet / sheet_count
    return cols * (straight + 0.08 * (row_norm - 0.5) ** 2)


def object_ellipse(turntable_angle_rad: float, rows: int, cols: int) -> tuple[float, ...]:
    """(centre column, centre row, half width, half height) in pixels of the dark object."""
    centre_col = cols * (0.5 + 0.12 * math.sin(turntable_angle_rad))
    half_width = cols * 0.09 * (1.0 + 0.35 * math.cos(2.0 * turntable_angle_rad))
    return centre_col, rows * 0.55, half_width, rows * 0.22


def render_frame(snapshot: SceneSnapshot, shape: tuple[int, int], exposure_s: float,
                 frame_seed: int, *, bit_depth: int = 12, seed: int = 0) -> np.ndarray:
    """Render the full sensor image of ``snapshot`` as a ``uint16`` (rows, cols) array.

    Parameters
    ----------
    snapshot
        Scene state at the moment of exposure.
    shape
        (rows, cols) of the sensor.
    exposure_s
        Exposure time; the collected signal is proportional to it.
    frame_seed, seed
        Seed the noise: ``default_rng([seed, frame_seed])`` (both non-negative integers).
    bit_depth
        ADC bits; values run from the black level ``2**(bit_depth - 6)`` to ``2**bit_depth - 1``.
    """
    rows, cols = shape
    grids = _pixel_grids(rows, cols)
    scale = np.float32(exposure_s / REFERENCE_EXPOSURE_S)
    electrons = grids.background_e * scale
    centre_col, centre_row, half_width, half_height = object_ellipse(
        snapshot.turntable_angle_rad, rows, cols)
    inside_object = (((grids.columns - centre_col) / half_width) ** 2
                     + ((grids.rows_norm * rows - centre_row) / half_height) ** 2) < 1.0
    if snapshot.laser_on:
        stripe_col = sheet_column_px(snapshot.sheet, snapshot.sheet_count, grids.rows_norm, cols)
        offset = (grids.columns - stripe_col.astype(np.float32)) / np.float32(SHEET_SIGMA_PX)
        electrons = electrons + np.float32(SHEET_PEAK_E) * scale * np.exp(-0.5 * offset * offset)
    electrons = np.where(inside_object, np.float32(OBJECT_E) * scale, electrons)
    rng = np.random.default_rng([seed, frame_seed])
    noise = rng.standard_normal((rows, cols), dtype=np.float32)
    electrons += np.sqrt(electrons + np.float32(READ_NOISE_E ** 2)) * noise
    full_scale = 2 ** bit_depth - 1
    counts = electrons * np.float32(full_scale / FULL_WELL_E) + np.float32(black_level(bit_depth))
    return np.clip(np.rint(counts), 0, full_scale).astype(np.uint16)


def black_level(bit_depth: int) -> int:
    """Dark offset of the simulated ADC, in counts."""
    return 2 ** (bit_depth - 6)


class SimCamera(SceneDevice):
    """Simulated camera of the virtual rig.

    Settings: ``width``, ``height`` (sensor, default 640 × 480), ``bit_depth`` (12 or 14),
    ``exposure_s`` (default 0.01), ``roi`` ([x, y, width, height] or absent), ``seed`` (noise,
    default 0), ``fps`` (streaming rate, default 30).
    """

    plugin_name = "sim-camera"
    kind = "camera"
    known_settings = frozenset({"width", "height", "bit_depth", "exposure_s", "roi", "seed", "fps"})

    def __init__(self, url: str = "sim://rig", **settings: Any):
        super().__init__(url, **settings)
        width, height = int(settings.get("width", 640)), int(settings.get("height", 480))
        if width < 1 or height < 1:
            raise ValueError(f"sim-camera: width and height must be positive, "
                             f"got {width}×{height}")
        self._shape = (height, width)
        self.bit_depth = int(settings.get("bit_depth", 12))
        if self.bit_depth not in SUPPORTED_BIT_DEPTHS:
            raise ValueError(f"sim-camera: bit_depth must be one of {SUPPORTED_BIT_DEPTHS}, "
                             f"got {self.bit_depth!r}")
        self.seed = int(settings.get("seed", 0))
        self.fps = require_finite("sim-camera fps", settings.get("fps", 30.0))
        if self.fps <= 0:
            raise ValueError(f"sim-camera: fps must be positive, got {self.fps!r}")
        self._lock = threading.Lock()
        self._exposure_s = 0.01
        self.set_exposure(settings.get("exposure_s", 0.01))
        self._roi: tuple[int, int, int, int] | None = None
        self.set_roi(settings.get("roi"))
        self._frame_index = 0
        self._next_frame_seed = 0
        self._stream = WorkerThread("sim-camera-stream")

    # -- settings ----------------------------------------------------------------------------
    @property
    def sensor_shape(self) -> tuple[int, int]:
        return self._shape

    @property
    def exposure_s(self) -> float:
        return self._exposure_s

    def set_exposure(self, exposure_s: float) -> None:
        exposure = require_finite("exposure_s", exposure_s)
        if not 0.0 < exposure <= 60.0:
            raise ValueError(f"exposure_s must be in (0, 60] s, got {exposure_s!r}")
        with self._lock:
            self._exposure_s = exposure

    @property
    def roi(self) -> tuple[int, int, int, int] | None:
        return self._roi

    def set_roi(self, roi: tuple[int, int, int, int] | None) -> None:
        checked = validate_roi(roi, self._shape)
        with self._lock:
            self._roi = checked

    def set_frame_seed(self, frame_seed: int) -> None:
        """Seed the noise of the next frame with ``frame_seed`` (the following get +1, +2, …)."""
        if int(frame_seed) < 0:
            raise ValueError(f"frame_seed must be non-negative, got {frame_seed!r}")
        with self._lock:
            self._next_frame_seed = int(frame_seed)

    # -- connection --------------------------------------------------------------------------
    def _open(self) -> None:
        self._attach_scene()
        with self._lock:
            self._frame_index = 0
            self._next_frame_seed = 0

    def _close(self) -> None:
        self.stop_stream()
        super()._close()

    def identify(self) -> str:
        rows, cols = self._shape
        return f"Simulated camera {cols}×{rows}, {self.bit_depth}-bit ({self.url})"

    def state(self) -> dict[str, Any]:
        return {"connected": self.connected, "exposure_s": self._exposure_s,
                "roi": list(self._roi) if self._roi else None, "frames": self._frame_index,
                "streaming": self.streaming}

    def self_test(self) -> dict[str, Any]:
        frame = self.snap()
        return {"identify": self.identify(), "state": self.state(),
                "frame_shape": list(frame.image.shape), "frame_mean": float(frame.image.mean())}

    # -- acquisition -------------------------------------------------------------------------
    def snap(self, timeout_s: float = 10.0) -> Frame:
        """Render one frame of the scene as it is now (rendering never waits for ``timeout_s``)."""
        self._require_connected("snap")
        with self._lock:
            index, frame_seed = self._frame_index, self._next_frame_seed
            self._frame_index += 1
            self._next_frame_seed += 1
            exposure_s, roi = self._exposure_s, self._roi
        snapshot = self.scene.snapshot()
        image = render_frame(snapshot, self._shape, exposure_s, frame_seed,
                             bit_depth=self.bit_depth, seed=self.seed)
        if roi is not None:
            x, y, width, height = roi
            image = np.ascontiguousarray(image[y:y + height, x:x + width])
        meta = FrameMetadata(
            frame_index=index, timestamp_s=time.time(), exposure_s=exposure_s, roi=roi,
            extra={"sheet": snapshot.sheet, "turntable_angle_rad": snapshot.turntable_angle_rad,
                   "laser_on": snapshot.laser_on, "frame_seed": frame_seed,
                   "bit_depth": self.bit_depth})
        return Frame(image, meta)

    @property
    def streaming(self) -> bool:
        return self._stream.running

    def start_stream(self, on_frame: Callable[[Frame], None]) -> None:
        """Call ``on_frame`` from a camera thread at ``fps`` frames per second."""
        self._require_connected("start_stream")
        if self.streaming:
            raise RuntimeError("sim-camera is already streaming; call stop_stream() first")
        self._stream.start(self._stream_loop, on_frame)

    def stop_stream(self) -> None:
        self._stream.stop()

    def _stream_loop(self, on_frame: Callable[[Frame], None]) -> None:
        period = 1.0 / self.fps
        deadline = time.monotonic()
        while not self._stream.stop_event.is_set():
            try:
                on_frame(self.snap())
            except Exception:  # a failing consumer must not kill the camera thread silently
                log.exception("sim-camera: frame callback failed")
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                self._stream.stop_event.wait(delay)
            else:
                deadline = time.monotonic()  # fell behind: carry on at the rate, no burst
