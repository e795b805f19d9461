"""Device profiles: TOML files mapping roles to plugin + connection URL (+ plugin settings).

::

    [profile]
    name = "FIRS bench"
    rig = "bench-rig.toml"    # optional: the scanner's nominal geometry (tank, camera, projector)

    [turntable]
    plugin = "grbl-turntable"
    url = "/dev/ttyUSB0"      # any pyserial URL
    steps_per_degree = 1.0    # anything else is passed to the plugin as a setting

``rig`` (relative to the profile file) is a rig description as ``resources/rigs/default.toml``;
the scanner calibration takes the projector's position from it for the per-pixel laser
direction (a centimetre-accurate measurement is enough).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from devices.errors import ProfileError
from devices.protocols import ROLE_KINDS
from processing.io.files import read_toml_file

ROLES: tuple[str, ...] = tuple(ROLE_KINDS)


@dataclass(frozen=True)
class RoleConfig:
    role: str
    plugin: str
    url: str
    settings: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"plugin": self.plugin, "url": self.url, **self.settings}


@dataclass(frozen=True)
class DeviceProfile:
    name: str
    roles: dict[str, RoleConfig]
    source: str = "<memory>"
    rig: str | None = None          # path of the scanner's rig description, if given

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "source": self.source,
                "roles": {r: c.to_json() for r, c in self.roles.items()},
                **({"rig": self.rig} if self.rig else {})}

    def session_mapping(self) -> dict[str, Any]:
        """The profile as sessions store it: the TOML-shaped mapping `parse_profile` reads."""
        meta = {"name": self.name, "source": self.source, **({"rig": self.rig} if self.rig
                                                              else {})}
        return {"profile": meta, **{role: c.to_json() for role, c in self.roles.items()}}


def parse_profile(data: dict[str, Any], source: str = "<memory>") -> DeviceProfile:
    """Validate a profile mapping (as read from TOML) and return a `DeviceProfile`."""
    meta = data.get("profile", {})
    if not isinstance(meta, dict):
        raise ProfileError(f"{source}: [profile] must be a table, got {type(meta).__name__}")
    roles: dict[str, RoleConfig] = {}
    for key, table in data.items():
        if key == "profile":
            continue
        if key not in ROLE_KINDS:
            raise ProfileError(f"{source}: unknown role [{key!r}]; expected one of "
                               f"{', '.join(ROLES)}")
        if not isinstance(table, dict):
            raise ProfileError(f"{source}: [{key}] must be a table with plugin and url")
        plugin = table.get("plugin")
        if not isinstance(plugin, str) or not plugin:
            raise ProfileError(f"{source}: [{key}] needs plugin = \"name\" (a string)")
        url = table.get("url", "")
        if not isinstance(url, str):
            raise ProfileError(f"{source}: [{key}].url must be a string, got {url!r}")
        settings = {k: v for k, v in table.items() if k not in ("plugin", "url")}
        roles[key] = RoleConfig(key, plugin, url, settings)
    name = meta.get("name", Path(source).stem if source != "<memory>" else "profile")
    rig = meta.get("rig")
    if rig is not None:
        if not isinstance(rig, str) or not rig:
            raise ProfileError(f"{source}: [profile].rig must be a file name, got {rig!r}")
        if not Path(rig).is_absolute() and source != "<memory>" and Path(source).exists():
            rig = str(Path(source).resolve().parent / rig)
    return DeviceProfile(name=str(name), roles=roles, source=source, rig=rig)


def load_profile(path: str | Path) -> DeviceProfile:
    """Read and validate a profile file; `ProfileError` names the file and the field."""
    path = Path(path)
    return parse_profile(read_toml_file(path, "profile file", ProfileError), str(path))
