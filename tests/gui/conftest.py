"""GUI fixtures: a fresh studio on the virtual profile per test."""
from __future__ import annotations

import pytest


@pytest.fixture
def make_studio(qtbot):
    """Factory: ``make_studio(profile=None, connect=True)`` → main window, closed after the test."""
    from app.gui import create_studio

    made = []

    def factory(profile=None, connect=True, tab=None):
        context, window = create_studio(profile, tab)
        qtbot.addWidget(window)
        made.append((context, window))
        window.show()
        if connect:
            context.devices.connect_all()
            qtbot.waitUntil(lambda: not context.tasks.active, timeout=30000)
        return window

    yield factory
    for context, window in made:
        window.close()
        assert context.shutdown(10.0), "tasks did not stop within 10 s"


@pytest.fixture
def studio(make_studio):
    return make_studio()


@pytest.fixture
def small_rig_profile(tmp_path):
    """Factory: the virtual profile at a small camera resolution with a fast turntable (a path)."""
    import tomllib

    import tomli_w

    from resources import VIRTUAL_PROFILE

    def factory(width: int, height: int):
        data = tomllib.loads(VIRTUAL_PROFILE.read_text())
        data["camera"].update(width=width, height=height)
        data["turntable"].update(speed_deg_per_s=720.0)
        path = tmp_path / f"small-{width}x{height}.toml"
        path.write_text(tomli_w.dumps(data))
        return str(path)

    return factory
