"""The calibration report as text (`session_fit.report_lines`): the CLI's lines and the
wizard's emphasised ones come from the one formatter."""
from __future__ import annotations

import html

from processing.calibration.session_fit import report_lines

REPORT = {"calibration": "out/c.npz", "pixels_calibrated": 26598, "ray_rms_mm": 2.3e-7,
          "orientations_deg": [0.0, 180.0], "sheets": 12, "model": "eq3.4-t3",
          "sheet_rms_mm": 0.024255, "model_reason": "t3 predicts held-out sheets <better>",
          "fit_s": 0.334, "warnings": ["sheet(s) 17 seen at one orientation only"],
          "ground_truth": {"ray_error_mm": 0.01791, "triangulation_error_mm": 0.03994,
                           "baseline": {"ray_error_mm": 0.0048, "triangulation_error_mm": 0.8234,
                                        "triangulation_error_ratio": 20.6}}}


def test_the_plain_lines_are_the_command_line_report():
    assert report_lines(REPORT) == [
        "calibration  out/c.npz",
        "pixels       26598 calibrated",
        "ray fit      RMS 0.0000 mm  (0 with two orientations: a line through two points)",
        "sheets       12 used, model eq3.4-t3, RMS 0.0243 mm",
        "             t3 predicts held-out sheets <better>",
        "fit          0.33 s",
        "warning      sheet(s) 17 seen at one orientation only",
        "ground truth ray error 0.0179 mm, triangulation error 0.0399 mm",
        "baseline     (pinhole + planar sheets) ray error 0.0048 mm, triangulation error "
        "0.8234 mm (20.6×)"]


def test_the_wizard_escapes_the_text_and_emphasises_the_key_figures():
    report = {k: v for k, v in REPORT.items() if k not in ("calibration", "ground_truth")}
    report["orientations_deg"] = [0.0, 90.0, 180.0]
    lines = report_lines(report, escape=html.escape, emphasis=lambda s: f"<b>{s}</b>")
    assert lines[:4] == ["pixels       <b>26598</b> calibrated",
                         "ray fit      RMS 0.0000 mm",
                         "sheets       12 used, model <b>eq3.4-t3</b>, RMS 0.0243 mm",
                         "             t3 predicts held-out sheets &lt;better&gt;"]
    truth = report_lines(REPORT, emphasis=str.upper)[-2]
    assert truth == "ground truth ray error 0.0179 MM, triangulation error 0.0399 MM"


def test_the_mode_line_and_leaving_it_to_the_wizard_s_title():
    report = dict(REPORT, mode="volume")
    lines = report_lines(report)
    assert lines[1] == ("mode         volume scan (projector through the side wall, "
                        "index-matched liquid)")
    assert report_lines(report, with_mode=False) == report_lines(REPORT)
