"""Plugin discovery through the entry-point group ``ltstudio.devices``.

Built-in plugins are registered there too (see ``pyproject.toml``), so the studio treats its
own drivers and third-party ones alike. A plugin whose import fails stays in the registry with
its error and traceback, so the device panel and ``ltstudio devices`` can show it.
"""
from __future__ import annotations

import importlib
import threading
import traceback
from dataclasses import dataclass
from functools import lru_cache
from importlib.metadata import entry_points
from typing import Any

from devices.errors import PluginError
from devices.protocols import KIND_PROTOCOLS, ROLE_KINDS

ENTRY_POINT_GROUP = "ltstudio.devices"


@dataclass
class PluginInfo:
    """One registered plugin: where it comes from and whether it loaded."""

    name: str
    target: str                      # "module:Class"
    distribution: str | None = None
    cls: type | None = None
    error: str | None = None         # one-line reason when the import failed
    traceback: str | None = None
    kind: str | None = None

    @property
    def ok(self) -> bool:
        return self.cls is not None

    @property
    def roles(self) -> list[str]:
        """The profile roles this plugin can fill."""
        return [role for role, kind in ROLE_KINDS.items() if kind == self.kind]

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "target": self.target, "distribution": self.distribution,
                "kind": self.kind, "roles": self.roles,
                "health": "ok" if self.ok else "import-error",
                "error": self.error, "traceback": self.traceback}

    def create(self, url: str, **settings: Any):
        if self.cls is None:
            raise PluginError(f"plugin {self.name!r} cannot be used: {self.error}")
        return self.cls(url, **settings)


def _load(name: str, target: str, distribution: str | None) -> PluginInfo:
    info = PluginInfo(name=name, target=target, distribution=distribution)
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
        cls = getattr(module, attr)
    except Exception as exc:  # any import failure is reported, never swallowed
        info.error = f"{type(exc).__name__}: {exc}"
        info.traceback = traceback.format_exc()
        return info
    kind = getattr(cls, "kind", None)
    if kind not in KIND_PROTOCOLS:
        info.error = f"{target} has kind {kind!r}; expected one of {sorted(KIND_PROTOCOLS)}"
        return info
    info.cls, info.kind = cls, kind
    return info


@lru_cache(maxsize=1)
def _entry_points() -> dict[str, tuple[str, str | None]]:
    """Every registered plugin's ``module:Class`` and distribution, by name (nothing imported)."""
    found = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found[ep.name] = (ep.value, ep.dist.name if getattr(ep, "dist", None) is not None
                          else None)
    if not found:
        raise PluginError("no device plugins are registered in the entry-point group "
                          f"{ENTRY_POINT_GROUP!r}; install the studio (pip install -e .)")
    return found


_loaded: dict[str, PluginInfo] = {}
_loading = threading.RLock()


def _plugin(name: str) -> PluginInfo:
    """The plugin ``name``, imported the first time it is asked for (a command that connects a
    virtual rig does not import the goniometer's optics, nor a serial driver's)."""
    target, distribution = _entry_points()[name]
    with _loading:
        info = _loaded.get(name)
        if info is None:
            info = _loaded[name] = _load(name, target, distribution)
        return info


def discover(refresh: bool = False) -> dict[str, PluginInfo]:
    """All registered plugins by name, including those that failed to import."""
    if refresh:
        with _loading:
            _entry_points.cache_clear()
            _loaded.clear()
    return {name: _plugin(name) for name in sorted(_entry_points())}


def get_plugin(name: str) -> PluginInfo:
    """The registered plugin ``name`` (only its module is imported)."""
    names = _entry_points()
    if name not in names:
        raise PluginError(f"unknown device plugin {name!r}; registered: {', '.join(sorted(names))}")
    return _plugin(name)
