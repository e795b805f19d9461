"""Camera that replays the frames of a recorded session at a fixed frame rate.

A recorded sweep (a real bench's or the virtual rig's) played back as if the camera delivered
it live: the Space-time viewer, its live detector and the session writer then see exactly
the frame rate the setting asks for — to tune detection parameters on real data, or to
measure whether the live path keeps up with a fast camera (``ltstudio bench live``).

Like a free-running camera, frame k of the replay is exposed at k/``fps`` after the first snap
and waits in a buffer of ``buffer_frames`` until snapped: a consumer that is late now and then
gets the buffered frames at once and catches up; one that falls more than the buffer behind
loses the overwritten frames, as a real camera's driver would, and `dropped` counts them
(``fps`` = 0: every snap returns the next frame at once). With ``loop`` the replay starts
over after the last frame; without, a snap past the end raises `DeviceTimeout`.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from devices.base import BaseDevice
from devices.cameras.base import CameraSettings, crop_to_roi
from devices.errors import DeviceNotConnected, DeviceProtocolError, DeviceTimeout
from devices.protocols import Frame, FrameMetadata
from devices.validation import require_finite
from devices.worker import PacedSnapStream, WorkerThread


class ReplayCamera(CameraSettings, PacedSnapStream, BaseDevice):
    """Frames of the session folder ``url``, replayed at ``fps`` (settings: ``fps`` default
    30, ``buffer_frames`` default 8, ``loop`` default false, ``first_frame`` default 0)."""

    plugin_name = "replay-camera"
    kind = "camera"
    known_settings = frozenset({"fps", "loop", "first_frame", "buffer_frames"})

    def __init__(self, url: str = "", **settings: Any):
        super().__init__(url, **settings)
        self.fps = require_finite("fps", settings.get("fps", 30.0))
        if self.fps < 0:
            raise ValueError(f"replay-camera: fps must be ≥ 0, got {self.fps!r}")
        self.loop = settings.get("loop", False)
        if not isinstance(self.loop, bool):
            raise ValueError(f"replay-camera: loop must be true or false, got {self.loop!r}")
        first = settings.get("first_frame", 0)
        if isinstance(first, bool) or not isinstance(first, int) or first < 0:
            raise ValueError(f"replay-camera: first_frame must be an integer ≥ 0, got {first!r}")
        self.first_frame = first
        buffer = settings.get("buffer_frames", 8)
        if isinstance(buffer, bool) or not isinstance(buffer, int) or buffer < 1:
            raise ValueError(f"replay-camera: buffer_frames must be an integer ≥ 1, "
                             f"got {buffer!r}")
        self.buffer_frames = buffer
        self.dropped = 0
        self._clock0: float | None = None
        self._exposed = 0          # replay frames exposed so far (clock ticks used)
        self.folder = Path(url).expanduser()
        self._reader = None
        self._next = 0
        self._frames_out = 0
        self._lock = threading.Lock()
        self._stream = WorkerThread("replay-stream")

    # -- connection --------------------------------------------------------------------------
    def _open(self) -> None:
        from processing.io.session import SessionError, open_session

        try:
            reader = open_session(self.folder)
        except (SessionError, OSError, ValueError) as exc:
            raise DeviceNotConnected(f"replay-camera: {str(self.folder)!r} is not a readable "
                                     f"session ({exc})", port=self.url) from None
        if reader.frames_written == 0 or reader.frame_shape is None \
                or len(reader.frame_shape) != 2:
            raise DeviceNotConnected(f"replay-camera: session {str(self.folder)!r} has no "
                                     "monochrome frames to replay", port=self.url)
        if self.first_frame >= reader.frames_written:
            raise DeviceNotConnected(f"replay-camera: first_frame {self.first_frame} is past the "
                                     f"session's {reader.frames_written} frames", port=self.url)
        self._reader = reader
        self._records = reader.frame_records
        self._shape = tuple(int(s) for s in reader.frame_shape)
        self._next, self._frames_out = self.first_frame, 0
        self._clock0, self._exposed, self.dropped = None, 0, 0

    def _close(self) -> None:
        self.stop_stream()
        self._reader = None

    def identify(self) -> str:
        count = 0 if self._reader is None else self._reader.frames_written
        rate = f"{self.fps:g} frames/s" if self.fps > 0 else "as fast as asked"
        return f"Replay camera: {count} frames of {str(self.folder)!r} at {rate}"

    def state(self) -> dict[str, Any]:
        return {"connected": self.connected, "session": str(self.folder), "fps": self.fps,
                "next_frame": self._next, "frames": self._frames_out, "dropped": self.dropped,
                "sensor_shape": list(self._shape), "streaming": self.streaming}

    # -- settings ----------------------------------------------------------------------------
    # A positive exposure is accepted and reported (`CameraSettings`); the recorded frames
    # keep the exposure they were taken with.

    # -- acquisition -------------------------------------------------------------------------
    def start_stream(self, on_frame) -> None:
        """Replay into ``on_frame`` from a camera thread at ``fps`` (which must be > 0)."""
        if self.fps <= 0:
            raise ValueError("replay-camera: streaming needs fps > 0 (fps = 0 replays as fast "
                             "as snap is called)")
        super().start_stream(on_frame)

    def snap(self, timeout_s: float = 10.0) -> Frame:
        """The next recorded frame, no earlier than 1/fps after the previous one.

        Raises
        ------
        DeviceTimeout
            The replay reached the end of the session (without ``loop``).
        DeviceProtocolError
            A recorded frame cannot be read.
        """
        self._require_connected("snap")
        with self._lock:
            reader = self._reader
            if self.fps > 0:
                now = time.monotonic()
                if self._clock0 is None:
                    self._clock0 = now
                # frames exposed while nobody snapped, beyond the buffer, are lost
                behind = int((now - self._clock0) * self.fps) - self._exposed
                if behind > self.buffer_frames:
                    lost = behind - self.buffer_frames
                    self.dropped += lost
                    self._exposed += lost
                    self._next += lost
                due = self._clock0 + self._exposed / self.fps
                if due - now > timeout_s:
                    raise DeviceTimeout(f"replay-camera: next frame due in {due - now:.2f} s, "
                                        f"more than the {timeout_s} s timeout", port=self.url,
                                        command="snap")
                if due > now:
                    time.sleep(due - now)
                self._exposed += 1
            if self._next >= reader.frames_written:
                if not self.loop:
                    raise DeviceTimeout(f"replay-camera: all {reader.frames_written} frames of "
                                        f"{str(self.folder)!r} replayed", port=self.url,
                                        command="snap")
                self._next = self.first_frame + (self._next - reader.frames_written) % max(
                    1, reader.frames_written - self.first_frame)
            index, self._next = self._next, self._next + 1
            try:
                image = np.asarray(reader.read_frame(index))
            except Exception as exc:      # a damaged store: name the frame
                raise DeviceProtocolError(f"replay-camera: cannot read frame {index} of "
                                          f"{str(self.folder)!r}: {exc}", port=self.url) from None
            image = crop_to_roi(image, self._roi)
            meta = (self._records[index].get("metadata") or {}) if index < len(self._records) \
                else {}
            number, self._frames_out = self._frames_out, self._frames_out + 1
        exposure = self._exposure_s or float(meta.get("exposure_s") or 0.0)
        return Frame(image, FrameMetadata(frame_index=number, timestamp_s=time.time(),
                                          exposure_s=exposure, roi=self._roi,
                                          extra={"session": str(self.folder),
                                                 "source_frame": index}))
