"""The wizard's results page with its 3D view of the calibrated volume (a real VTK window)."""
from __future__ import annotations

import os

import numpy as np
import pytest

from tests.gui.test_calibration_wizard import calibration_tab, rig_studio  # noqa: F401

pytestmark = pytest.mark.xvfb


def test_results_page_draws_rays_and_sheets_in_3d(qtbot, rig_studio):  # noqa: F811
    tab = calibration_tab(rig_studio)
    tab.mount_target()
    qtbot.waitUntil(lambda: "mounted" in tab.status.text(), timeout=10000)
    tab.stack.setCurrentIndex(1)
    tab.capture_page.capture_button.click()
    qtbot.waitUntil(lambda: tab.model.report is not None, timeout=120000)
    rig_studio.resize(1500, 1000)
    tab.show_3d()
    view = tab.volume_view                     # the 3D view builds in the background
    qtbot.waitUntil(lambda: view.interactor is not None and
                    view._shown is tab.model.fit.calibration, timeout=60000)
    assert "sample rays" in view.label.text()
    qtbot.waitExposed(view.interactor)
    view.interactor.render()
    image = np.asarray(view.interactor.screenshot(return_img=True))[..., :3].astype(int)
    background = np.array([0x20, 0x20, 0x20])
    drawn = np.abs(image - background).sum(axis=-1) > 60
    assert drawn.mean() > 0.01, "nothing drawn in the 3D view"
    yellow = (image[..., 0] > 180) & (image[..., 1] > 150) & (image[..., 2] < 120)
    assert yellow.any(), "no viewing rays drawn"
    folder = os.environ.get("LTSTUDIO_SCREENSHOTS")
    if folder:
        rig_studio.grab().save(os.path.join(folder, "calibration-results.png"))
        tab.stack.setCurrentIndex(1)
        rig_studio.grab().save(os.path.join(folder, "calibration-detection.png"))
