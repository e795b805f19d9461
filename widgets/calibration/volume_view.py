"""The calibrated volume in 3D (pyvistaqt), built off the GUI thread.

The meshes (box, sample rays, sheets) are computed in a background task
(`processing.calibration.preview.volume_preview`); only adding them to the plotter happens on
the GUI thread, which takes milliseconds. The VTK window is created on first use.
"""
from __future__ import annotations

from PySide6.QtWidgets import QLabel, QVBoxLayout

from processing.calibration.preview import VolumePreview, volume_preview


class VolumeView:
    """Fills ``box`` (a layout) with a QtInteractor showing a calibration's volume."""

    def __init__(self, context, box: QVBoxLayout, label: QLabel):
        self.context, self.box, self.label = context, box, label
        self.interactor = None
        self._calibration = None
        self._shown = None
        self._task = None

    def show(self, calibration) -> None:
        """Build (in the background) and draw ``calibration``; nothing to do if it is shown."""
        if calibration is None or calibration is self._shown or (
                self._task is not None and calibration is self._calibration):
            return
        self._calibration = calibration
        self.label.setText("building the calibrated volume …")
        self._task = self.context.tasks.submit(
            volume_preview, args=(calibration,), name="Build the calibrated volume in 3D",
            on_return=lambda preview, c=calibration: self._draw(c, preview),
            on_error=lambda exc, _tb: self.label.setText(f"3D view failed: {exc}"))

    def _draw(self, calibration, preview: VolumePreview) -> None:
        self._task = None
        if calibration is not self._calibration:
            return
        if self.interactor is None:
            from pyvistaqt import QtInteractor

            self.interactor = QtInteractor(auto_update=False)
            self.interactor.setMinimumSize(200, 150)
            self.box.addWidget(self.interactor, 1)
        view = self.interactor
        view.clear()
        view.set_background("#202020")
        view.add_mesh(preview.box, style="wireframe", color="white")
        if preview.rays is not None:
            view.add_mesh(preview.rays, color="#ffd040", line_width=1)
        for _t, surface in preview.sheets:
            view.add_mesh(surface, color="#40a0ff", opacity=0.5)
        view.reset_camera()
        view.render()
        self._shown = calibration
        self.label.setText(f"calibrated volume: {preview.ray_count} sample rays (yellow), "
                           f"{len(preview.sheets)} sheets (blue)")

    def close(self) -> None:
        if self.interactor is not None:
            self.interactor.close()
