"""Every registered tab starts on its own (``python -m widgets.<tab>``)."""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from app.tabs import TABS

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("spec", TABS, ids=lambda s: s.key)
def test_tab_runs_standalone(spec, tmp_path):
    package = spec.target.split(":")[0].rsplit(".", 1)[0]
    assert importlib.util.find_spec(f"{package}.__main__") is not None
    shot = tmp_path / f"{spec.key}.png"
    result = subprocess.run([sys.executable, "-m", package, "--screenshot", str(shot)],
                            cwd=REPO, capture_output=True, text=True, timeout=120,
                            env={**os.environ, "QT_QPA_PLATFORM": "offscreen"})
    assert result.returncode == 0, result.stderr
    assert shot.stat().st_size > 5000
