"""Simulated tunable filter (liquid-crystal or filter wheel) of the virtual rig."""
from __future__ import annotations

import threading
from typing import Any

from devices.errors import DeviceCancelled
from devices.sim.scene import SceneDevice, part_name
from devices.validation import require_finite
from devices.status import Status


class SimFilter(SceneDevice):
    """Tunable band-pass filter; tuning takes ``settle_s`` seconds.

    Settings: ``min_nm``, ``max_nm`` (default 400 … 720) and ``settle_s`` (default 0.05). The
    filter's wavelength is written to its scene under the URL's part name
    (``sim://rig/light-filter`` → scene ``sim://rig``, filter ``light-filter``). It starts at
    ``min_nm``. A new `set_wavelength` while settling replaces the pending one, whose status
    finishes with `DeviceCancelled`.
    """

    plugin_name = "sim-filter"
    kind = "tunable_filter"
    known_settings = frozenset({"min_nm", "max_nm", "settle_s"})

    def __init__(self, url: str = "sim://rig/filter", **settings: Any):
        super().__init__(url, **settings)
        self._min_nm = require_finite("min_nm", settings.get("min_nm", 400.0))
        self._max_nm = require_finite("max_nm", settings.get("max_nm", 720.0))
        if not self._min_nm < self._max_nm:
            raise ValueError(f"sim-filter: min_nm must be below max_nm, got "
                             f"{self._min_nm!r} … {self._max_nm!r}")
        self._settle_s = require_finite("settle_s", settings.get("settle_s", 0.05))
        if self._settle_s < 0:
            raise ValueError(f"sim-filter: settle_s must be ≥ 0, got {self._settle_s!r}")
        self._name = part_name(url)
        self._wavelength_nm = self._min_nm
        self._lock = threading.Lock()
        self._pending: tuple[Status, threading.Event] | None = None
        self._settle_thread: threading.Thread | None = None

    def _open(self) -> None:
        scene = self._attach_scene()
        known = scene.filter_wavelength_nm(self._name)
        if known is not None and self._min_nm <= known <= self._max_nm:
            self._wavelength_nm = known
        scene.set_filter_wavelength(self._name, self._wavelength_nm)

    def _close(self) -> None:
        self._end_pending(DeviceCancelled("filter closed while settling", port=self.url))
        self._join_settle_thread()
        super()._close()

    @property
    def wavelength_nm(self) -> float:
        """The wavelength last set (nm); its status tells when the filter has settled."""
        return self._wavelength_nm

    @property
    def wavelength_range_nm(self) -> tuple[float, float]:
        return (self._min_nm, self._max_nm)

    @property
    def settling(self) -> bool:
        return self._pending is not None

    def set_wavelength(self, wavelength_nm: float) -> Status:
        """Tune to ``wavelength_nm``; the status finishes once the filter has settled."""
        self._require_connected("set_wavelength")
        wavelength = require_finite("wavelength_nm", wavelength_nm)
        if not self._min_nm <= wavelength <= self._max_nm:
            raise ValueError(f"wavelength {wavelength_nm!r} nm is outside the filter range "
                             f"{self._min_nm:g} … {self._max_nm:g} nm")
        description = f"filter {self._name} to {wavelength:g} nm"
        self._end_pending(DeviceCancelled(f"{description}: replaced by a new wavelength",
                                          port=self.url))
        self._join_settle_thread()
        self._wavelength_nm = wavelength
        self.scene.set_filter_wavelength(self._name, wavelength)
        if self._settle_s == 0:
            return Status.finished(description)
        status, wake = Status(description), threading.Event()
        thread = threading.Thread(target=self._settle, args=(status, wake),
                                  name="sim-filter-settle", daemon=True)
        with self._lock:
            self._pending, self._settle_thread = (status, wake), thread
        thread.start()
        return status

    def _settle(self, status: Status, wake: threading.Event) -> None:
        if wake.wait(self._settle_s):
            return
        with self._lock:
            if self._pending is not None and self._pending[0] is status:
                self._pending = None
        status.set_finished()

    def _end_pending(self, error: DeviceCancelled) -> None:
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is None:
            return
        status, wake = pending
        wake.set()
        status.set_exception(error)
        self._join_settle_thread()

    def _join_settle_thread(self) -> None:
        thread = self._settle_thread
        if thread is not None and thread is not threading.current_thread():
            thread.join()

    def identify(self) -> str:
        return (f"Simulated tunable filter {self._name}, {self._min_nm:g}–{self._max_nm:g} nm "
                f"({self.url})")

    def state(self) -> dict[str, Any]:
        return {"connected": self.connected, "wavelength_nm": self._wavelength_nm,
                "settling": self.settling}

    def self_test(self) -> dict[str, Any]:
        """Re-tune to the current wavelength and wait for it to settle."""
        self.set_wavelength(self._wavelength_nm).wait(timeout=self._settle_s + 5.0)
        return {"identify": self.identify(), "state": self.state()}
