"""The BRRDF tab's run page: the live image of the measurement and its progress — every pair at
each key angle, then the chosen pairs at the other angles. It only draws a
`devices.workflows.brrdf.RunProgress` the tab's timer pulls from the model."""
from __future__ import annotations

import math

import numpy as np
from PySide6.QtWidgets import (QFormLayout, QGroupBox, QLabel, QProgressBar, QVBoxLayout,
                               QWidget)

from widgets.common.layout import main_beside_column
from widgets.spacetime.live_view import LiveImageView


class RunPage(QWidget):
    """Live image (left), key-angle and sparse-angle progress (right)."""

    def __init__(self):
        super().__init__()
        self.view = LiveImageView()
        self.view.setMinimumSize(200, 150)
        self.view.frame_shown.connect(self._frame_shown)
        self.view.setToolTip("the newest frame of the measurement, its brightness scaled to "
                             "itself (an exposure series spans 1 ms … 16 s)")
        self.phase_label = QLabel("no measurement yet: press Measure")
        self.phase_label.setWordWrap(True)
        self.step_label = QLabel("")
        self.step_label.setWordWrap(True)
        self.keys_box = QGroupBox("Key angles")
        self.keys_form = QFormLayout(self.keys_box)
        self.sparse_bar = QProgressBar()
        self.sparse_bar.setFormat("%v of %m captures")
        self.sparse_bar.setRange(0, 1)
        self.sparse_bar.setValue(0)
        self.pairs_label = QLabel("")
        self.pairs_label.setWordWrap(True)
        self.key_bars: dict[float, QProgressBar] = {}
        sparse_box = QGroupBox("Other angles")
        sparse_layout = QVBoxLayout(sparse_box)
        sparse_layout.addWidget(self.sparse_bar)
        sparse_layout.addWidget(self.pairs_label)
        column = QVBoxLayout()
        column.addWidget(self.phase_label)
        column.addWidget(self.keys_box)
        column.addWidget(sparse_box)
        column.addWidget(self.step_label)
        column.addStretch(1)
        main_beside_column(self, self.view, column, min_width=260)

    def _frame_shown(self, index: int) -> None:
        """Scale the frame's brightness to itself (an HDR series spans 1 ms … 16 s: fixed
        levels would show most frames black) and say what it is of."""
        source = self.view.source
        _, frame = source.get() if source is not None else (index, None)
        if frame is None:
            return
        image = np.asarray(frame.image)
        extra = getattr(frame.meta, "extra", None) or {}
        black = float(extra.get("black_level_dn", 0.0))
        top = float(np.percentile(image[::2, ::2], 99.5)) if image.size else black
        self.view.image_item.setLevels((black, max(top, black + 8.0)))
        parts = []
        if extra.get("beta_rad") is not None:
            parts.append(f"β {math.degrees(extra['beta_rad']):.0f}°")
        if extra.get("emission_nm") is not None:
            parts.append(f"λ_o {extra['emission_nm']:g}")
        if extra.get("excitation_nm") is not None:
            parts.append(f"λ_i {extra['excitation_nm']:g} nm")
        if extra.get("source"):
            parts.append(str(extra["source"]))
        parts.append(f"{frame.meta.exposure_s:g} s")
        self.view.caption.setText(f"frame {index}: " + ", ".join(parts))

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
