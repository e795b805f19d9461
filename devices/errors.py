"""Typed device errors. Each names the port, the command and the reply where there is one."""
from __future__ import annotations

from processing.cancellation import Cancelled


class DeviceError(Exception):
    """Base of all device errors.

    Parameters
    ----------
    message
        What went wrong, in words a technician understands.
    port
        Connection URL or port path of the device.
    command
        The command that was sent when the error happened (or ``None``).
    reply
        The raw reply received (or ``None``).
    """

    def __init__(self, message: str, *, port: str | None = None,
                 command: str | bytes | None = None, reply: str | bytes | None = None):
        self.message = message
        self.port = port
        self.command = command
        self.reply = reply
        super().__init__(self._format())

    def _format(self) -> str:
        parts = [self.message]
        if self.port is not None:
            parts.append(f"port {self.port}")
        if self.command is not None:
            parts.append(f"command {self.command!r}")
        if self.reply is not None:
            parts.append(f"reply {self.reply!r}")
        return "; ".join(parts)


class DeviceTimeout(DeviceError):
    """The device did not answer in time."""


class DeviceProtocolError(DeviceError):
    """The device answered something the protocol does not allow, or reported an error."""


class DeviceDisconnected(DeviceError):
    """The connection is gone (cable pulled, port closed, device powered off)."""


class DeviceNotConnected(DeviceError):
    """An operation was asked of a device that is not connected."""


class DeviceCancelled(DeviceError, Cancelled):
    """A slow operation was cancelled before it finished."""


class PluginError(Exception):
    """A plugin could not be found, imported or created."""


class ProfileError(Exception):
    """A device profile is malformed; the message names the file, the field and what was expected."""
