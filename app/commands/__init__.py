"""Sub-commands of ``ltstudio``. Each module has ``register(subparsers)``; handlers return an exit code."""
from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import Any


class CommandError(Exception):
    """Bad arguments or files: the CLI prints ``ltstudio: error: <message>`` and exits 2."""


def _command_modules() -> tuple[str, ...]:
    """Every module of this package: each adds its sub-commands through ``register``."""
    import pkgutil

    return tuple(f"{__name__}.{info.name}" for info in
                 sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name)
                 if not info.name.startswith("_"))


#: Modules whose ``register(subparsers)`` adds sub-commands (all modules of this package).
COMMAND_MODULES = _command_modules()


def emit(data: dict[str, Any], as_json: bool, text: Callable[[dict[str, Any]], str]) -> None:
    """Print ``data`` as JSON (``--json``) or as the human-readable ``text(data)``."""
    if as_json:
        json.dump(data, sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(text(data).rstrip("\n") + "\n")
    sys.stdout.flush()
