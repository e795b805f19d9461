import tomllib, tomli_w
import pytest
from tests.gui.visibility import hidden_controls
from devices.workflows.calibration import CalibrationState

@pytest.mark.xvfb
def test_survey(make_studio, qtbot, tmp_path):
    from resources import VIRTUAL_PROFILE
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=160, height=120)
    data["sheet_projector"].update(sheet_count=24)
    path = tmp_path / "p.toml"; path.write_text(tomli_w.dumps(data))
    window = make_studio(profile=str(path), tab=0, connect=False)
    from widgets.calibration.tab import CalibrationTab
    tab = window.findChild(CalibrationTab)
    window.context.devices.connect_all()
    qtbot.waitUntil(lambda: not window.context.tasks.active, timeout=30000)
    def survey(name):
        for size in ((1400, 900), (1280, 800)):
            window.resize(*size); qtbot.wait(300)
            print(f"\n=== {name} {size} window {window.width()}x{window.height()}")
            for p in hidden_controls(window):
                if "TaskRow" in p: continue
                print("  ", p)
            window.grab().save(f"/tmp/survey/wiz-{name}-{size[0]}.png")
    tab.model.start_fit("/tmp/dmg/cal4")
    qtbot.waitUntil(lambda: tab.model.state is CalibrationState.RESULTS, timeout=120000)
    tab.show_3d()
    qtbot.waitUntil(lambda: tab.volume_view.interactor is not None and "calibrated volume:" in tab.results_page.volume_label.text(), timeout=60000)
    survey("results-3d")
