"""Shipped data: default device profiles, icons, target definitions, presets."""
from __future__ import annotations

from pathlib import Path

RESOURCES_DIR = Path(__file__).resolve().parent
PROFILES_DIR = RESOURCES_DIR / "profiles"
VIRTUAL_PROFILE = PROFILES_DIR / "virtual.toml"


def resource_path(*parts: str) -> Path:
    """Path of a shipped resource file."""
    return RESOURCES_DIR.joinpath(*parts)
