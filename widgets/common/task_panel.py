"""Running and recent background tasks, each with a progress bar and a cancel button.

A task's name and message are elided in the middle to the row's width (the whole text is the
label's tooltip): a long session folder in a name never widens the rows beyond the panel,
which would push their Cancel buttons out of view.
"""
from __future__ import annotations

from PySide6.QtCore import QSize, Qt
from PySide6.QtWidgets import (QFrame, QHBoxLayout, QLabel, QLayout, QProgressBar,
                               QPushButton, QScrollArea, QSizePolicy, QVBoxLayout, QWidget)

from widgets.common.layout import summary_panel
from widgets.common.tasks import Task, TaskManager

STATE_TEXT = {"done": "done", "failed": "failed", "cancelled": "cancelled"}


class ElidedLabel(QLabel):
    """One line of text elided in the middle to the label's width; the whole text is its
    tooltip and `full_text`. Its width comes from the layout, never from the text."""

    def __init__(self, text: str = "", parent: QWidget | None = None):
        super().__init__(parent)
        self._full = ""
        self.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        self.setText(text)

    def setText(self, text: str) -> None:  # noqa: N802 (Qt)
        self._full = text
        self.setToolTip(text)
        self._elide()

    def full_text(self) -> str:
        return self._full

    def minimumSizeHint(self) -> QSize:  # noqa: N802 (Qt)
        return QSize(self.fontMetrics().horizontalAdvance("m…m"),
                     super().minimumSizeHint().height())

    def resizeEvent(self, event) -> None:  # noqa: N802 (Qt)
        super().resizeEvent(event)
        self._elide()

    def _elide(self) -> None:
        shown = self.fontMetrics().elidedText(self._full, Qt.ElideMiddle,
                                              max(self.contentsRect().width(), 1))
        if shown != super().text():
            super().setText(shown)


class TaskRow(QFrame):
    def __init__(self, task: Task, parent: QWidget | None = None):
        super().__init__(parent)
        self.task = task
        self.setFrameShape(QFrame.StyledPanel)
        self.name = ElidedLabel(task.name)
        self.bar = QProgressBar()
        self.bar.setRange(0, 0)                # busy until the first progress report
        self.bar.setTextVisible(True)
        self.bar.setFixedHeight(16)
        self.message = ElidedLabel("")
        self.message.setStyleSheet("color: #555;")
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(task.cancellable)
        self.cancel_button.clicked.connect(task.cancel)
        self.cancel_button.clicked.connect(lambda: self.message.setText("cancelling…"))
        # tasks that can pause (plans) carry (pause, resume) callables
        self.pause_hooks = task.pause_hooks
        self.pause_button = QPushButton("Pause")
        self.pause_button.setCheckable(True)
        self.pause_button.setVisible(self.pause_hooks is not None)
        self.pause_button.toggled.connect(self.on_pause_toggled)
        top = QHBoxLayout()
        top.setContentsMargins(0, 0, 0, 0)
        top.addWidget(self.name, 1)
        top.addWidget(self.pause_button)
        top.addWidget(self.cancel_button)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(4, 2, 4, 2)
        layout.setSpacing(1)
        layout.addLayout(top)
        layout.addWidget(self.bar)
        layout.addWidget(self.message)
        task.progress.connect(self.on_progress)
        task.finished.connect(self.on_finished)
        if task.state not in ("pending", "running"):
            self.on_finished()

    def on_pause_toggled(self, paused: bool) -> None:
        pause, resume = self.pause_hooks
        (pause if paused else resume)()
        self.pause_button.setText("Resume" if paused else "Pause")
        self.message.setText("paused" if paused else "resuming…")

    def on_progress(self, fraction: float, message: str) -> None:
        if fraction < 0:
            self.bar.setRange(0, 0)
        else:
            self.bar.setRange(0, 1000)
            self.bar.setValue(int(round(min(max(fraction, 0.0), 1.0) * 1000)))
            self.bar.setFormat(f"{fraction * 100:.0f} %")
        self.message.setText(message)

    def on_finished(self) -> None:
        self.cancel_button.setEnabled(False)
        self.pause_button.setEnabled(False)
        self.bar.setRange(0, 1000)
        state = self.task.state
        if state == "done":
            self.bar.setValue(1000)
        self.bar.setFormat(STATE_TEXT.get(state, state))
        if state == "failed" and self.task.error is not None:
            self.message.setText(str(self.task.error).splitlines()[0][:200])
            self.message.setStyleSheet("color: #c53030;")
        elif state == "cancelled":
            self.message.setText("cancelled")


class TaskPanel(QWidget):
    """Shows the task manager's tasks; finished ones stay listed until cleared."""

    def __init__(self, tasks: TaskManager, parent: QWidget | None = None, keep_finished: int = 8):
        super().__init__(parent)
        self.tasks = tasks
        self.keep_finished = keep_finished
        self.rows: dict[int, TaskRow] = {}
        self._container = QWidget()
        self._rows_layout = QVBoxLayout(self._container)
        self._rows_layout.setContentsMargins(0, 0, 0, 0)
        # the rows' list grows the moment its layout runs (not when the scroll area next
        # handles its events: on a busy GUI thread the rows showed squeezed until then)
        self._rows_layout.setSizeConstraint(QLayout.SetMinimumSize)
        self._rows_layout.addStretch(1)
        # a list of rows: it scrolls vertically, and its rows never need to scroll sideways
        self.scroll_area = scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setWidget(self._container)
        self.summary = QLabel("No tasks")
        clear = QPushButton("Clear finished")
        clear.clicked.connect(self.clear_finished)
        summary_panel(self, self.summary, clear, scroll)
        tasks.task_added.connect(self.add_task)
        tasks.task_finished.connect(self._update_summary)
        for task in tasks.tasks:
            self.add_task(task)

    def add_task(self, task: Task) -> None:
        row = TaskRow(task)
        self.rows[task.id] = row
        self._rows_layout.insertWidget(0, row)
        self._trim()
        self._update_summary()

    def _trim(self) -> None:
        finished = [r for r in self.rows.values() if r.task.state not in ("pending", "running")]
        for row in finished[:-self.keep_finished] if self.keep_finished else finished:
            self._remove(row)

    def _remove(self, row: TaskRow) -> None:
        self.rows.pop(row.task.id, None)
        row.setParent(None)
        row.deleteLater()

    def clear_finished(self) -> None:
        for row in [r for r in self.rows.values() if r.task.state not in ("pending", "running")]:
            self._remove(row)
        self.tasks.forget_finished(keep=0)
        self._update_summary()

    def _update_summary(self, _task=None) -> None:
        running = len(self.tasks.active)
        self.summary.setText(f"{running} running" if running else "Idle")
