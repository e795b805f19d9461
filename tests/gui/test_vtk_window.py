"""A real VTK render window inside Qt (pyvistaqt) under Xvfb: the base every 3D view builds on."""
from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.xvfb


def test_qtinteractor_renders_a_sphere_in_a_real_window(qtbot):
    import pyvista as pv
    from pyvistaqt import QtInteractor

    view = QtInteractor(auto_update=False)
    qtbot.addWidget(view)
    try:
        view.resize(320, 240)
        view.show()
        qtbot.waitExposed(view)
        view.set_background("black")
        view.add_mesh(pv.Sphere(radius=1.0), color="white", lighting=False)
        view.reset_camera()
        view.render()
        image = np.asarray(view.screenshot(return_img=True))
        assert image.shape[:2] == (240, 320)
        centre = image[120, 160, :3].astype(int)
        corner = image[2, 2, :3].astype(int)
        assert centre.min() > 200, f"sphere not drawn at the centre: {centre}"
        assert corner.max() < 30, f"background not black: {corner}"
    finally:
        view.close()
