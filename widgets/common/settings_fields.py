"""A tab's plain input widgets saved to and restored from QSettings by one key → widget map.

The widget's own value is the default: a key never saved (or saved as something the widget
cannot take) leaves the widget as the tab built it, so the defaults live in one place.
"""
from __future__ import annotations

from PySide6.QtCore import QSettings
from PySide6.QtWidgets import (QAbstractButton, QComboBox, QDoubleSpinBox, QLineEdit, QSpinBox,
                               QWidget)


def field_value(widget: QWidget):
    """The value stored for ``widget``: text, number, checked flag or combo index."""
    if isinstance(widget, QLineEdit):
        return widget.text()
    if isinstance(widget, (QSpinBox, QDoubleSpinBox)):
        return widget.value()
    if isinstance(widget, QAbstractButton):
        return widget.isChecked()
    if isinstance(widget, QComboBox):
        return widget.currentIndex()
    raise TypeError(f"no settings field for a {type(widget).__name__}")


def save_fields(settings: QSettings, fields: dict[str, QWidget]) -> None:
    for key, widget in fields.items():
        settings.setValue(key, field_value(widget))


def restore_fields(settings: QSettings, fields: dict[str, QWidget]) -> None:
    """Each widget from its key; a missing or unusable value keeps the widget's own."""
    for key, widget in fields.items():
        value = settings.value(key, None)
        if value is None:
            continue
        try:
            if isinstance(widget, QLineEdit):
                widget.setText(str(value))
            elif isinstance(widget, QSpinBox):
                widget.setValue(int(value))
            elif isinstance(widget, QDoubleSpinBox):
                widget.setValue(float(value))
            elif isinstance(widget, QAbstractButton):
                widget.setChecked(str(value).lower() in ("true", "1"))
            elif isinstance(widget, QComboBox):
                index = int(value)
                if 0 <= index < widget.count():
                    widget.setCurrentIndex(index)
        except (TypeError, ValueError):
            continue                    # a hand-edited or foreign settings file: keep the default
