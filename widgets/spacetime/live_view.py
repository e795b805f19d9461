"""A camera image shown at GUI rate: pyqtgraph ImageItem with fixed levels, and the pacing
of the views' redraws.

The view never waits for frames: a QTimer pulls the newest frame from a `FrameSource`
(anything with ``get() -> (index, frame)``) and only redraws when the index changed. The
source is the live stream's or the sweep's mailbox, or — browsing a stack — `StackFrames`,
the stack's frame at the t cursor. `DisplayPacer` keeps the views within their share of the
GUI thread while a sweep records. While no frame comes because the studio waits for something
(the virtual rig preparing a turntable angle), the same timer asks the model what, and the
view says it over the image (`LiveImageView.set_waiting_text`).
"""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from devices.protocols import Frame, FrameMetadata

DISPLAY_INTERVAL_MS = 40          # 25 Hz
#: While a sweep records, the views may use at most this fraction of the GUI thread (their
#: Python work and painting); the refresh interval grows to keep within it, so acquisition
#: and the live detector keep the CPU they need.
DISPLAY_BUDGET = 0.3
MAX_INTERVAL_MS = 500
WAITING_POLL_S = 0.3              # how often the view asks what a frame waits for


class FrameSource(Protocol):
    def get(self) -> tuple[int, object | None]: ...


class DisplayPacer:
    """The refresh interval: the normal rate when browsing; while a sweep records, slow enough
    that the views (their Python work and painting) take at most DISPLAY_BUDGET of the GUI
    thread — GUI rate, never camera rate."""

    def __init__(self) -> None:
        self.cost_s = 0.0              # smoothed cost of one refresh

    def interval_ms(self, cost_s: float, *, recording: bool) -> int:
        if not recording:
            return DISPLAY_INTERVAL_MS
        self.cost_s = 0.7 * self.cost_s + 0.3 * cost_s
        return int(np.clip(1000.0 * self.cost_s / DISPLAY_BUDGET, DISPLAY_INTERVAL_MS,
                           MAX_INTERVAL_MS))


class StackFrames:
    """A `FrameSource` of a stack's frame at the t cursor (index: t), with its sheet and angle.

    ``current`` returns (stack, sweep, t) or None; the frame is copied only when they change.
    """

    def __init__(self, current: Callable[[], tuple | None]):
        self._current = current
        self._stack = None
        self._t = -1
        self._frame: Frame | None = None

    def get(self) -> tuple[int, Frame | None]:
        current = self._current()
        if current is None:
            return -1, None
        stack, sweep, t = current
        if stack is not self._stack or t != self._t:
            image = stack.frame(t)
            extra = {}
            if sweep is not None and t < len(sweep.sheets):
                extra = {"sheet": float(sweep.sheets[t]), "turntable_angle_rad": sweep.angle_rad}
            self._frame = None if image is None else Frame(image, FrameMetadata(t, 0.0, 0.0,
                                                                                extra=extra))
            self._stack, self._t = stack, t
        return t, self._frame


class LiveImageView(QWidget):
    """Shows the latest frame of a source with fixed levels (0 … ``white_level``)."""

    frame_shown = Signal(int)

    def __init__(self, parent: QWidget | None = None, white_level: float = 4095.0):
        super().__init__(parent)
        self._plot = pg.PlotWidget()
        self._plot.setAspectLocked(True)
        self._plot.invertY(True)
        self._plot.hideAxis("left")
        self._plot.hideAxis("bottom")
        self.image_item = pg.ImageItem(axisOrder="row-major")
        self.image_item.setLevels((0.0, white_level))
        self._plot.addItem(self.image_item)
        self.caption = QLabel("no frame yet")
        # over the image, outside the layout: showing it never moves the controls
        self.waiting_label = QLabel(self._plot.viewport())
        self.waiting_label.setWordWrap(True)
        self.waiting_label.setStyleSheet("background: rgba(0, 0, 0, 170); color: #ffd24a; "
                                         "padding: 6px; border-radius: 4px;")
        self.waiting_label.hide()
        self._waiting: Callable[[], str | None] | None = None
        self._waiting_due = 0.0
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self._plot, 1)
        layout.addWidget(self.caption)
        self._source: FrameSource | None = None
        self._shown_index = -1
        self.timer = QTimer(self)
        self.timer.setInterval(DISPLAY_INTERVAL_MS)
        self.timer.timeout.connect(self.refresh)

    def set_waiting_text(self, provider: Callable[[], str | None] | None) -> None:
        """Ask ``provider()`` (the model, cheap and non-blocking) every `WAITING_POLL_S` what
        the image waits for, and show its text over the image (None: nothing, hidden)."""
        self._waiting, self._waiting_due = provider, 0.0
        if provider is None:
            self._show_waiting(None)

    @property
    def waiting_text(self) -> str:
        """The text shown over the image ("" when none)."""
        return self.waiting_label.text() if self.waiting_label.isVisibleTo(self) else ""

    def _show_waiting(self, text: str | None) -> None:
        if not text:
            self.waiting_label.hide()
            return
        if text != self.waiting_label.text() or self.waiting_label.isHidden():
            self.waiting_label.setText(text)
            self._place_waiting_label()
            self.waiting_label.show()

    def _place_waiting_label(self) -> None:
        viewport = self._plot.viewport()
        width = max(viewport.width() - 16, 40)
        self.waiting_label.setGeometry(8, 8, width, self.waiting_label.heightForWidth(width))

    def resizeEvent(self, event) -> None:  # noqa: N802 (Qt)
        super().resizeEvent(event)
        if not self.waiting_label.isHidden():
            self._place_waiting_label()

    def set_white_level(self, level: float) -> None:
        self.image_item.setLevels((0.0, float(level)))

    def set_source(self, source: FrameSource | None) -> None:
        self._source = source
        self._shown_index = -1
        if source is not None and not self.timer.isActive():
            self.timer.start()

    @property
    def source(self) -> FrameSource | None:
        return self._source

    @property
    def shown_index(self) -> int:
        return self._shown_index

    def refresh(self) -> None:
        """Draw the source's newest frame if it is new (called by the timer); say what the
        image waits for, every `WAITING_POLL_S` (and at once when a frame came while it said
        so: the text goes with the wait)."""
        drawn = self._draw_newest()
        now = time.monotonic()
        shown = not self.waiting_label.isHidden()
        if self._waiting is not None and (drawn and shown or now >= self._waiting_due):
            self._waiting_due = now + WAITING_POLL_S
            self._show_waiting(self._waiting())

    def _draw_newest(self) -> bool:
        if self._source is None:
            return False
        index, frame = self._source.get()
        if frame is None or index == self._shown_index:
            return False
        image = np.asarray(frame.image)
        self.image_item.setImage(image, autoLevels=False)
        self._shown_index = index
        extra = getattr(frame.meta, "extra", None) or {}
        details = []
        if "sheet" in extra:
            details.append(f"sheet {extra['sheet']:g}")
        if "turntable_angle_rad" in extra:
            details.append(f"turntable {np.degrees(extra['turntable_angle_rad']):.1f}°")
        if "laser_on" in extra:
            details.append("laser on" if extra["laser_on"] else "laser off")
        self.caption.setText(f"frame {index}: {image.shape[1]}×{image.shape[0]}"
                             + (", " + ", ".join(details) if details else ""))
        self.frame_shown.emit(index)
        return True
