"""Simulated light selector (xenon lamp and UV LEDs) of the virtual rig."""
from __future__ import annotations

from typing import Any

from devices.sim.scene import SceneDevice

DEFAULT_SOURCES = ("xenon", "uv-led-365", "uv-led-405")


class SimLightSelector(SceneDevice):
    """Switches one of ``sources`` on (or all off) in the rig scene.

    Settings: ``sources`` (names, default xenon and two UV LEDs). All sources are off after
    `connect` and again after `close`.
    """

    plugin_name = "sim-light-selector"
    kind = "light_selector"
    known_settings = frozenset({"sources"})

    def __init__(self, url: str = "sim://rig", **settings: Any):
        super().__init__(url, **settings)
        sources = settings.get("sources", DEFAULT_SOURCES)
        if isinstance(sources, str) or not all(isinstance(s, str) and s for s in sources):
            raise ValueError(f"sim-light-selector: sources must be a list of names, "
                             f"got {sources!r}")
        self._sources = tuple(sources)
        if len(set(self._sources)) != len(self._sources):
            raise ValueError(f"sim-light-selector: duplicate source names in {sources!r}")

    def _open(self) -> None:
        self._attach_scene().set_light_source(None)

    def _close(self) -> None:
        self.scene.set_light_source(None)
        super()._close()

    @property
    def sources(self) -> tuple[str, ...]:
        return self._sources

    @property
    def selected(self) -> str | None:
        return self.scene.snapshot().light_source

    def select(self, source: str | None) -> None:
        """Switch ``source`` on and the others off; ``None`` switches all off."""
        self._require_connected("select")
        if source is not None and source not in self._sources:
            raise ValueError(f"unknown light source {source!r}; available: "
                             f"{', '.join(self._sources)} (or None for all off)")
        self.scene.set_light_source(source)

    def identify(self) -> str:
        return f"Simulated light selector: {', '.join(self._sources)} ({self.url})"

    def state(self) -> dict[str, Any]:
        if not self.connected:
            return {"connected": False}
        return {"connected": True, "selected": self.selected}

    def self_test(self) -> dict[str, Any]:
        """Select the current source again (no light is switched on that was off)."""
        self.select(self.selected)
        return {"identify": self.identify(), "state": self.state()}
