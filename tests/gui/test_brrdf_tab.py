"""The BRRDF planning tab in the studio on its default profile (the FIRS rig, no goniometer
camera): it plans, measures a small bispectral BRRDF on the virtual goniometer's own devices,
and ends with the reconstruction against the ground truth and the rendering previews on
screen; bad input leaves it usable."""
from __future__ import annotations

import re

from PySide6.QtCore import Qt

from devices.workflows.brrdf import BrrdfState
from processing.brrdf.render import PREVIEW_ILLUMINANTS, REPRESENTATIONS
from widgets.brrdf.tab import BrrdfTab

TIMEOUT_MS = 300_000


def small_plan(tab: BrrdfTab) -> None:
    """Six angles, three of them key angles, 64 × 48 pixels, 16³ bins: a run of seconds."""
    page = tab.sample_page
    page.angles_edit.setText("0:150:30")
    page.keys_edit.setText("0,60,150")
    page.choose_resolution((64, 48))
    page.choose_bins(16)


def brrdf_tab(window) -> BrrdfTab:
    tab = window.findChild(BrrdfTab)
    window.tab_widget.setCurrentWidget(tab)
    return tab


def delta_e(tab: BrrdfTab, light: str, representation: str) -> float:
    text = tab.previews_page.delta_e_text(light, representation)
    return float(re.search(r"ΔE ([0-9.]+)", text).group(1))


def measure_small(qtbot, window) -> BrrdfTab:
    """Plan and run the small measurement through the tab's buttons; returns the tab when the
    reconstruction and the previews are done."""
    tab = brrdf_tab(window)
    small_plan(tab)
    qtbot.mouseClick(tab.estimate_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: tab.model.state is BrrdfState.PLANNED, timeout=TIMEOUT_MS)
    qtbot.mouseClick(tab.measure_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: tab.model.state is BrrdfState.MEASURING, timeout=TIMEOUT_MS)
    qtbot.waitUntil(lambda: tab.model.state is BrrdfState.DONE
                    and not window.context.tasks.active, timeout=TIMEOUT_MS)
    return tab


def test_the_tab_plans_measures_and_shows_the_reconstruction_and_previews(qtbot, make_studio):
    window = make_studio(tab=3)
    tab = brrdf_tab(window)
    assert "virtual goniometer's own devices" in tab.devices_label.text()
    small_plan(tab)
    qtbot.mouseClick(tab.estimate_button, Qt.LeftButton)
    assert tab.model.state is BrrdfState.PLANNING, tab.status.text()
    qtbot.waitUntil(lambda: tab.model.state is not BrrdfState.PLANNING, timeout=TIMEOUT_MS)
    assert tab.model.state is BrrdfState.PLANNED, tab.status.text()
    page = tab.estimate_page
    assert tab.pages.currentWidget() is page
    # 3 key angles × 170 pairs + 3 other angles × 5 pairs, of 6 × 170
    assert "planned <b>525</b> of 1020" in page.labels["captures"].text()
    assert re.search(r"<b>[0-9.]+ : 1</b>", page.labels["speedup"].text())
    assert len(tab.pairs_page.chosen.data) == 5

    qtbot.mouseClick(tab.measure_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: tab.model.state is BrrdfState.MEASURING, timeout=TIMEOUT_MS)
    assert tab.pages.currentWidget() is tab.run_page
    assert tab.cancel_button.isEnabled() and not tab.measure_button.isEnabled()
    qtbot.waitUntil(lambda: tab.run_page.view.shown_index >= 0, timeout=TIMEOUT_MS)
    assert "frame" in tab.run_page.view.caption.text()        # the live image
    qtbot.waitUntil(lambda: tab.model.state is BrrdfState.DONE
                    and not window.context.tasks.active, timeout=TIMEOUT_MS)
    run = tab.run_page
    assert [bar.value() for bar in run.key_bars.values()] == [170, 170, 170]
    assert run.sparse_bar.value() == run.sparse_bar.maximum() == 15

    # the reconstruction against the ground truth, on screen
    rec = tab.reconstruction_page
    assert tab.pages.currentWidget() is rec and rec.isVisible()
    truth = tab.model.outcome.reconstruction.ground_truth
    assert truth.relative_rms_error_diffuse <= 0.05
    assert f"{truth.relative_rms_error_diffuse:.4f}" in rec.figures.text()
    assert rec.angle_combo.currentText() == "90°"             # an intermediate, non-key angle
    shown = [item.image for item in rec.image_items]
    assert all(image is not None and image.shape == (48, 64) for image in shown)
    assert rec.export_button.isEnabled()
    # the PCA and the pairs the key angles chose
    decision = tab.model.pca
    assert len(tab.pairs_page.chosen.data) == len(decision.pairs) == 5
    assert tab.pca_page.map_images[0].image.shape == (17, 18)

    # the previews: every illuminant × representation, ΔE2000 beside each
    tab.pages.setCurrentWidget(tab.previews_page)
    assert tab.previews_page.grid.isVisible()
    for light in PREVIEW_ILLUMINANTS:
        for representation in REPRESENTATIONS:
            image = tab.previews_page.items[light, representation].image
            assert image is not None and image.shape == (160, 160, 3)
    assert tab.previews_page.delta_e_text("D65", "bispectral") == "reference"
    previews = tab.model.previews
    assert delta_e(tab, "D65", "rgbxrgb") == round(previews.delta_e["D65", "rgbxrgb"]["mean"], 2)
    # the fluorescent yellow: the reduced RGB×RGB is closer to the bispectral than the integrated
    assert delta_e(tab, "D65", "rgbxrgb-reduced") < delta_e(tab, "D65", "rgbxrgb")


def test_bad_input_gives_one_line_and_leaves_the_tab_usable(qtbot, make_studio, tmp_path):
    from resources import resource_path

    window = make_studio(tab=3)
    tab = brrdf_tab(window)
    notifications = window.notification_panel.list
    before = notifications.topLevelItemCount()
    garbled = tmp_path / "garbled.BFC"
    garbled.write_text(resource_path("materials", "TEXTYELL.BFC").read_text()[:3000])
    tab.model.choose_material(str(garbled))
    qtbot.waitUntil(lambda: "garbled.BFC: line" in tab.status.text(), timeout=30000)
    assert "c00000" in tab.status.text() and "<br>" not in tab.status.text()
    assert tab.sample_page.material_combo.currentText() == "TEXTYELL"
    qtbot.waitUntil(lambda: notifications.topLevelItemCount() == before + 1, timeout=5000)
    tab.model.open_session(tmp_path)                       # not a session
    qtbot.waitUntil(lambda: "not" in tab.status.text() and str(tmp_path) in tab.status.text(),
                    timeout=30000)
    tab.sample_page.keys_edit.setText("0,47")              # 47° is not among the angles
    qtbot.mouseClick(tab.estimate_button, Qt.LeftButton)
    assert "47° are not among the angles" in tab.status.text()
    for button in (tab.estimate_button, tab.measure_button, tab.open_button):
        assert button.isEnabled()
    assert tab.model.state is BrrdfState.SETUP
