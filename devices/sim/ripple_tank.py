"""Virtual ripple tank: the simulated audio drives a height field the spot camera sees.

The tank of a ``sim://`` scene takes its drive from the `SimAudioOut` of the same URL — the very
samples a sound card would have played. Each channel drives one actuator; the actuator response
(a driven damped oscillator, the ``[simulation]`` table of an actuator profile: peak near 20 Hz
for the tank, §5.5.1) turns drive into wave amplitude, the dispersion relation gives the wave
number, and the height field h(x, y, t) = Σ a_j sin(k_j·x − ω_j·t + φ_j) + Σ b_j sin(k_j·y − …)
(Eq. A.19) has at the laser spot the slopes ∂h/∂x (left channel) and ∂h/∂y (right channel).
`SimSpotCamera` sees a laser beam reflected there onto a screen: a long exposure shows the
time-averaged trajectory of the spot (Fig. 5.10–5.12), which is what the actuator
characterisation plan measures.
"""
from __future__ import annotations

import logging
import math
import threading
import time
import weakref
from typing import Any

import numpy as np

from devices.cameras.base import CameraSettings, crop_to_roi
from devices.protocols import Frame, FrameMetadata
from devices.sim.scene import RigScene, SceneDevice, get_scene
from devices.validation import require_finite
from devices.worker import PacedSnapStream, WorkerThread
from processing.waves.actuators import ActuatorProfileError, ResonanceModel, load_actuator
from processing.waves.physics import wave_number
from processing.waves.synthesis import reflection_angles

log = logging.getLogger(__name__)


def drive_to_slopes(drive: np.ndarray, samplerate: float, *, response: ResonanceModel,
                    depth_m: float, lowest_hz: float = 1.0) -> np.ndarray:
    """Surface slopes at the spot for a drive signal (frames × channels), per channel.

    Linear, time-invariant: slope spectrum = drive spectrum · H(f)·G(f)·k(f)·(−i), with H the
    oscillator's complex response normalised to |H| = 1 at its peak gain. Computed by FFT over
    the whole window (circular): callers discard the first and last `settle_time_s` of it.
    """
    x = np.asarray(drive, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"drive must be (frames, channels), got shape {x.shape}")
    spectrum = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(x.shape[0], 1.0 / samplerate)
    usable = f >= lowest_hz
    r = f[usable] / response.resonance_hz
    phase = (1 - r ** 2 - 1j * r / response.quality)
    phase = np.conj(phase) / np.abs(phase)       # unit-magnitude oscillator phase
    transfer = np.zeros(len(f), dtype=complex)
    transfer[usable] = (response.gain(f[usable]) * wave_number(f[usable], depth_m=depth_m)
                        * phase * -1j)
    return np.fft.irfft(spectrum * transfer[:, None], n=x.shape[0], axis=0)


def settle_time_s(response: ResonanceModel) -> float:
    """Time for the oscillator's transient to decay to < 1e-3: ≈ 7·Q/(π·f₀), at least 50 ms."""
    return max(0.05, 7 * response.quality / (math.pi * response.resonance_hz))


class RippleTank:
    """The water surface of one scene; its drive is the attached audio output's recent output."""

    def __init__(self) -> None:
        self._source: Any = None
        self._lock = threading.Lock()

    def attach(self, audio: Any) -> None:
        with self._lock:
            self._source = audio

    def detach(self, audio: Any) -> None:
        with self._lock:
            if self._source is audio:
                self._source = None

    @property
    def source(self) -> Any:
        return self._source

    def recent_drive(self, frames: int, channels: int = 2) -> tuple[np.ndarray, float]:
        """The last ``frames`` drive frames (zeros before the stream started) and the rate."""
        with self._lock:
            source = self._source
        if source is None or not source.connected:
            return np.zeros((frames, channels)), 48000.0
        rate = float(source.samplerate)
        frames = min(frames, source.history_frames)
        samples = source.recent_samples(frames).astype(float)
        if len(samples) < frames:
            samples = np.vstack([np.zeros((frames - len(samples), samples.shape[1])), samples])
        if samples.shape[1] < channels:
            samples = np.hstack([samples, np.zeros((frames, channels - samples.shape[1]))])
        return samples[:, :channels], rate


_tanks: "weakref.WeakKeyDictionary[RigScene, RippleTank]" = weakref.WeakKeyDictionary()
_tanks_lock = threading.Lock()


def get_tank(url: str) -> RippleTank:
    """The ripple tank of the scene ``url`` names (a fresh scene has a fresh tank)."""
    scene = get_scene(url)
    with _tanks_lock:
        tank = _tanks.get(scene)
        if tank is None:
            tank = _tanks[scene] = RippleTank()
        return tank


class SimSpotCamera(CameraSettings, PacedSnapStream, SceneDevice):
    """Camera looking at a screen that catches a laser beam reflected off the ripple tank.

    Settings: ``width``, ``height`` (default 320 × 240), ``exposure_s`` (default 0.2),
    ``actuator`` (profile key or path whose ``[simulation]`` table is the true response,
    default ``tank``), ``screen_distance_mm`` (500), ``pixel_mm`` (screen mm per pixel, 2),
    ``spot_sigma_px`` (1.5), ``seed`` (noise, 0), ``fps`` (10), ``roi``.
    """

    plugin_name = "sim-spot-camera"
    kind = "camera"
    known_settings = frozenset({"width", "height", "exposure_s", "actuator",
                                "screen_distance_mm", "pixel_mm", "spot_sigma_px", "seed",
                                "fps", "roi"})
    bit_depth = 12
    black_level = 64

    def __init__(self, url: str = "sim://ripple-tank", **settings: Any):
        super().__init__(url, **settings)
        width, height = int(settings.get("width", 320)), int(settings.get("height", 240))
        if width < 8 or height < 8:
            raise ValueError(f"sim-spot-camera: width and height must be ≥ 8, got {width}×{height}")
        self._shape = (height, width)
        self.actuator_name = str(settings.get("actuator", "tank"))
        self.screen_distance_mm = require_finite("screen_distance_mm",
                                                 settings.get("screen_distance_mm", 500.0))
        self.pixel_mm = require_finite("pixel_mm", settings.get("pixel_mm", 2.0))
        self.spot_sigma_px = require_finite("spot_sigma_px", settings.get("spot_sigma_px", 1.5))
        self.fps = require_finite("fps", settings.get("fps", 10.0))
        if min(self.screen_distance_mm, self.pixel_mm, self.spot_sigma_px, self.fps) <= 0:
            raise ValueError("sim-spot-camera: screen_distance_mm, pixel_mm, spot_sigma_px and "
                             "fps must be positive")
        self.seed = int(settings.get("seed", 0))
        self._lock = threading.Lock()
        self.set_exposure(settings.get("exposure_s", 0.2))
        self.set_roi(settings.get("roi"))
        self._frame_index = 0
        self._tank: RippleTank | None = None
        self._response: ResonanceModel | None = None
        self._depth_m = 0.01
        self._stream = WorkerThread("sim-spot-camera-stream")

    def _open(self) -> None:
        self._attach_scene()
        try:
            actuator = load_actuator(self.actuator_name)
        except ActuatorProfileError as exc:
            from devices.errors import DeviceNotConnected
            raise DeviceNotConnected(f"sim-spot-camera: {exc}", port=self.url) from None
        if actuator.simulation is None:
            from devices.errors import DeviceNotConnected
            raise DeviceNotConnected(f"sim-spot-camera: actuator {self.actuator_name!r} has no "
                                     "[simulation] table to simulate", port=self.url)
        self._response, self._depth_m = actuator.simulation, actuator.water_depth_m
        self._tank = get_tank(self.url)
        self._frame_index = 0

    def _close(self) -> None:
        self.stop_stream()
        self._tank = None
        super()._close()

    # -- settings ----------------------------------------------------------------------------
    def _accept_exposure(self, exposure_s: float) -> float:
        exposure = require_finite("exposure_s", exposure_s)
        if not 0.001 <= exposure <= 1.0:
            raise ValueError(f"exposure_s must be within 0.001 … 1 s (the drive history), "
                             f"got {exposure_s!r}")
        return exposure

    @property
    def geometry(self) -> dict[str, float]:
        """What turns a spot position into a reflection angle (stored with every frame)."""
        return {"screen_distance_mm": self.screen_distance_mm, "pixel_mm": self.pixel_mm,
                "spot_sigma_px": self.spot_sigma_px}

    def identify(self) -> str:
        rows, cols = self._shape
        return (f"Simulated laser-spot camera {cols}×{rows} on ripple tank "
                f"{self.actuator_name!r} ({self.url})")

    def state(self) -> dict[str, Any]:
        return {"connected": self.connected, **self._settings_state(),
                "frames": self._frame_index, "streaming": self.streaming,
                "driven": bool(self._tank and self._tank.source)}

    def self_test(self) -> dict[str, Any]:
        frame = self.snap()
        return {"identify": self.identify(), "state": self.state(),
                "frame_shape": list(frame.image.shape), "frame_max": int(frame.image.max())}

    # -- acquisition -------------------------------------------------------------------------
    def spot_angles(self, exposure_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Reflection angles (δ_x, δ_y) of the beam over the last ``exposure_s`` of drive."""
        self._require_connected("spot_angles")
        margin = settle_time_s(self._response)
        rate = 48000.0 if self._tank.source is None else float(self._tank.source.samplerate)
        frames = int(round((exposure_s + 2 * margin) * rate))
        drive, rate = self._tank.recent_drive(frames)
        slopes = drive_to_slopes(drive, rate, response=self._response, depth_m=self._depth_m)
        skip = int(round(margin * rate))
        seen = slopes[skip:len(slopes) - skip]
        step = max(len(seen) // 20000, 1)           # 20 000 spot positions are plenty
        return reflection_angles(seen[::step, 0], seen[::step, 1])

    def snap(self, timeout_s: float = 10.0) -> Frame:
        """The time-averaged spot over the last exposure (rendering never waits)."""
        self._require_connected("snap")
        with self._lock:
            index = self._frame_index
            self._frame_index += 1
        exposure, roi = self._exposure_s, self._roi
        delta_x, delta_y = self.spot_angles(exposure)
        image = self._render(delta_x, delta_y, exposure, index)
        image = crop_to_roi(image, roi)
        meta = FrameMetadata(frame_index=index, timestamp_s=time.time(), exposure_s=exposure,
                             roi=roi, extra={**self.geometry, "bit_depth": self.bit_depth,
                                             "driven": self._tank.source is not None})
        return Frame(image, meta)

    def _render(self, delta_x: np.ndarray, delta_y: np.ndarray, exposure_s: float,
                index: int) -> np.ndarray:
        from scipy.ndimage import gaussian_filter

        rows, cols = self._shape
        u = cols / 2 + self.screen_distance_mm * np.tan(delta_x) / self.pixel_mm
        v = rows / 2 - self.screen_distance_mm * np.tan(delta_y) / self.pixel_mm
        hist, _, _ = np.histogram2d(v, u, bins=(rows, cols), range=((0, rows), (0, cols)))
        energy = 3.0e5 * exposure_s / 0.2           # counts of the whole spot per exposure
        image = gaussian_filter(hist * (energy / max(len(u), 1)), self.spot_sigma_px)
        rng = np.random.default_rng((self.seed, index))
        image += self.black_level + rng.normal(0.0, 2.0, image.shape)
        return np.clip(np.rint(image), 0, 2 ** self.bit_depth - 1).astype(np.uint16)
