"""The studio's devices: one slot per role, built from a profile, connected on request.

Qt-free and thread-safe; the GUI calls it from worker tasks, never from the GUI thread.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

from devices.errors import DeviceError, PluginError
from devices.profile import ROLES, DeviceProfile, RoleConfig
from devices.registry import get_plugin


@dataclass
class DeviceSlot:
    """A role of the profile: its configuration, its device (once created) and its state."""

    role: str
    config: RoleConfig | None
    device: Any = None
    state: str = "not configured"   # not configured | disconnected | connecting | connected | error
    error: str | None = None
    identity: str | None = None
    lock: threading.RLock = field(default_factory=threading.RLock, repr=False)

    def to_json(self) -> dict[str, Any]:
        return {"role": self.role,
                "plugin": self.config.plugin if self.config else None,
                "url": self.config.url if self.config else None,
                "state": self.state, "error": self.error, "identity": self.identity}


class DeviceManager:
    """Creates, connects and closes the devices of a profile."""

    def __init__(self, profile: DeviceProfile):
        self.profile = profile
        self.slots: dict[str, DeviceSlot] = {}
        for role in ROLES:
            config = profile.roles.get(role)
            self.slots[role] = DeviceSlot(role, config,
                                          state="disconnected" if config else "not configured")

    def device(self, role: str):
        """The connected device of ``role``, or raise `DeviceError` saying why there is none."""
        slot = self.slots[role]
        if slot.state != "connected":
            reason = slot.error or slot.state
            raise DeviceError(f"{role} is not available ({reason})",
                              port=slot.config.url if slot.config else None)
        return slot.device

    def available(self, role: str) -> bool:
        return self.slots[role].state == "connected"

    def connect(self, role: str) -> DeviceSlot:
        """(Re)connect one role; errors are kept in the slot, not raised."""
        slot = self.slots[role]
        if slot.config is None:
            return slot
        with slot.lock:
            if slot.device is not None:
                try:
                    slot.device.close()
                except Exception:  # a broken device must not stop a reconnect
                    pass
                slot.device = None
            slot.state, slot.error, slot.identity = "connecting", None, None
            try:
                plugin = get_plugin(slot.config.plugin)
                if plugin.kind is not None and role not in plugin.roles:
                    raise PluginError(f"plugin {plugin.name!r} is a {plugin.kind}; "
                                      f"it cannot fill role {role!r}")
                device = plugin.create(slot.config.url, **slot.config.settings)
                device.connect()
                slot.device = device
                slot.identity = device.identify()
                slot.state = "connected"
            except (DeviceError, PluginError, OSError, ValueError, TypeError) as exc:
                slot.state, slot.error = "error", f"{type(exc).__name__}: {exc}"
        return slot

    def connect_all(self) -> dict[str, DeviceSlot]:
        for role in ROLES:
            self.connect(role)
        return self.slots

    def disconnect(self, role: str) -> None:
        slot = self.slots[role]
        with slot.lock:
            if slot.device is not None:
                try:
                    slot.device.close()
                finally:
                    slot.device = None
                    slot.state = "disconnected"

    def close_all(self) -> None:
        for role in ROLES:
            if self.slots[role].config is not None:
                self.disconnect(role)

    def mark_failed(self, role: str, error: BaseException) -> None:
        """Record that a device failed during use (e.g. a cable pulled mid-move)."""
        slot = self.slots[role]
        slot.state, slot.error = "error", f"{type(error).__name__}: {error}"

    def devices(self) -> dict[str, Any]:
        """Connected devices by role."""
        return {r: s.device for r, s in self.slots.items() if s.state == "connected"}
