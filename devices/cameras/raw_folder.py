"""Camera that watches the folder a tethered DSLR writes to and decodes each new RAW file.

Decoding is `processing.io.raw_images.decode_raw_half_size` (the seed's ``dcraw -h``, §3.4.1,
made linear): each 2 × 2 CFA block becomes one pixel, the mean of its four photosites after
subtracting each one's black level — a half-size, linear, grayscale ``uint16`` image in raw
counts, so intensities stay proportional to light as laser-sheet detection and reflectance
measurement need.
"""
from __future__ import annotations

import os
import queue
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rawpy

from devices.base import BaseDevice
from devices.cameras.base import CameraSettings, LoopStream, Roi, crop_to_roi
from devices.errors import (DeviceDisconnected, DeviceError, DeviceNotConnected,
                            DeviceProtocolError, DeviceTimeout)
from devices.worker import WorkerThread
from devices.protocols import Frame, FrameMetadata
from devices.validation import require_finite
from processing.io.raw_images import RAW_EXTENSIONS, decode_raw_half_size, libraw_reason

DEFAULT_EXTENSIONS = RAW_EXTENSIONS


class RawFolderCamera(CameraSettings, LoopStream, BaseDevice):
    """Frames from the RAW files a tethered DSLR drops into the folder ``url``.

    Settings: ``extensions`` (default: common RAW formats), ``poll_interval_s`` (default 0.2),
    ``width``, ``height`` (expected half-size image, until the first file tells).

    Files already in the folder at `connect` are ignored. A new file is taken once its size and
    modification time are unchanged over two polls (the camera has finished writing), and
    queued; `snap` returns the oldest queued file, waiting for one if there is none. Snapping
    and streaming share the queue. Exposure is set on the camera body; `exposure_s` reports the
    EXIF exposure time of the last file.
    """

    plugin_name = "raw-folder-camera"
    kind = "camera"
    known_settings = frozenset({"extensions", "poll_interval_s", "width", "height"})

    def __init__(self, url: str = "", **settings: Any):
        super().__init__(url, **settings)
        extensions = settings.get("extensions", DEFAULT_EXTENSIONS)
        if isinstance(extensions, str):
            raise ValueError(f"raw-folder-camera: extensions must be a list, got {extensions!r}")
        self._extensions = tuple(e.lower() if e.startswith(".") else f".{e.lower()}"
                                 for e in extensions)
        self._poll_s = require_finite("poll_interval_s", settings.get("poll_interval_s", 0.2))
        if self._poll_s <= 0:
            raise ValueError(f"raw-folder-camera: poll_interval_s must be positive, "
                             f"got {self._poll_s!r}")
        self.folder = Path(url).expanduser()
        self._shape = (int(settings.get("height", 0)), int(settings.get("width", 0)))
        self._frame_index = 0
        self._files: queue.Queue[Path] = queue.Queue()
        self._folder_error: DeviceError | None = None
        self._poller = WorkerThread("raw-folder-poll")
        self._stream = WorkerThread("raw-folder-stream")
        self.last_error: DeviceError | None = None

    # -- connection --------------------------------------------------------------------------
    def _open(self) -> None:
        if not self.folder.is_dir():
            raise DeviceNotConnected(f"raw-folder-camera: folder {str(self.folder)!r} does not "
                                     "exist (is the tethering software writing there?)",
                                     port=self.url)
        present = {entry.name for entry in os.scandir(self.folder)}
        self._files, self._folder_error, self._frame_index = queue.Queue(), None, 0
        self._poller.start(self._poll_loop, present)

    def _close(self) -> None:
        self.stop_stream()
        self._poller.stop()

    def _poll_loop(self, taken: set[str]) -> None:
        candidates: dict[str, tuple[int, int]] = {}
        while not self._poller.stop_event.wait(self._poll_s):
            try:
                entries = sorted(os.scandir(self.folder), key=lambda e: e.name)
            except OSError as exc:
                self._folder_error = DeviceDisconnected(
                    f"raw-folder-camera: folder {str(self.folder)!r} became unreadable ({exc})",
                    port=self.url)
                continue
            self._folder_error = None
            for entry in entries:
                if entry.name in taken or not entry.name.lower().endswith(self._extensions):
                    continue
                try:
                    stat = entry.stat()
                except OSError:  # deleted between listing and stat
                    continue
                signature = (stat.st_size, stat.st_mtime_ns)
                if stat.st_size > 0 and candidates.get(entry.name) == signature:
                    taken.add(entry.name)
                    del candidates[entry.name]
                    self._files.put(Path(entry.path))
                else:
                    candidates[entry.name] = signature

    def identify(self) -> str:
        return f"RAW folder camera watching {str(self.folder)!r} ({', '.join(self._extensions)})"

    def state(self) -> dict[str, Any]:
        return {"connected": self.connected, "folder": str(self.folder),
                "queued_files": self._files.qsize(), "frames": self._frame_index,
                "sensor_shape": list(self._shape), "streaming": self.streaming,
                "last_error": None if self.last_error is None else str(self.last_error)}

    # -- settings ----------------------------------------------------------------------------
    # sensor_shape is the half-size image, (0, 0) until known; exposure_s the EXIF exposure
    # time of the last file (0.0 before the first or when absent).
    def _accept_exposure(self, exposure_s: float) -> float:
        """Not possible: the exposure is set on the DSLR itself."""
        raise DeviceProtocolError("raw-folder-camera: set the exposure on the camera body; it is "
                                  "read from each file's EXIF data", port=self.url,
                                  command=f"set_exposure({exposure_s!r})")

    def _accept_roi(self, roi: Roi | None) -> Roi | None:
        """A crop (x, y, width, height) in half-size pixels, once the image size is known."""
        if roi is not None and self._shape == (0, 0):
            raise ValueError("raw-folder-camera: image size unknown before the first file; "
                             "set width and height in the profile to choose an ROI earlier")
        return super()._accept_roi(roi)

    # -- acquisition -------------------------------------------------------------------------
    def snap(self, timeout_s: float = 10.0) -> Frame:
        """Decode the next new RAW file, waiting up to ``timeout_s`` for one to appear.

        Raises
        ------
        DeviceTimeout
            No new file within ``timeout_s``.
        DeviceProtocolError
            The file is not a RAW file LibRaw can decode (names the file and LibRaw's reason).
        """
        self._require_connected("snap")
        try:
            path = self._files.get(timeout=timeout_s)
        except queue.Empty:
            if self._folder_error is not None:
                raise self._folder_error from None
            raise DeviceTimeout(f"raw-folder-camera: no new RAW file "
                                f"({', '.join(self._extensions)}) appeared in "
                                f"{str(self.folder)!r} within {timeout_s} s",
                                port=self.url, command="snap") from None
        return self._decode(path)

    def _decode(self, path: Path) -> Frame:
        try:
            image, info = decode_raw_half_size(path)
            timestamp_s = path.stat().st_mtime
        except (rawpy.LibRawError, ValueError, OSError) as exc:
            reason = libraw_reason(exc) if isinstance(exc, rawpy.LibRawError) else str(exc)
            raise DeviceProtocolError(f"raw-folder-camera: cannot decode RAW file {str(path)!r}: "
                                      f"{reason}", port=self.url) from None
        self._shape = image.shape
        self._exposure_s = info["exposure_s"]
        roi = self._roi
        if roi is not None:
            x, y, width, height = roi
            if x + width > image.shape[1] or y + height > image.shape[0]:
                raise DeviceProtocolError(f"raw-folder-camera: ROI {roi} does not fit "
                                          f"{str(path)!r} ({image.shape[1]}×{image.shape[0]})",
                                          port=self.url)
        image = crop_to_roi(image, roi)
        index, self._frame_index = self._frame_index, self._frame_index + 1
        meta = FrameMetadata(frame_index=index, timestamp_s=timestamp_s,
                             exposure_s=self._exposure_s, roi=roi,
                             extra={"file": str(path), **info})
        return Frame(image, meta)

    def _stream_loop(self, on_frame: Callable[[Frame], None],
                     on_error: Callable[[DeviceError], None] | None) -> None:
        """Decode every new file; a file that cannot be decoded is logged and passed to
        ``on_error``, and the stream goes on with the next file."""
        while not self._stream.stop_event.is_set():
            try:
                path = self._files.get(timeout=min(self._poll_s, 0.1))
            except queue.Empty:
                continue
            try:
                frame = self._decode(path)
            except DeviceError as exc:
                self.last_error = exc
                self._frame_failed(exc, on_error, "going on with the next file")
                continue
            self._deliver(on_frame, frame)
