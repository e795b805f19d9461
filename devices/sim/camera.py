"""Simulated camera of the virtual rig: frames rendered by the physical FIRS renderer.

A frame shows what the rig scene holds at the moment of exposure — the mounted object or
calibration target at the turntable angle, the laser sheet at the galvo angle (when the laser
is on), room light (when the light selector's ``room`` source is on) — rendered by
`processing.rig.render.RigRenderer` (refraction at the tank wall, shadows, Beer–Lambert,
fluorescence, optional artifacts) with Poisson shot noise, read noise and 12/14-bit
quantisation.

Scene settings (the rig configuration, stored with a session's profile so that a resumed
session renders the same scene): ``rig`` (rig TOML file path or inline table, default
``resources/rigs/default.toml``), ``object`` (built-in shape name or mesh file), ``size_mm``,
``mode`` ("surface" or "volume"), ``artifacts`` (list), ``target`` ("dots"/"chessboard":
the calibration target is mounted instead of the object), ``inclusions`` (count of the
``needles`` artifact's inclusion spheres) and ``index_mismatch`` (volume mode: the fluorescence
refracts at the object, `processing.rig.scene.SceneSetup`). They are applied to the scene at
`SimCamera.connect`.

Determinism: a frame's noise is drawn from ``numpy.random.default_rng([seed, frame_seed])``,
where ``seed`` is the camera setting and ``frame_seed`` is, by default, the frame index (0 for
the first frame after `SimCamera.connect`). ``set_frame_seed(n)`` makes the next frame use
``n`` (and the following ones n + 1, …). The same scene state, settings and frame seed give a
bit-identical image, so an acquisition resumed after a crash can reproduce its frames.

The first frame at a new turntable angle waits while the renderer precomputes that angle
(seconds, minutes on a loaded machine); `SimCamera.activity` says so, with progress
(the camera declares ``"reports-activity"``, see `devices.protocols.REPORTS_ACTIVITY`).
"""
from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from devices.cameras.base import crop_to_roi
from devices.protocols import REPORTS_ACTIVITY, Frame, FrameMetadata
from devices.sim.scene import SceneSnapshot, setup_from_settings
from devices.sim.seeded_camera import SeededSceneCamera
from processing.optics.sensor import SUPPORTED_BIT_DEPTHS, SensorModel
from processing.rig.render import existing_shared_renderer, shared_renderer

log = logging.getLogger(__name__)

ROOM_LIGHT_SOURCE = "room"
SCENE_SETTINGS = frozenset({"rig", "object", "size_mm", "mode", "artifacts", "target",
                            "inclusions", "index_mismatch"})


def render_frame(snapshot: SceneSnapshot, shape: tuple[int, int], exposure_s: float,
                 frame_seed: int, *, bit_depth: int = 12, seed: int = 0) -> np.ndarray:
    """Render the full sensor image of ``snapshot`` as a ``uint16`` (rows, cols) array.

    Parameters
    ----------
    snapshot
        Scene state at the moment of exposure (its ``setup`` is what is in the tank).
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
    renderer = shared_renderer(snapshot.setup, cols, rows)
    sensor = SensorModel(bit_depth=bit_depth, full_well_e=renderer.sensor.full_well_e,
                         read_noise_e=renderer.sensor.read_noise_e)
    rng = np.random.default_rng([seed, frame_seed])
    return renderer.frame(snapshot.turntable_angle_rad, snapshot.galvo_angle_rad, rng,
                          laser_on=snapshot.laser_on,
                          room_light=snapshot.light_source == ROOM_LIGHT_SOURCE,
                          exposure_s=exposure_s, sensor=sensor)


def black_level(bit_depth: int) -> int:
    """Dark offset of the simulated ADC, in counts."""
    return SensorModel(bit_depth=bit_depth).black_dn


class SimCamera(SeededSceneCamera):
    """Simulated camera of the virtual rig.

    Settings: ``width``, ``height`` (sensor, default 640 × 480), ``bit_depth`` (12 or 14),
    ``exposure_s`` (default 0.01), ``roi`` ([x, y, width, height] or absent), ``seed`` (noise
    and particle positions, default 0), ``fps`` (streaming rate, default 30), and the scene
    settings of the module docstring.
    """

    plugin_name = "sim-camera"
    kind = "camera"
    #: the virtual rig's camera: its scene can be configured, its noise seeded per frame, and
    #: it says what a frame waits for (the renderer preparing an angle)
    capabilities = frozenset({"virtual-rig", "seeded-frames", REPORTS_ACTIVITY})
    known_settings = frozenset({"width", "height", "bit_depth", "exposure_s", "roi", "seed",
                                "fps"}) | SCENE_SETTINGS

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
        self._configure_frames(settings, fps=30.0, exposure_s=0.01)
        self._setup = setup_from_settings(
            {k: v for k, v in settings.items() if k in SCENE_SETTINGS}, seed=self.seed)
        self._rendering = 0                   # snaps rendering now (stream and plan threads)

    # -- connection --------------------------------------------------------------------------
    def _open(self) -> None:
        self._attach_scene().configure(self._setup)
        with self._lock:
            self._restart_frames()

    def identify(self) -> str:
        rows, cols = self._shape
        return f"Simulated camera {cols}×{rows}, {self.bit_depth}-bit ({self.url})"

    # -- acquisition -------------------------------------------------------------------------
    def snap(self, timeout_s: float = 10.0) -> Frame:
        """Render one frame of the scene as it is now (rendering never waits for ``timeout_s``)."""
        self._require_connected("snap")
        index, frame_seed, exposure_s, roi = self._next_frame()
        snapshot = self.scene.snapshot()
        with self._lock:
            self._rendering += 1
        try:
            image = render_frame(snapshot, self._shape, exposure_s, frame_seed,
                                 bit_depth=self.bit_depth, seed=self.seed)
        finally:
            with self._lock:
                self._rendering -= 1
        image = crop_to_roi(image, roi)
        meta = FrameMetadata(
            frame_index=index, timestamp_s=time.time(), exposure_s=exposure_s, roi=roi,
            extra={"sheet": snapshot.sheet, "turntable_angle_rad": snapshot.turntable_angle_rad,
                   "galvo_angle_rad": snapshot.galvo_angle_rad,
                   "laser_on": snapshot.laser_on, "frame_seed": frame_seed,
                   "bit_depth": self.bit_depth, "object": snapshot.object_name})
        return Frame(image, meta)

    def activity(self) -> tuple[str, float | None] | None:
        """What the next frame waits for, e.g. ("the virtual rig is preparing the 180° view",
        0.45) — the renderer of the scene's current setup precomputing a turntable angle — or
        ``None``. Never waits (a display may ask on its GUI thread)."""
        scene = self._scene                     # None once closed (by any thread)
        if scene is None:
            return None
        rows, cols = self._shape
        renderer = existing_shared_renderer(scene.snapshot().setup, cols, rows)
        busy = renderer.activity() if renderer is not None else None
        if busy is not None:
            what, fraction = busy
            return f"the virtual rig is {what}", fraction
        with self._lock:
            rendering = self._rendering > 0
        if rendering and renderer is None:      # the renderer of a new scene is being built
            return "the virtual rig is setting up the camera's viewing rays", None
        return None
