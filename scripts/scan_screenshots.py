"""Screenshots of every stage of a guided scan, for a person to look at.

    xvfb-run -a -s "-screen 0 1920x1200x24" env QT_QPA_PLATFORM=xcb \\
        .venv/bin/python scripts/scan_screenshots.py OUT_FOLDER

Runs the studio at 1280 × 800 on a small virtual rig (320 × 240, 48 sheets) with the
calibration of the rig's true geometry (`tests.calibrations.write_rig_truth_calibration`), clicks through the Guided scan tab — mode and object,
orientations and sheets, calibration, the scan while it records, the reconstruction, the
merged mesh in 3D — then scans the rig's ``cylinders`` in volume mode with the calibration of
the rig's true geometry (`tests.calibrations.write_rig_truth_calibration`) to its slices and
its volume in 3D, saving a PNG of the window (``widget.grab()``) at each stage:
1-object.png … 12-volume-3d.png.
"""
from __future__ import annotations

import os
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import tomli_w

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

WIDTH, HEIGHT, SHEETS = 320, 240, 48


def wait(condition, timeout_s: float = 180.0) -> None:
    """Let the event loop run until ``condition()`` (a script, not a slot: qWait is fine)."""
    from PySide6.QtTest import QTest

    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError("the studio did not get there in time")
        QTest.qWait(50)


def main(out: Path) -> int:
    from PySide6.QtWidgets import QApplication

    from app.gui import create_studio
    from devices.workflows.scan import ScanState
    from resources import VIRTUAL_PROFILE
    from tests.calibrations import write_rig_truth_calibration
    from widgets.scan.tab import ScanTab

    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="scan-shots-"))
    os.environ["LTSTUDIO_SESSIONS_DIR"] = str(work / "sessions")     # not the user's folder
    os.environ["XDG_CONFIG_HOME"] = str(work / "config")             # nor their settings
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=WIDTH, height=HEIGHT)
    data["sheet_projector"].update(sheet_count=SHEETS)
    data["turntable"].update(speed_deg_per_s=720.0)
    profile = work / "small.toml"
    profile.write_text(tomli_w.dumps(data))
    calib = write_rig_truth_calibration(work / "calib.npz", None, WIDTH, HEIGHT, "surface",
                                        SHEETS, terms="cubic")
    app = QApplication.instance() or QApplication(sys.argv[:1])
    context, window = create_studio(profile, None)
    window.resize(1280, 800)
    window.show()
    context.devices.connect_all()
    wait(lambda: not context.tasks.active)
    tab = window.findChild(ScanTab)
    window.tab_widget.setCurrentWidget(tab)

    def shot(name: str) -> None:
        wait(lambda: True, 0)
        from PySide6.QtTest import QTest

        QTest.qWait(300)
        window.grab().save(str(out / name), "PNG")
        print(out / name)

    tab.object_page.mode_combo.setCurrentText("surface")
    tab.object_page.object_combo.setCurrentText("sphere")
    shot("1-object.png")
    tab.go_to(1)
    tab.orientations_page.orientations_edit.setText("0, 120, 240")
    tab.orientations_page.sheets_spin.setValue(SHEETS)
    shot("2-orientations.png")
    tab.go_to(2)
    tab.choose_calibration(str(calib))
    wait(lambda: "✓" in tab.calibration_page.check_label.text())
    shot("3-calibration.png")
    tab.go_to(3)
    tab.scan_page.start_button.click()
    wait(lambda: tab.model.sweep_view is not None and tab.model.sweep_view.orientation == 1
         and tab.model.sweep_view.stack.count > SHEETS // 2)
    shot("4-scanning.png")
    wait(lambda: tab.model.state is ScanState.RESULT or (
        tab.model.state is ScanState.SETUP and tab.model.session is not None))
    tab.go_to(4)
    shot("5-reconstruction.png")
    tab.go_to(5)
    tab.result_page.show3d_button.click()
    wait(lambda: tab.result_page.drawn is tab.model.result)
    shot("6-surface-result.png")
    # the volume path: a scan of the rig's cylinders with the calibration of its true geometry
    volume_calib = write_rig_truth_calibration(work / "truth.npz", None, WIDTH, HEIGHT,
                                               "volume", SHEETS)
    tab.go_to(0)
    tab.object_page.mode_combo.setCurrentText("volume")
    tab.object_page.object_combo.setCurrentText("cylinders")
    shot("7-volume-object.png")
    tab.go_to(1)
    tab.orientations_page.orientations_edit.setText("0")
    tab.reconstruction_page.voxel_spin.setValue(0.25)
    tab.choose_calibration(str(volume_calib))
    wait(lambda: tab.calibration_page.path_edit.text() == str(volume_calib)
         and "✓" in tab.calibration_page.check_label.text())
    tab.go_to(2)
    shot("8-volume-calibration.png")
    previous = tab.model.result
    tab.go_to(3)
    tab.scan_page.start_button.click()
    wait(lambda: tab.model.sweep_view is not None and tab.model.result is None
         and tab.model.sweep_view.stack.count > SHEETS // 2)
    shot("9-volume-scanning.png")
    wait(lambda: tab.model.state is ScanState.RESULT and tab.model.result is not previous
         and tab.result_page.drawn is tab.model.result)
    tab.go_to(4)
    shot("10-volume-reconstruction.png")
    tab.go_to(5)
    tab.result_page.views.setCurrentIndex(0)
    shot("11-volume-slices.png")
    tab.result_page.views.setCurrentIndex(1)
    shot("12-volume-3d.png")
    window.close()
    context.shutdown(10.0)
    app.quit()
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    sys.exit(main(Path(sys.argv[1])))
