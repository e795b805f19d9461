"""Shared plumbing for device plugins (connection bookkeeping, default self-test)."""
from __future__ import annotations

from typing import Any, ClassVar

from devices.errors import DeviceNotConnected
from devices.validation import reject_unknown_settings


class BaseDevice:
    """Minimal base: keeps the URL and settings, tracks the connection, offers a context manager.

    Subclasses set ``plugin_name`` and ``kind`` and implement ``_open``/``_close``. A subclass
    that lists its profile settings in ``known_settings`` refuses any other setting (a typo in
    a profile) with a `ValueError` at construction; None accepts any.
    """

    plugin_name: ClassVar[str] = ""
    kind: ClassVar[str] = ""
    known_settings: ClassVar[frozenset[str] | None] = None

    def __init__(self, url: str = "", **settings: Any):
        if self.known_settings is not None:
            reject_unknown_settings(self.plugin_name, settings, self.known_settings)
        self.url = url
        self.settings = dict(settings)
        self._connected = False

    @property
    def connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        if not self._connected:
            self._open()
            self._connected = True

    def close(self) -> None:
        if self._connected:
            self._connected = False
            self._close()

    def _open(self) -> None:  # pragma: no cover - overridden
        pass

    def _close(self) -> None:  # pragma: no cover - overridden
        pass

    def _require_connected(self, what: str = "operation") -> None:
        if not self._connected:
            raise DeviceNotConnected(f"{self.plugin_name}: {what} needs a connected device",
                                     port=self.url)

    def identify(self) -> str:
        return self.plugin_name

    def state(self) -> dict[str, Any]:
        return {"connected": self._connected}

    def self_test(self) -> dict[str, Any]:
        return {"identify": self.identify(), "state": self.state()}

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(url={self.url!r})"
