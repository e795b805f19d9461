"""Device profiles: TOML files mapping roles to plugin + connection URL (+ plugin settings).

::

    [turntable]
    plugin = "grbl-turntable"
    url = "/dev/ttyUSB0"      # any pyserial URL
    steps_per_degree = 1.0    # anything else is passed to the plugin as a setting
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from devices.errors import ProfileError
from devices.protocols import ROLE_KINDS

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

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "source": self.source,
                "roles": {r: c.to_json() for r, c in self.roles.items()}}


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
            raise ProfileError(f"{source}: unknown role [{key}]; expected one of {', '.join(ROLES)}")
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
    return DeviceProfile(name=str(name), roles=roles, source=source)


def load_profile(path: str | Path) -> DeviceProfile:
    """Read and validate a profile file; `ProfileError` names the file and the field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProfileError(f"{path}: profile file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"{path}: cannot read profile ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{path}: not valid TOML ({exc})") from None
    return parse_profile(data, str(path))
