"""Running ``ltstudio`` (``python -m app``) in child processes, for the end-to-end tests
(forked by `tests.cli_server` when it can).

`cli` builds the command line, `finish` waits for a child started with it and returns its
JSON report (asserting it succeeded), `refused` runs a command that must fail and returns its
one ``ltstudio: error`` line.
"""
from __future__ import annotations

import json
import subprocess
import sys

from tests.cli_server import run as cli_run


def cli(*args) -> list[str]:
    """The command line of ``ltstudio ARGS…`` in this interpreter (arguments as strings)."""
    return [sys.executable, "-m", "app", *map(str, args)]


def finish(process: subprocess.Popen, what: str, timeout: float = 1200) -> dict:
    """The JSON report of a child started with `cli` and ``--json``, once it has exited 0."""
    out, err = process.communicate(timeout=timeout)
    assert process.returncode == 0, f"{what} failed (exit {process.returncode}): {err[-2000:]}"
    return json.loads(out)


def refused(*args, timeout: float = 600) -> str:
    """The one-line message of a command that must fail."""
    done = cli_run(cli(*args), capture_output=True, text=True, timeout=timeout)
    assert done.returncode != 0, f"{args[:2]} succeeded: {done.stdout[-500:]}"
    lines = [line for line in done.stderr.strip().splitlines()
             if line.startswith("ltstudio: error")]
    assert len(lines) == 1, done.stderr[-2000:]
    return lines[0]
