"""Simulated galvo laser-sheet projector of the virtual rig."""
from __future__ import annotations

import math
from typing import Any

from devices.errors import DeviceProtocolError
from devices.sim.scene import DEFAULT_SHEET_COUNT, SceneDevice
from devices.validation import require_finite


class SimSheetProjector(SceneDevice):
    """Galvo mirror and laser, writing the sheet index and laser state to the rig scene.

    Settings: ``sheet_count`` (default 256) and ``galvo_range_deg`` ([angle of sheet 0,
    angle of the last sheet], default [-10, 10]); sheet index and mirror angle map linearly.
    Closing the device switches the laser off.
    """

    plugin_name = "sim-sheet-projector"
    kind = "sheet_projector"
    known_settings = frozenset({"sheet_count", "galvo_range_deg"})

    def __init__(self, url: str = "sim://rig", **settings: Any):
        super().__init__(url, **settings)
        self._sheet_count = int(settings.get("sheet_count", DEFAULT_SHEET_COUNT))
        if self._sheet_count < 2:
            raise ValueError(f"sim-sheet-projector: sheet_count must be at least 2, "
                             f"got {self._sheet_count!r}")
        first_deg, last_deg = settings.get("galvo_range_deg", (-10.0, 10.0))
        self._first_rad = math.radians(require_finite("galvo_range_deg[0]", first_deg))
        self._last_rad = math.radians(require_finite("galvo_range_deg[1]", last_deg))
        if self._first_rad == self._last_rad:
            raise ValueError(f"sim-sheet-projector: galvo_range_deg needs two different angles, "
                             f"got {first_deg!r}, {last_deg!r}")

    def _open(self) -> None:
        scene = self._attach_scene()
        scene.set_sheet_count(self._sheet_count)
        sheet = scene.snapshot().sheet
        scene.set_sheet(sheet, self.sheet_to_angle_rad(sheet))

    def _close(self) -> None:
        self.scene.set_laser(False)
        super()._close()

    @property
    def sheet_count(self) -> int:
        return self._sheet_count

    @property
    def sheet(self) -> float:
        return self.scene.snapshot().sheet

    def set_sheet(self, index: float) -> None:
        """Point the mirror at (fractional) sheet ``index`` in 0 … sheet_count − 1."""
        self._require_connected("set_sheet")
        index = require_finite("sheet index", index)
        if not 0.0 <= index <= self._sheet_count - 1:
            raise ValueError(f"sheet index {index!r} is outside 0 … {self._sheet_count - 1}")
        self.scene.set_sheet(index, self.sheet_to_angle_rad(index))

    @property
    def galvo_angle_rad(self) -> float:
        return self.scene.snapshot().galvo_angle_rad

    def set_galvo_angle(self, angle_rad: float) -> None:
        """Point the mirror at ``angle_rad``; it must lie within the sweep's angle range."""
        self._require_connected("set_galvo_angle")
        angle = require_finite("galvo angle", angle_rad)
        low, high = sorted((self._first_rad, self._last_rad))
        if not low <= angle <= high:
            raise ValueError(f"galvo angle {angle!r} rad is outside {low:.6g} … {high:.6g} rad")
        index = min(max(self.angle_to_sheet(angle), 0.0), self._sheet_count - 1.0)
        self.scene.set_sheet(index, angle)

    def sheet_to_angle_rad(self, index: float) -> float:
        """Mirror angle (rad) of sheet ``index`` (linear map over the sweep)."""
        fraction = index / (self._sheet_count - 1)
        return self._first_rad + (self._last_rad - self._first_rad) * fraction

    def angle_to_sheet(self, angle_rad: float) -> float:
        """Sheet index of mirror angle ``angle_rad`` (inverse of `sheet_to_angle_rad`)."""
        fraction = (angle_rad - self._first_rad) / (self._last_rad - self._first_rad)
        return fraction * (self._sheet_count - 1)

    @property
    def laser_on(self) -> bool:
        return self.scene.snapshot().laser_on

    def set_laser(self, on: bool) -> None:
        self._require_connected("set_laser")
        self.scene.set_laser(on)

    def identify(self) -> str:
        return f"Simulated galvo sheet projector, {self._sheet_count} sheets ({self.url})"

    def state(self) -> dict[str, Any]:
        if not self.connected:
            return {"connected": False}
        snap = self.scene.snapshot()
        return {"connected": True, "sheet": snap.sheet, "galvo_angle_rad": snap.galvo_angle_rad,
                "laser_on": snap.laser_on}

    def self_test(self) -> dict[str, Any]:
        """Re-point the mirror at its current sheet and check the scene followed."""
        sheet = self.sheet
        self.set_sheet(sheet)
        if self.sheet != sheet:
            raise DeviceProtocolError(f"sheet did not follow: set {sheet}, read {self.sheet}",
                                      port=self.url, command=f"set_sheet({sheet})")
        return {"identify": self.identify(), "state": self.state()}
