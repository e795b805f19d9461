"""Sub-commands of ``ltstudio``. Each module has ``register(subparsers)``; handlers return an exit code."""
from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import Any


class CommandError(Exception):
    """Bad arguments or files: the CLI prints ``ltstudio: error: <message>`` and exits 2."""


#: Modules whose ``register(subparsers)`` adds sub-commands, in help order.
COMMAND_MODULES = (
    "app.commands.devices",
    "app.commands.session",
    "app.commands.acquire",
)


def emit(data: dict[str, Any], as_json: bool, text: Callable[[dict[str, Any]], str]) -> None:
    """Print ``data`` as JSON (``--json``) or as the human-readable ``text(data)``."""
    if as_json:
        json.dump(data, sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(text(data).rstrip("\n") + "\n")
    sys.stdout.flush()
