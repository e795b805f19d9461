"""A first call of a compiled kernel as after a fresh install: nothing in numba's cache."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_with_empty_numba_cache(script: str, cache: Path, switch: str) -> str:
    """Run ``script`` in a fresh interpreter whose numba cache is the empty folder ``cache``
    (numba writes there, as ``NUMBA_CACHE_DIR`` tells it), with the environment variable
    ``switch`` (the kernel's numpy switch) unset; its standard output. Fails with the
    script's error output, or when numba wrote no cache index."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    env.pop(switch, None)
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], env=env,
                          capture_output=True, text=True, timeout=120, cwd=REPO)
    assert done.returncode == 0, done.stderr
    assert list(Path(cache).rglob("*.nbi")), "numba wrote no cache index"
    return done.stdout
