"""Start the studio's GUI: QApplication, context, main window; optional screenshot and exit."""
from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

from app.commands import CommandError

log = logging.getLogger(__name__)

SCREENSHOT_TIMEOUT_S = 60.0


def _ensure_platform(screenshot: bool) -> None:
    """Without a display, a screenshot renders offscreen; an interactive start says what to do."""
    if os.environ.get("QT_QPA_PLATFORM") or os.environ.get("DISPLAY") \
            or os.environ.get("WAYLAND_DISPLAY"):
        return
    if screenshot:
        from resources import resource_path

        os.environ["QT_QPA_PLATFORM"] = \
            f"offscreen:configfile={resource_path('offscreen-screen.json')}"
        return
    raise CommandError("no display: set DISPLAY (or run under xvfb-run), "
                       "or use --screenshot FILE.png to render the window without one")


def create_studio(profile_path: Path | None = None, tab: int | None = None,
                  remember_layout: bool = True):
    """Build the context and main window (a QApplication must exist). Returns (context, window)."""
    from app.main_window import MainWindow
    from devices.errors import ProfileError
    from widgets.common.context import build_context

    try:
        context = build_context(profile_path)
    except ProfileError as exc:
        raise CommandError(str(exc)) from None
    window = MainWindow(context, remember_layout=remember_layout)
    if tab is not None:
        if not 0 <= tab < window.tab_widget.count():
            context.shutdown()
            raise CommandError(f"--tab {tab}: the studio has tabs 0 to "
                               f"{window.tab_widget.count() - 1}")
        window.tab_widget.setCurrentIndex(tab)
    return context, window


def run_gui(profile_path: Path | None = None, screenshot: Path | None = None,
            tab: int | None = None) -> int:
    _ensure_platform(screenshot is not None)
    if screenshot is not None and screenshot.suffix.lower() != ".png":
        raise CommandError(f"--screenshot {screenshot}: the file name must end in .png")
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication(sys.argv[:1])
    from app.kernels import warm_up_in_background

    warm_up_in_background()
    app.setApplicationName("Light Transport Studio")
    app.setOrganizationName("LightTransportStudio")
    # A screenshot shows the default layout, whatever the user last arranged.
    context, window = create_studio(profile_path, tab, remember_layout=screenshot is None)
    window.show()
    context.devices.connect_all()
    result = {"code": 0}
    if screenshot is not None:
        scheduled = []

        def save_when_idle():
            if context.tasks.active or scheduled:
                return  # wait for the next idle signal
            scheduled.append(True)
            QTimer.singleShot(300, grab)  # let the last repaint land

        def grab():
            if context.tasks.active:      # work started meanwhile (e.g. a tab's preview)
                scheduled.clear()
                return
            screenshot.parent.mkdir(parents=True, exist_ok=True)
            if not window.grab().save(str(screenshot), "PNG"):
                sys.stderr.write(f"ltstudio: error: cannot write {screenshot}\n")
                result["code"] = 1
            else:
                log.info("screenshot saved to %s", screenshot)
            window.close()

        def give_up():
            sys.stderr.write(f"ltstudio: error: the studio did not become idle within "
                             f"{SCREENSHOT_TIMEOUT_S:.0f} s; no screenshot written\n")
            result["code"] = 1
            window.close()

        context.tasks.idle.connect(save_when_idle)
        QTimer.singleShot(int(SCREENSHOT_TIMEOUT_S * 1000), give_up)
        QTimer.singleShot(0, save_when_idle)
    app.setQuitOnLastWindowClosed(True)
    code = app.exec()
    context.shutdown()
    return result["code"] or code
