import pytest
from tests.gui.visibility import hidden_controls
from PySide6.QtWidgets import QScrollArea

@pytest.mark.parametrize("size", [(1400, 900), (1280, 800)])
def test_survey(make_studio, qtbot, size):
    window = make_studio()
    window.resize(*size)
    print("device panel hint", window.device_panel.sizeHint(), window.device_panel.width(), [window.device_panel.tree.columnWidth(c) for c in range(4)])
    for tab in range(4):
        window.tab_widget.setCurrentIndex(tab)
        qtbot.wait(200)
        print(f"\n=== {size} tab {tab} window {window.width()}x{window.height()}")
        for p in hidden_controls(window):
            if "SpaceTimeTab" in p and "cut off — 0×0" in p: continue
            print("  ", p)
        window.grab().save(f"/tmp/survey/tab{tab}-{size[0]}.png")
