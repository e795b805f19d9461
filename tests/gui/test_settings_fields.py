"""Saved settings: one key → widget map saves and restores a tab's plain fields."""
from __future__ import annotations

from PySide6.QtCore import QSettings
from PySide6.QtWidgets import QCheckBox, QComboBox, QDoubleSpinBox, QLineEdit, QSpinBox

from widgets.common.settings_fields import restore_fields, save_fields


def fields():
    combo = QComboBox()
    combo.addItems(["a", "b", "c"])
    spin, double = QSpinBox(), QDoubleSpinBox()
    spin.setRange(0, 100)
    spin.setValue(5)
    double.setValue(0.5)
    return {"text": QLineEdit("default"), "count": spin, "ratio": double, "flag": QCheckBox(),
            "choice": combo}


def test_fields_round_trip_and_unusable_values_keep_the_defaults(qtbot, tmp_path):
    settings = QSettings(str(tmp_path / "s.ini"), QSettings.IniFormat)
    saved = fields()
    saved["text"].setText("0:150:5")
    saved["count"].setValue(42)
    saved["ratio"].setValue(0.25)
    saved["flag"].setChecked(True)
    saved["choice"].setCurrentIndex(2)
    save_fields(settings, saved)
    settings.sync()
    restored = fields()
    restore_fields(QSettings(str(tmp_path / "s.ini"), QSettings.IniFormat), restored)
    assert restored["text"].text() == "0:150:5" and restored["count"].value() == 42
    assert restored["ratio"].value() == 0.25 and restored["flag"].isChecked()
    assert restored["choice"].currentIndex() == 2
    # a foreign or hand-edited file: wrong types and indices out of range change nothing
    settings.setValue("count", "many")
    settings.setValue("choice", 7)
    settings.remove("text")
    kept = fields()
    restore_fields(settings, kept)
    assert kept["count"].value() == 5 and kept["choice"].currentIndex() == 0
    assert kept["text"].text() == "default"


def test_the_brrdf_tab_restores_what_it_saved(make_studio):
    def brrdf(window):
        return next(tab for tab in window.tabs if tab.key == "brrdf")

    first = make_studio(connect=False, tab=3)
    page = brrdf(first).sample_page
    page.angles_edit.setText("0:150:10")
    page.keys_edit.setText("0,60,150")
    page.target_radio.setChecked(True)
    page.saturate_check.setChecked(True)
    page.choose_resolution((320, 240))
    page.choose_bins(64)
    first.close()                                        # the window saves its tabs
    page = brrdf(make_studio(connect=False, tab=3)).sample_page
    assert page.angles_edit.text() == "0:150:10" and page.keys_edit.text() == "0,60,150"
    assert page.target_radio.isChecked() and not page.pairs_radio.isChecked()
    assert page.saturate_check.isChecked()
    assert page.resolution_combo.currentText() == "320 × 240"
    assert page.bins_combo.currentText().startswith("64³")
