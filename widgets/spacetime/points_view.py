"""The space-time tab's 3D page: the triangulated surface points as a point cloud.

The VTK view is created on first use (VTK is slow to start). The whole scene object — the
point cloud, its colours (height, viridis) already mapped to RGB, its mapper and actor — is
built in a job, off the GUI thread; the GUI thread only adds the finished actor and renders
once. Measured under Xvfb (software OpenGL, loaded 2-core machine): pyvista's ``add_mesh``
with a scalar colour map held the GUI thread 2.2 s for 200 000 points; adding the prebuilt
actor takes about 1 ms and the one render 0.4 s for the ~90 000 points of a 640×480 sweep.
"""
from __future__ import annotations

import numpy as np
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

EMPTY_TEXT = "choose a calibration file to see the triangulated points"


def build_point_actor(points: np.ndarray, *, point_size: float = 2.0):
    """A VTK actor of ``points`` (N, 3) mm coloured by height y (runs in a job: nothing here
    renders; the colours are RGB already, so the render maps no scalars)."""
    import pyvista as pv

    cloud = pv.PolyData(np.ascontiguousarray(points, np.float32))
    y = cloud.points[:, 1]
    low, high = (float(y.min()), float(y.max())) if len(y) else (0.0, 1.0)
    table = pv.LookupTable("viridis").values[:, :3]
    index = np.clip((y - low) * (255.0 / max(high - low, 1e-9)), 0, 255).astype(np.intp)
    cloud["rgb"] = table[index]
    mapper = pv.DataSetMapper(cloud)
    mapper.SetColorModeToDirectScalars()
    mapper.SetScalarModeToUsePointFieldData()
    mapper.SelectColorArray("rgb")
    mapper.ScalarVisibilityOn()
    actor = pv.Actor(mapper=mapper)
    actor.prop.point_size = point_size
    return actor


class PointsPage(QWidget):
    """A label and, once `ensure_view` ran, a VTK view of the points `show_points` gets."""

    def __init__(self, jobs, parent: QWidget | None = None):
        super().__init__(parent)
        self.jobs = jobs
        self.view3d = None
        self.label = QLabel(EMPTY_TEXT)
        self.label.setWordWrap(True)
        self._box = QVBoxLayout(self)
        self._box.addWidget(self.label)
        self._points: np.ndarray | None = None
        self.drawn: np.ndarray | None = None         # the points the scene shows

    def ensure_view(self) -> None:
        if self.view3d is None:
            from pyvistaqt import QtInteractor

            self.view3d = QtInteractor(auto_update=False)
            self.view3d.setMinimumSize(200, 150)
            self._box.addWidget(self.view3d, 1)

    def set_message(self, text: str) -> None:
        self.label.setText(text)

    def show_points(self, points: np.ndarray | None) -> None:
        """Draw ``points`` (None: clear); the cloud is built in a job."""
        self._points = points
        if self.view3d is None:
            return
        if points is None or not len(points):
            self._draw(points, None)
            return
        self.label.setText(f"building the 3D view of {len(points)} points…")
        self.jobs.submit(lambda: build_point_actor(points), name="Build 3D point cloud",
                         on_done=lambda actor: self._draw(points, actor))

    def _draw(self, points: np.ndarray | None, actor) -> None:
        if points is not self._points or self.view3d is None:
            return                              # newer points arrived meanwhile
        view = self.view3d
        view.clear()
        view.set_background("#202020")
        if actor is not None:
            view.add_actor(actor, reset_camera=False, render=False)
            view.renderer.ResetCamera()            # VTK's: fits the bounds without a render
            self.label.setText(f"{len(points)} triangulated points (object frame, mm)")
        elif points is not None:
            self.label.setText("no surface point triangulates inside the calibrated volume")
        self.drawn = points
        view.render()

    def close_view(self) -> None:
        if self.view3d is not None:
            self.view3d.close()
