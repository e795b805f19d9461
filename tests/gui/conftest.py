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
