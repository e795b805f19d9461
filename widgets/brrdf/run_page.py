"""The BRRDF tab's run page: the live image of the measurement and its progress — every pair at
each key angle, then the chosen pairs at the other angles. It only draws a
`devices.workflows.brrdf.RunProgress` the tab's timer pulls from the model."""
from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QFormLayout, QGroupBox, QHBoxLayout, QLabel, QProgressBar,
                               QVBoxLayout, QWidget)

from widgets.spacetime.live_view import LiveImageView


class RunPage(QWidget):
    """Live image (left), key-angle and sparse-angle progress (right)."""

    def __init__(self):
        super().__init__()
        self.view = LiveImageView()
        self.view.setMinimumSize(200, 150)
        self.phase_label = QLabel("no measurement yet: press Measure")
        self.phase_label.setWordWrap(True)
        self.step_label = QLabel("")
        self.step_label.setWordWrap(True)
        self.session_label = QLabel("")
        self.session_label.setWordWrap(True)
        self.session_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.keys_box = QGroupBox("Key angles: every pair")
        self.keys_form = QFormLayout(self.keys_box)
        self.sparse_bar = QProgressBar()
        self.sparse_bar.setFormat("%v of %m captures")
        self.sparse_bar.setRange(0, 1)
        self.sparse_bar.setValue(0)
        self.pairs_label = QLabel("")
        self.pairs_label.setWordWrap(True)
        self.key_bars: dict[float, QProgressBar] = {}
        sparse_box = QGroupBox("Other angles: the chosen pairs")
        sparse_layout = QVBoxLayout(sparse_box)
        sparse_layout.addWidget(self.sparse_bar)
        sparse_layout.addWidget(self.pairs_label)
        column = QVBoxLayout()
        column.addWidget(self.phase_label)
        column.addWidget(self.keys_box)
        column.addWidget(sparse_box)
        column.addWidget(self.step_label)
        column.addWidget(self.session_label)
        column.addStretch(1)
        side = QWidget()
        side.setLayout(column)
        side.setMinimumWidth(260)
        layout = QHBoxLayout(self)
        layout.addWidget(self.view, 3)
        layout.addWidget(side, 2)

    def _key_bars_for(self, keys: tuple[float, ...]) -> None:
        if tuple(self.key_bars) == keys:
            return
        while self.keys_form.rowCount():
            self.keys_form.removeRow(0)
        self.key_bars = {}
        for beta in keys:
            bar = QProgressBar()
            bar.setFormat("%v of %m pairs")
            self.key_bars[beta] = bar
            self.keys_form.addRow(f"β = {beta:g}°:", bar)

    def show_progress(self, progress) -> None:
        """Draw a `RunProgress` (None: nothing measured yet)."""
        if progress is None:
            return
        self._key_bars_for(tuple(beta for beta, _, _ in progress.key_angles))
        for beta, done, total in progress.key_angles:
            bar = self.key_bars[beta]
            bar.setRange(0, total)
            bar.setValue(done)
        total = progress.sparse_total
        self.sparse_bar.setRange(0, max(total or 1, 1))
        self.sparse_bar.setValue(min(progress.sparse_done, total or 0))
        self.sparse_bar.setFormat("%v of %m captures" if total is not None
                                  else "waiting for the pair choice")
        decision = progress.decision
        if decision is not None:
            self.pairs_label.setText("pairs (λ_o, λ_i): " + ", ".join(
                f"({o:g}, {i:g})" for o, i in decision["wavelength_pairs_nm"]) + " nm")
        else:
            self.pairs_label.setText("")
        self.phase_label.setText(progress.phase)

    def show_step(self, fraction, text: str) -> None:
        percent = "" if fraction is None else f"{100 * fraction:.0f} % · "
        self.step_label.setText(f"{percent}{text}")
