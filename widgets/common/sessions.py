"""Where the GUI records sessions: one folder per acquisition under the user's sessions folder."""
from __future__ import annotations

import os
import time
from pathlib import Path

from PySide6.QtCore import QSettings

SETTINGS_KEY = "sessions/folder"
ENVIRONMENT_VARIABLE = "LTSTUDIO_SESSIONS_DIR"


def sessions_root(settings: QSettings) -> Path:
    """The sessions folder: $LTSTUDIO_SESSIONS_DIR, else the setting, else ~/LightTransportStudio/sessions."""
    override = os.environ.get(ENVIRONMENT_VARIABLE)
    if override:
        return Path(override)
    stored = settings.value(SETTINGS_KEY)
    return Path(stored) if stored else Path.home() / "LightTransportStudio" / "sessions"


def new_session_folder(settings: QSettings, kind: str) -> Path:
    """A new, not yet existing folder ``<root>/<kind>-YYYYmmdd-HHMMSS[-n]`` for one acquisition."""
    root = sessions_root(settings)
    root.mkdir(parents=True, exist_ok=True)
    stem = f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}"
    candidate, n = root / stem, 1
    while candidate.exists():
        n += 1
        candidate = root / f"{stem}-{n}"
    return candidate
