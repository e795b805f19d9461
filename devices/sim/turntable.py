"""Simulated turntable of the virtual rig: real-time moves at constant speed, cancellable."""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from devices.errors import DeviceCancelled, DeviceDisconnected, DeviceError
from devices.sim.scene import SceneDevice, TurntableMotion
from devices.validation import require_finite
from devices.status import Status


@dataclass
class _Move:
    motion: TurntableMotion
    status: Status | None = None
    wake: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None


class SimTurntable(SceneDevice):
    """Turntable whose moves take ``|Δangle| / speed`` seconds of real time.

    Settings: ``speed_deg_per_s`` (default 90) and ``fail_after_s`` (optional: the simulated
    cable is pulled that many seconds after `connect`). After a pulled cable — from
    ``fail_after_s`` or `disconnect` — a move in progress finishes with `DeviceDisconnected`
    and every operation raises it until the device is closed and connected again.

    A new `move_to` while moving replaces the current move, whose status then finishes with
    `DeviceCancelled`; so do `stop` and ``status.cancel()``, leaving the table where it is.
    """

    plugin_name = "sim-turntable"
    kind = "turntable"
    known_settings = frozenset({"speed_deg_per_s", "fail_after_s"})

    def __init__(self, url: str = "sim://rig", **settings: Any):
        super().__init__(url, **settings)
        speed_deg = require_finite("speed_deg_per_s", settings.get("speed_deg_per_s", 90.0))
        if speed_deg <= 0:
            raise ValueError(f"sim-turntable: speed_deg_per_s must be positive, got {speed_deg!r}")
        self._speed_rad_per_s = math.radians(speed_deg)
        fail_after = settings.get("fail_after_s")
        self._fail_after_s = (None if fail_after is None
                              else require_finite("fail_after_s", fail_after))
        self._lock = threading.Lock()
        self._move: _Move | None = None
        self._last_thread: threading.Thread | None = None
        self._connected_at = 0.0
        self._cable_pulled = False

    # -- connection --------------------------------------------------------------------------
    def _open(self) -> None:
        self._attach_scene()
        self._connected_at = time.monotonic()
        self._cable_pulled = False

    def _close(self) -> None:
        self._interrupt(DeviceCancelled("turntable closed during the move", port=self.url))
        self._join_last_thread()
        super()._close()

    def disconnect(self) -> None:
        """Simulate a pulled cable: a move in progress fails with `DeviceDisconnected`."""
        with self._lock:
            self._cable_pulled = True
        self._interrupt(self._cable_error("move"))

    def _cable_is_pulled(self) -> bool:
        if self._fail_after_s is not None and self._seconds_to_failure() <= 0.0:
            self._cable_pulled = True
        return self._cable_pulled

    def _seconds_to_failure(self) -> float:
        if self._fail_after_s is None:
            return math.inf
        return self._connected_at + self._fail_after_s - time.monotonic()

    def _cable_error(self, what: str) -> DeviceDisconnected:
        return DeviceDisconnected(f"sim-turntable: cable pulled (simulated) during {what}; "
                                  "reconnect the turntable", port=self.url)

    def _require_cable(self, what: str) -> None:
        self._require_connected(what)
        if self._cable_is_pulled():
            raise self._cable_error(what)

    # -- motion ------------------------------------------------------------------------------
    @property
    def speed_rad_per_s(self) -> float:
        return self._speed_rad_per_s

    @property
    def angle_rad(self) -> float:
        self._require_cable("angle query")
        return self.scene.turntable_angle_rad()

    @property
    def moving(self) -> bool:
        return self._move is not None

    def move_to(self, angle_rad: float) -> Status:
        """Start a move to the absolute angle ``angle_rad``; the status finishes on arrival."""
        target = require_finite("turntable angle", angle_rad)
        return self._start_move(target, f"turntable move to {math.degrees(target):.3f}°")

    def home(self) -> Status:
        """Move to the home position, angle 0."""
        return self._start_move(0.0, "turntable homing")

    def stop(self) -> None:
        """Stop at once where the table is; a move in progress finishes with `DeviceCancelled`."""
        self._require_cable("stop")
        self._interrupt(DeviceCancelled("turntable stopped", port=self.url))

    def _start_move(self, target_rad: float, description: str) -> Status:
        self._require_cable(description)
        with self._lock:
            replaced, previous_thread = self._take_move(), self._last_thread
            move = _Move(self.scene.start_turntable_move(target_rad, self._speed_rad_per_s))
            move.status = Status(description, on_cancel=lambda: self._interrupt(
                DeviceCancelled(f"{description} cancelled", port=self.url), only=move))
            move.thread = threading.Thread(target=self._run_move, args=(move,),
                                           name="sim-turntable-move", daemon=True)
            self._move, self._last_thread = move, move.thread
        if replaced is not None:
            self._end(replaced, DeviceCancelled(f"{replaced.status.description} replaced by "
                                                f"{description}", port=self.url))
        if previous_thread is not None and previous_thread is not threading.current_thread():
            previous_thread.join()
        move.thread.start()
        return move.status

    def _run_move(self, move: _Move) -> None:
        wait_s = min(move.motion.duration_s, self._seconds_to_failure())
        if move.wake.wait(max(wait_s, 0.0)):
            return  # interrupted: whoever woke us finishes the status
        with self._lock:
            if self._move is not move:
                return
            self._move = None
            failed = self._cable_is_pulled()
            if failed:
                self.scene.stop_turntable()
            else:
                self.scene.finish_turntable_move(move.motion)
        if failed:
            move.status.set_exception(self._cable_error(move.status.description))
        else:
            move.status.set_finished()

    def _interrupt(self, error: DeviceError, only: _Move | None = None) -> None:
        """End the current move (or only ``only``) where the table is, with ``error``."""
        with self._lock:
            if only is not None and self._move is not only:
                return
            move = self._take_move()
        if move is not None:
            self._end(move, error)

    def _take_move(self) -> _Move | None:
        """Detach the current move and stop the table (call with the lock held)."""
        move, self._move = self._move, None
        if move is not None:
            self.scene.stop_turntable()
            move.wake.set()
        return move

    @staticmethod
    def _end(move: _Move, error: DeviceError) -> None:
        move.status.set_exception(error)
        _join(move.thread)

    def _join_last_thread(self) -> None:
        _join(self._last_thread)

    # -- reporting ---------------------------------------------------------------------------
    def identify(self) -> str:
        return (f"Simulated turntable, {math.degrees(self._speed_rad_per_s):g}°/s ({self.url})")

    def state(self) -> dict[str, Any]:
        if not self.connected:
            return {"connected": False}
        if self._cable_is_pulled():
            return {"connected": True, "cable": "pulled"}
        move = self._move
        return {"connected": True, "cable": "ok", "angle_rad": self.scene.turntable_angle_rad(),
                "moving": move is not None,
                "target_rad": move.motion.target_angle_rad if move else None}

    def self_test(self) -> dict[str, Any]:
        """Turn by +0.5° and back, each move checked for arrival."""
        start = self.angle_rad
        for target in (start + math.radians(0.5), start):
            self.move_to(target).wait(timeout=5.0 + math.radians(0.5) / self._speed_rad_per_s)
        return {"identify": self.identify(), "state": self.state()}


def _join(thread: threading.Thread | None) -> None:
    """Join a move thread, unless it is this thread or not started yet.

    A move is published before its thread starts; interrupted in that window, its thread
    finds ``wake`` set and returns at once, so there is nothing to wait for.
    """
    if thread is not None and thread is not threading.current_thread() \
            and thread.ident is not None:
        thread.join()
