"""Suite-wide fixtures: this repo's packages, isolated settings, no leaked threads, a studio factory."""
from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DIR = REPO_ROOT.parent / "shared"

# Offscreen Qt gets a 1920×1200 screen (its default 800×800 clamps restored window geometry).
if os.environ.get("QT_QPA_PLATFORM", "offscreen") == "offscreen":
    os.environ["QT_QPA_PLATFORM"] = ("offscreen:configfile="
                                     f"{REPO_ROOT / 'resources' / 'offscreen-screen.json'}")

# The package names are generic (app, widgets, devices): make sure they are this repo's.
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))
for _name in ("app", "widgets", "devices", "processing", "resources"):
    _module = __import__(_name)
    _file = Path(_module.__file__).resolve()
    if REPO_ROOT not in _file.parents:
        raise RuntimeError(f"package {_name!r} is imported from {_file}, not from {REPO_ROOT}; "
                           "another package of that name shadows the studio's")

# Library threads that live for the whole process by design (zarr's I/O loop, Qt internals,
# the offload executor dask.distributed creates once per process).
_LONG_LIVED_THREAD_PREFIXES = ("zarr", "asyncio", "QDBus", "ThreadPoolExecutor", "Dummy-",
                               "pydevd", "Dask-Offload")


def _is_ours(thread: threading.Thread) -> bool:
    return not thread.name.startswith(_LONG_LIVED_THREAD_PREFIXES)


@pytest.fixture(autouse=True)
def no_leaked_threads():
    """Fail a test that leaves threads of its own running (tasks, device loops, writers)."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 5.0
    while True:
        leaked = [t for t in threading.enumerate()
                  if t not in before and t.is_alive() and _is_ours(t)]
        if not leaked or time.monotonic() > deadline:
            break
        leaked[0].join(deadline - time.monotonic())    # a thread ending at teardown: wait
    assert not leaked, f"test leaked threads: {[t.name for t in leaked]}"


@pytest.fixture(autouse=True)
def isolated_settings(tmp_path_factory, monkeypatch):
    """Each test gets fresh QSettings and a fresh sessions folder, never the user's (nor
    another test's: a studio started in one test must not restore what an earlier test left)."""
    folder = tmp_path_factory.mktemp("settings")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(folder))
    monkeypatch.setenv("LTSTUDIO_SESSIONS_DIR", str(tmp_path_factory.mktemp("sessions")))
    try:
        from PySide6.QtCore import QSettings
    except ImportError:  # pure tests may run without Qt
        yield folder
        return
    QSettings.setPath(QSettings.IniFormat, QSettings.UserScope, str(folder))
    yield folder


@pytest.fixture
def shared_dir() -> Path:
    if not SHARED_DIR.is_dir():
        pytest.fail(f"shared data folder {SHARED_DIR} is missing (it sits beside the checkout)")
    return SHARED_DIR


#: Where the tests marked ``xvfb`` live: scripts/test collects only this folder for its Xvfb
#: pass (collecting the whole suite to select a handful of tests cost as long as running them).
XVFB_TESTS = REPO_ROOT / "tests" / "gui"


#: The files that take longest (wall seconds on 2 workers, measured 2026-12-25), run first:
#: pytest-xdist hands each worker a file at a time in collection order, so a long file that
#: came late kept one worker busy after the other had finished (35 s of the offscreen pass).
LONGEST_FIRST = ("tests/app/test_end_to_end_volume.py",     # 150 s
                 "tests/app/test_end_to_end_surface.py",    # 90 s
                 "tests/app/test_brrdf_measure_cli.py",     # 50 s
                 "tests/gui/test_visibility.py",            # 42 s
                 "tests/app/test_sigkill.py",               # 41 s
                 "tests/gui/test_calibration_wizard.py",    # 37 s
                 "tests/devices/workflows/test_brrdf.py",   # 35 s
                 "tests/app/test_brrdf_sigkill.py")         # 31 s


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Refuse an ``xvfb`` test outside `XVFB_TESTS` (the Xvfb pass would never run it); put
    the `LONGEST_FIRST` files first (each file's tests stay together, in their order)."""
    stray = [item.nodeid for item in items if item.get_closest_marker("xvfb") is not None
             and XVFB_TESTS not in Path(item.path).resolve().parents]
    if stray:
        folder = XVFB_TESTS.relative_to(REPO_ROOT)
        raise pytest.UsageError(f"tests marked xvfb must live in {folder} (scripts/test runs "
                                f"only that folder under Xvfb): {', '.join(stray)}")
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))


@pytest.fixture(autouse=True)
def real_x_server_for_xvfb_tests(request):
    """Tests marked ``xvfb`` need Qt on a real X server; say how to get one instead of crashing."""
    if request.node.get_closest_marker("xvfb") is None:
        return
    platform = os.environ.get("QT_QPA_PLATFORM", "")
    if not os.environ.get("DISPLAY") or not platform.startswith("xcb"):
        pytest.fail("this test needs Qt on a real X server (QT_QPA_PLATFORM=xcb and DISPLAY); "
                    "run it through scripts/test, which starts Xvfb")


@pytest.fixture(scope="module")
def module_tmp_path(tmp_path_factory, request) -> Path:
    """A temporary folder shared by one module's tests (hypothesis tests write their examples
    there: a function-scoped ``tmp_path`` would be shared by all examples of a test anyway)."""
    return tmp_path_factory.mktemp(request.module.__name__.rpartition(".")[2])
