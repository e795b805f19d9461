"""Run one widget on its own, on the virtual rig, for a quick look (``python -m widgets.<tab>``)."""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from PySide6.QtWidgets import QApplication

from devices.errors import ProfileError
from widgets.common.context import build_context
from widgets.common.gui_gc import GuiThreadCollection


def run_standalone(tab_cls, argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {tab_cls.__module__.rsplit('.', 1)[0]}")
    parser.add_argument("--profile", type=Path, default=None, help="device profile (TOML)")
    parser.add_argument("--screenshot", type=Path, default=None, metavar="FILE.png",
                        help="save a PNG of the tab once its devices are connected, then exit")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    app = QApplication.instance() or QApplication(sys.argv[:1])
    try:
        context = build_context(args.profile)
    except ProfileError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
    collection = GuiThreadCollection()              # gc only on the GUI thread (gui_gc.py)
    tab = tab_cls(context)
    tab.setWindowTitle(f"{tab.title} — Light Transport Studio")
    tab.resize(1000, 700)
    tab.show()
    if args.screenshot is not None:
        from PySide6.QtCore import QTimer

        def grab():
            if tab.isVisible():
                tab.grab().save(str(args.screenshot), "PNG")
                tab.close()

        context.tasks.idle.connect(lambda: QTimer.singleShot(200, grab))
    context.devices.connect_all()
    code = app.exec()
    context.shutdown()
    collection.stop()
    return code
