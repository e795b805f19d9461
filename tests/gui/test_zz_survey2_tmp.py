import tomllib, tomli_w
import pytest
from tests.gui.visibility import hidden_controls
from devices.workflows.calibration import CalibrationState

def test_survey(make_studio, qtbot, tmp_path):
    from resources import VIRTUAL_PROFILE
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=160, height=120)
    data["turntable"].update(speed_deg_per_s=720.0)
    data["sheet_projector"].update(sheet_count=24)
    path = tmp_path / "p.toml"; path.write_text(tomli_w.dumps(data))
    window = make_studio(profile=str(path), tab=0)
    from widgets.calibration.tab import CalibrationTab
    tab = window.findChild(CalibrationTab)
    def survey(name):
        for size in ((1400, 900), (1280, 800)):
            window.resize(*size); qtbot.wait(150)
            print(f"\n=== {name} {size} window {window.width()}x{window.height()}")
            for p in hidden_controls(window):
                if "TaskRow" in p: continue
                print("  ", p)
            window.grab().save(f"/tmp/survey/wiz-{name}-{size[0]}.png")
    survey("target")
    tab.target_page.to_capture_button.click()
    survey("capture")
    tab.mount_target()
    qtbot.waitUntil(lambda: tab.model.state is CalibrationState.LIVE, timeout=60000)
    qtbot.wait(1500)
    survey("capture-live")
    tab.model.stop_live_grid()
    qtbot.waitUntil(lambda: not tab.model.live_running, timeout=10000)
    tab.model.start_fit("/tmp/dmg/cal4")
    qtbot.waitUntil(lambda: tab.model.state is CalibrationState.RESULTS, timeout=120000)
    qtbot.wait(300)
    survey("results")
    tab.results_page.plots.setCurrentIndex(1)
    survey("results-sheets")
    tab.results_page.to_validation_button.click()
    survey("validation")
    tab.validation_page.validate_button.click()
    qtbot.waitUntil(lambda: tab.model.validation is not None or "c00000" in tab.status.text(), timeout=180000)
    qtbot.wait(300)
    print(tab.status.text())
    survey("validation-done")
