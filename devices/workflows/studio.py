"""What the studio's workflows share: the current calibration and who streams each camera.

`StudioState` is the one owner of the current scanner calibration — a calibration accepted in
the wizard is the one the space-time viewer triangulates with — and of the camera streams:
`CameraStreams` gives the camera to one live view at a time (a new live view takes it over from
another tab, whose view is told), and to a running plan before any live view (a live view is
refused while a plan owns the camera, with the plan's name). Models subscribe to its signals;
they are emitted on the thread that made the change, so Qt views connect through a GUI-thread
bridge.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from devices.manager import DeviceManager
from devices.workflows.events import Signal

log = logging.getLogger(__name__)

VIRTUAL_RIG = "virtual-rig"


class StreamBusy(RuntimeError):
    """The camera is in use by a plan; a live view has to wait until it ends."""


def capabilities(device: Any) -> frozenset[str]:
    """What a device declares it can do (``capabilities`` class attribute; none by default)."""
    return frozenset(getattr(device, "capabilities", ()) or ())


def virtual_rig_scene(manager: DeviceManager):
    """The virtual rig's scene when the connected camera is the rig's, else ``None``."""
    if not manager.available("camera"):
        return None
    camera = manager.device("camera")
    return camera.scene if VIRTUAL_RIG in capabilities(camera) else None


@dataclass(frozen=True)
class CurrentCalibration:
    """The studio's current scanner calibration: its file and the loaded calibration."""

    path: Path
    calibration: Any          # processing.calibration.calibration_file.ScannerCalibration

    @property
    def name(self) -> str:
        return self.path.name


class CameraStreams:
    """Arbitrates each camera role between live views and plans.

    ``changed(role, owner)`` fires whenever a role's owner changes (``None``: free);
    ``taken(role, previous_owner, new_owner)`` tells a live view that another took its camera.
    """

    def __init__(self, manager: DeviceManager):
        self.manager = manager
        self.changed = Signal("streams.changed")
        self.taken = Signal("streams.taken")
        self._lock = threading.RLock()
        self._live: dict[str, str] = {}        # role → owner of the live stream
        self._plans: dict[str, str] = {}       # role → name of the plan using it

    def owner(self, role: str = "camera") -> str | None:
        with self._lock:
            return self._plans.get(role) or self._live.get(role)

    def live_owner(self, role: str = "camera") -> str | None:
        with self._lock:
            return self._live.get(role)

    def start_live(self, owner: str, on_frame: Callable[[Any], None], *,
                   role: str = "camera") -> None:
        """Stream ``role`` to ``on_frame`` for ``owner`` (blocking: call it from a job).

        Another owner's live stream is stopped first (it gets ``taken``).

        Raises
        ------
        StreamBusy
            A plan uses the camera.
        DeviceError
            The camera is not connected or cannot stream.
        """
        with self._lock:
            plan = self._plans.get(role)
            if plan is not None:
                raise StreamBusy(f"the {role.replace('_', ' ')} is in use by {plan}; "
                                 "the live view can start when it ends")
            camera = self.manager.device(role)
            previous = self._live.get(role)
            if previous is not None:
                camera.stop_stream()
                del self._live[role]
                self.taken.emit(role, previous, owner)
            elif getattr(camera, "streaming", False):
                camera.stop_stream()        # a stream nobody owns any more
            camera.start_stream(on_frame)
            self._live[role] = owner
        self.changed.emit(role, owner)

    def stop_live(self, owner: str, *, role: str = "camera") -> bool:
        """Stop ``owner``'s live stream of ``role`` (blocking); False if it had none."""
        with self._lock:
            if self._live.get(role) != owner:
                return False
            del self._live[role]
            try:
                if self.manager.available(role):
                    self.manager.device(role).stop_stream()
            finally:
                pass
        self.changed.emit(role, None)
        return True

    @contextmanager
    def claimed(self, plan_name: str, roles: tuple[str, ...] = ("camera",)) -> Iterator[None]:
        """Give ``roles`` to a plan for the block: their live streams are stopped first (their
        owners get ``taken``) and no live view starts until the block ends."""
        with self._lock:
            for role in roles:
                if role in self._plans:
                    raise StreamBusy(f"the {role.replace('_', ' ')} is in use by "
                                     f"{self._plans[role]}")
            for role in roles:
                previous = self._live.pop(role, None)
                if previous is not None:
                    if self.manager.available(role):
                        self.manager.device(role).stop_stream()
                    self.taken.emit(role, previous, plan_name)
                self._plans[role] = plan_name
        for role in roles:
            self.changed.emit(role, plan_name)
        try:
            yield
        finally:
            with self._lock:
                for role in roles:
                    self._plans.pop(role, None)
            for role in roles:
                self.changed.emit(role, None)


class StudioState:
    """The state every workflow shares (one per studio window, or per headless session)."""

    def __init__(self, manager: DeviceManager):
        self.manager = manager
        self.streams = CameraStreams(manager)
        self.calibration_changed = Signal("studio.calibration_changed")
        self._calibration: CurrentCalibration | None = None
        self._lock = threading.Lock()

    @property
    def calibration(self) -> CurrentCalibration | None:
        with self._lock:
            return self._calibration

    def set_calibration(self, path: str | Path | None, calibration: Any = None) -> None:
        """Make ``path`` the current calibration (``calibration``: already loaded, e.g. just
        saved by the wizard; else it is loaded here — call from a job). ``None`` clears it.

        Raises
        ------
        CalibrationError
            The file is not a usable calibration (the current one stays).
        """
        if path is None:
            current = None
        else:
            if calibration is None:
                from processing.calibration.calibration_file import load_calibration

                calibration = load_calibration(path)
            current = CurrentCalibration(Path(path), calibration)
        with self._lock:
            self._calibration = current
        self.calibration_changed.emit(current)

    @property
    def virtual_rig(self):
        """The virtual rig's scene if the camera is the rig's (else ``None``)."""
        return virtual_rig_scene(self.manager)

    def session_profile(self) -> dict[str, Any]:
        """The device profile as a session stores it; on the virtual rig with the scene as it
        is now (the mounted object or target) in the camera's settings, so a resumed session
        renders the same scene."""
        mapping = self.manager.profile.session_mapping()
        scene = self.virtual_rig
        if scene is not None and "camera" in mapping:
            mapping["camera"].pop("target", None)
            mapping["camera"].update(scene.setup().camera_settings())
        return mapping
