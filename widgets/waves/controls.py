"""Small input widgets of the Wave-synthesis tab: a roughness field with its slider, and the
frequency table. They only show values and report edits; the model decides."""
from __future__ import annotations

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QDoubleSpinBox, QHBoxLayout, QHeaderView, QSlider, QTableWidget,
                               QTableWidgetItem, QWidget)

SLIDER_STEPS = 3000                     # α resolution 1e-4 over 0 … 0.3


class RoughnessControl(QWidget):
    """Slider and field for one axis' roughness (α, σ or ρ) within 0 … maximum; `set_value`
    and `set_maximum` update both with signals blocked, ``changed`` reports the user's edit."""

    changed = Signal(float)

    def __init__(self, name: str, parent: QWidget | None = None):
        super().__init__(parent)
        self._maximum = 1.0
        self.slider = QSlider(Qt.Horizontal)
        self.slider.setObjectName(f"slider-{name}")
        self.slider.setRange(0, SLIDER_STEPS)
        self.spin = QDoubleSpinBox()
        self.spin.setObjectName(f"spin-{name}")
        self.spin.setDecimals(4)
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.slider, 1)
        layout.addWidget(self.spin)
        self.slider.valueChanged.connect(
            lambda v: self._edited(v * self._maximum / SLIDER_STEPS))
        self.spin.valueChanged.connect(self._edited)

    def value(self) -> float:
        return self.spin.value()

    def set_maximum(self, maximum: float) -> None:
        self._maximum = max(float(maximum), 1e-9)
        self.spin.blockSignals(True)
        self.spin.setRange(0.0, self._maximum)
        self.spin.setSingleStep(self._maximum / 60)
        self.spin.blockSignals(False)

    def set_value(self, value: float) -> None:
        for widget, v in ((self.spin, value),
                          (self.slider, int(round(value / self._maximum * SLIDER_STEPS)))):
            widget.blockSignals(True)
            widget.setValue(v)
            widget.blockSignals(False)

    def _edited(self, value: float) -> None:
        self.set_value(value)
        self.changed.emit(self.value())


class FrequencyTable(QTableWidget):
    """One column of frequencies (Hz) per axis; ``edited(x, y)`` once both columns hold a
    usable set (positive numbers; blank or bad cells are skipped)."""

    edited = Signal(list, list)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(5, 2, parent)
        self.setHorizontalHeaderLabels(["x (left)", "y (right)"])
        self.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
        self.verticalHeader().setDefaultSectionSize(22)
        self.itemChanged.connect(self._changed)
        self._fit_rows(5)

    def _fit_rows(self, rows: int) -> None:
        """As tall as ``rows`` rows (at most 5; more scroll), so the buttons below stay in view."""
        shown = min(max(rows, 1), 5)
        height = (self.horizontalHeader().sizeHint().height() + 2 * self.frameWidth()
                  + shown * self.verticalHeader().defaultSectionSize())
        self.setFixedHeight(height)

    def show_sets(self, frequencies_x_hz, frequencies_y_hz) -> None:
        self.blockSignals(True)
        rows = max(len(frequencies_x_hz), len(frequencies_y_hz))
        self.setRowCount(rows)
        self._fit_rows(rows)
        for col, values in enumerate((frequencies_x_hz, frequencies_y_hz)):
            for row in range(rows):
                text = f"{values[row]:g}" if row < len(values) else ""
                self.setItem(row, col, QTableWidgetItem(text))
        self.blockSignals(False)

    def column_values(self, col: int) -> list[float]:
        values = []
        for row in range(self.rowCount()):
            item = self.item(row, col)
            try:
                value = float(item.text()) if item and item.text().strip() else None
            except ValueError:
                value = None
            if value is not None and value > 0:
                values.append(value)
        return values

    def _changed(self, _item) -> None:
        x, y = self.column_values(0), self.column_values(1)
        if x and y:
            self.edited.emit(x, y)
