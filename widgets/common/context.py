"""What every tab gets from the studio: devices, tasks, notifications, settings.

The app builds one `StudioContext` and hands it to each tab; a tab started on its own builds
one from the virtual profile (`build_context`). Widgets never import ``app``.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from PySide6.QtCore import QObject, QSettings, Signal

from devices.errors import DeviceError
from devices.manager import DeviceManager
from devices.profile import DeviceProfile, load_profile
from devices.registry import PluginInfo, discover
from devices.workflows.studio import StudioState
from widgets.common.jobs import TaskJobs
from widgets.common.notifications import Notifier
from widgets.common.tasks import Task, TaskManager

log = logging.getLogger(__name__)

SETTINGS_ORGANISATION = "LightTransportStudio"
SESSIONS_SETTING = "sessions/folder"
SETTINGS_APPLICATION = "ltstudio"


def studio_settings() -> QSettings:
    """The studio's settings store (an INI file in the user's config folder)."""
    return QSettings(QSettings.IniFormat, QSettings.UserScope, SETTINGS_ORGANISATION,
                     SETTINGS_APPLICATION)


class DeviceController(QObject):
    """GUI side of the `DeviceManager`: connects roles in background tasks and signals changes."""

    changed = Signal(str)              # role whose state changed ("" = all)

    def __init__(self, manager: DeviceManager, tasks: TaskManager, notifier: Notifier,
                 parent: QObject | None = None):
        super().__init__(parent)
        self.manager, self.tasks, self.notifier = manager, tasks, notifier

    @property
    def profile(self) -> DeviceProfile:
        return self.manager.profile

    def slot(self, role: str):
        return self.manager.slots[role]

    def connect_all(self) -> Task:
        """Connect every configured role, one background task for all of them."""
        for slot in self.manager.slots.values():
            if slot.config is not None:
                slot.state = "connecting"
        self.changed.emit("")
        return self.tasks.submit(self._connect_all_roles, name="Connect devices",
                                 cancellable=False, on_yield=self.changed.emit,
                                 on_return=self._report_connections)

    def _connect_all_roles(self):
        for role, slot in self.manager.slots.items():
            if slot.config is not None:
                self.manager.connect(role)
                yield role

    def _report_connections(self, _result=None) -> None:
        failed = [s for s in self.manager.slots.values() if s.state == "error"]
        for slot in failed:
            self.notifier.error(f"{slot.role}: {slot.error}", source="devices")
        self.changed.emit("")

    def reconnect(self, role: str) -> Task:
        self.manager.slots[role].state = "connecting"
        self.changed.emit(role)

        def reconnect_role():
            slot = self.manager.connect(role)
            if slot.state == "error":
                raise DeviceError(f"{role} did not reconnect: {slot.error}")
            return slot

        return self.tasks.submit(reconnect_role, name=f"Reconnect {role}", cancellable=False,
                                 on_return=lambda _s: self._connected(role),
                                 on_error=lambda *_: self.changed.emit(role))

    def _connected(self, role: str) -> None:
        self.notifier.info(f"{role} connected: {self.manager.slots[role].identity}",
                           source="devices")
        self.changed.emit(role)

    def self_test(self, role: str) -> Task:
        device = self.manager.device(role)
        return self.tasks.submit(device.self_test, name=f"Check {role}",
                                 on_return=lambda r: self.notifier.info(
                                     f"{role} self-test ok: {r}", source="devices"),
                                 on_error=lambda exc, _tb: self._failed(role, exc))

    def report_failure(self, role: str, error: BaseException) -> None:
        """A device failed while in use (e.g. cable pulled): mark it and tell the user."""
        self.manager.mark_failed(role, error)
        self.changed.emit(role)

    def _failed(self, role: str, error: BaseException) -> None:
        self.report_failure(role, error)

    def close_all(self) -> None:
        """Close every device (called at shutdown, after tasks have stopped)."""
        self.manager.close_all()


@dataclass
class StudioContext:
    devices: DeviceController
    tasks: TaskManager
    notifier: Notifier
    settings: QSettings
    plugins: dict[str, PluginInfo]
    studio: StudioState = None       # shared calibration and camera streams (built by default)
    jobs: TaskJobs = None            # the workflow models' background work, as tasks

    def __post_init__(self) -> None:
        if self.studio is None:
            self.studio = StudioState(self.devices.manager)
        if self.jobs is None:
            self.jobs = TaskJobs(self)

    @property
    def sessions_folder(self) -> str | None:
        """The sessions folder the user chose (setting ``sessions/folder``), if any."""
        value = self.settings.value(SESSIONS_SETTING)
        return str(value) if value else None

    def shutdown(self, timeout_s: float = 10.0) -> bool:
        ok = self.tasks.shutdown(timeout_s)
        self.devices.close_all()
        self.notifier.remove_log_handler()
        return ok


def build_context(profile: DeviceProfile | str | Path | None = None,
                  parent: QObject | None = None) -> StudioContext:
    """A context on ``profile`` (default: the virtual rig). Devices are not connected yet."""
    from resources import VIRTUAL_PROFILE

    if profile is None:
        profile = VIRTUAL_PROFILE
    if not isinstance(profile, DeviceProfile):
        profile = load_profile(profile)
    notifier = Notifier(parent)
    notifier.install_log_handler()
    tasks = TaskManager(parent)
    tasks.task_failed.connect(lambda task, exc, tb: notifier.error(
        f"{task.name} failed: {type(exc).__name__}: {exc}", details=tb, source="tasks"))
    devices = DeviceController(DeviceManager(profile), tasks, notifier, parent)
    return StudioContext(devices=devices, tasks=tasks, notifier=notifier,
                         settings=studio_settings(), plugins=discover())
