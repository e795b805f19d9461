"""The guided scan's result: 2D previews (pyqtgraph), the model in 3D (pyvistaqt), export.

The previews and the 3D view are two tabs of the page's body (each gets the page's whole
height; "Show in 3D" turns to the 3D tab). The previews need no OpenGL window: a surface scan's merged mesh as three orthographic
projections with its open boundary in red, a volume's occupancy as three orthogonal slices.
The VTK view is created on first use ("Show in 3D", or when a result arrives with it open);
its whole scene — actors, mappers, colours — is built in a job (`build_scene`), so the GUI
thread only adds the finished actors and renders once: a surface mesh coloured by height
with its hole boundaries drawn thick in red, or a volume as its semi-transparent isosurface
with three orthogonal slices of the occupancy.
"""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import (QFileDialog, QGroupBox, QHBoxLayout, QPushButton, QTabWidget,
                               QVBoxLayout, QWidget)

from widgets.common.layout import wrapped

BOUNDARY_RGB = (1.0, 0.1, 0.1)
PREVIEW_POINTS = 20000
MESH_FILTER = "Meshes (*.ply *.stl *.obj)"
VOLUME_FILTER = "Volumes (*.ome.zarr *.tif *.vti)"


def _rgb_by_height(y: np.ndarray, colormap: str = "viridis") -> np.ndarray:
    import pyvista as pv

    low, high = (float(y.min()), float(y.max())) if len(y) else (0.0, 1.0)
    table = pv.LookupTable(colormap).values[:, :3]
    index = np.clip((y - low) * (255.0 / max(high - low, 1e-9)), 0, 255).astype(np.intp)
    return table[index]


def _direct_colour_actor(data, rgb: np.ndarray, *, opacity: float = 1.0):
    import pyvista as pv

    data["rgb"] = rgb
    mapper = pv.DataSetMapper(data)
    mapper.SetColorModeToDirectScalars()
    mapper.SetScalarModeToUsePointFieldData()
    mapper.SelectColorArray("rgb")
    mapper.ScalarVisibilityOn()
    actor = pv.Actor(mapper=mapper)
    actor.prop.opacity = opacity
    return actor


def build_scene(result) -> list:
    """The VTK actors that show ``result`` (a `ScanResult`); runs in a job, renders nothing."""
    import pyvista as pv

    from processing.mesh.export import to_polydata

    vertices = np.asarray(result.vertices, np.float64)
    faces = np.asarray(result.faces, np.int64)
    mesh = to_polydata(vertices, faces)
    if result.volume is None:
        actors = [_direct_colour_actor(mesh, _rgb_by_height(vertices[:, 1]))]
        edges = np.asarray(result.boundary_edges, np.int64)
        if len(edges):
            lines = np.column_stack([np.full(len(edges), 2), edges]).ravel()
            boundary = pv.PolyData(vertices, lines=lines)
            actor = pv.Actor(mapper=pv.DataSetMapper(boundary))
            actor.prop.color = BOUNDARY_RGB
            actor.prop.line_width = 2.0
            actors.append(actor)
        return actors
    volume = result.volume
    occupancy = np.asarray(volume.occupancy, np.float32)
    z, y, x = occupancy.shape
    image = pv.ImageData(dimensions=(x, y, z), spacing=(volume.voxel_mm,) * 3,
                         origin=tuple(float(o) for o in volume.origin_mm))
    image.point_data["occupancy"] = occupancy.ravel()        # x fastest, as VTK orders it
    actors = []
    if len(vertices):
        actors.append(_direct_colour_actor(mesh, _rgb_by_height(vertices[:, 1], "plasma"),
                                           opacity=0.35))
    table = pv.LookupTable("gray")
    table.scalar_range = (0.0, 1.0)
    for block in image.slice_orthogonal():
        mapper = pv.DataSetMapper(block)
        mapper.lookup_table = table
        mapper.scalar_range = (0.0, 1.0)
        mapper.SetScalarModeToUsePointFieldData()
        mapper.SelectColorArray("occupancy")
        mapper.ScalarVisibilityOn()
        actors.append(pv.Actor(mapper=mapper))
    return actors


class ResultPage(QWidget):
    """Step 6: the caption, the previews, the 3D view and the export buttons."""

    def __init__(self, jobs, parent: QWidget | None = None):
        super().__init__(parent)
        self.jobs = jobs
        self.result = None
        self.view3d = None
        self.drawn = None                    # the result the 3D scene shows
        self.actors: list = []
        self.caption = wrapped("no result yet: scan, or open a recorded scan")
        self.show3d_button = QPushButton("Show in 3D")
        self.export_mesh_button = QPushButton("Export mesh…")
        self.export_volume_button = QPushButton("Export volume…")
        self.previews = pg.GraphicsLayoutWidget()
        self.previews.setMinimumHeight(120)
        self.preview_plots = [self.previews.addPlot(row=0, col=i) for i in range(3)]
        for plot in self.preview_plots:
            plot.setAspectLocked(True)
            plot.setMenuEnabled(False)
            plot.invertY(True)
        self.preview_items: list = []
        buttons = QHBoxLayout()
        for button in (self.show3d_button, self.export_mesh_button, self.export_volume_button):
            buttons.addWidget(button)
        buttons.addStretch(1)
        self.view_box = QGroupBox()            # the tab says "3D"
        self._view_column = QVBoxLayout(self.view_box)
        self.view_label = wrapped("press Show in 3D (the 3D view starts on first use)")
        self._view_column.addWidget(self.view_label)
        self.views = QTabWidget()             # 2D previews | 3D: the 3D view gets the room
        self.views.addTab(self.previews, "Previews (2D)")
        self.views.addTab(self.view_box, "3D")
        column = QVBoxLayout(self)
        column.addWidget(self.caption)
        column.addLayout(buttons)
        column.addWidget(self.views, 1)
        self.show3d_button.clicked.connect(self.ensure_view)
        self._enable()

    def _enable(self) -> None:
        result = self.result
        self.export_mesh_button.setEnabled(result is not None)
        self.export_volume_button.setEnabled(result is not None and result.volume is not None)

    # previews ----------------------------------------------------------------------------------
    def show_result(self, result) -> None:
        """Show ``result`` (None: clear): caption, previews, and the 3D scene if it is open."""
        self.result = result
        self._enable()
        for plot in self.preview_plots:
            plot.clear()
        if result is None:
            self.caption.setText("no result yet: scan, or open a recorded scan")
            return
        self.caption.setText(result.summary())
        if result.volume is None:
            self._preview_surface(result)
        else:
            self._preview_volume(result.volume)
        if self.view3d is not None:
            self._build()

    def _preview_surface(self, result) -> None:
        vertices = np.asarray(result.vertices)
        step = max(1, len(vertices) // PREVIEW_POINTS)
        sample = vertices[::step]
        edges = np.asarray(result.boundary_edges)
        rim = vertices[np.unique(edges)] if len(edges) else np.zeros((0, 3))
        for plot, (a, b), title in zip(self.preview_plots, ((0, 1), (2, 1), (0, 2)),
                                       ("front (x, y)", "side (z, y)", "top (x, z)")):
            plot.setTitle(title)
            plot.addItem(pg.ScatterPlotItem(sample[:, a], sample[:, b], size=2, pen=None,
                                            brush=pg.mkBrush(90, 170, 255, 160)))
            plot.addItem(pg.ScatterPlotItem(rim[:, a], rim[:, b], size=3, pen=None,
                                            brush=pg.mkBrush(255, 40, 40, 230)))

    def _preview_volume(self, volume) -> None:
        occupancy = np.asarray(volume.occupancy, np.float32)
        z, y, x = (n // 2 for n in occupancy.shape)
        for plot, image, title in zip(self.preview_plots,
                                      (occupancy[z], occupancy[:, y, :], occupancy[:, :, x]),
                                      ("slice z (y, x)", "slice y (z, x)", "slice x (z, y)")):
            plot.setTitle(title)
            item = pg.ImageItem(image, axisOrder="row-major")
            item.setLevels((0.0, 1.0))
            plot.addItem(item)

    # 3D ----------------------------------------------------------------------------------------
    def ensure_view(self) -> None:
        """Create the VTK view (first use) and draw the result in it."""
        if self.view3d is None:
            from pyvistaqt import QtInteractor

            self.view3d = QtInteractor(auto_update=False)
            self.view3d.setMinimumSize(200, 120)
            self._view_column.addWidget(self.view3d, 1)
        self.views.setCurrentWidget(self.view_box)
        self._build()

    def _build(self) -> None:
        result = self.result
        if result is None:
            self.view_label.setText("no result to show yet")
            return
        self.view_label.setText("building the 3D scene …")
        self.jobs.submit(lambda: build_scene(result), name="Build the scan's 3D scene",
                         on_done=lambda actors: self._draw(result, actors),
                         on_error=lambda exc: self.view_label.setText(f"3D view failed: {exc}"))

    def _draw(self, result, actors: list) -> None:
        if result is not self.result or self.view3d is None:
            return                           # a newer result arrived meanwhile
        view = self.view3d
        view.clear()
        view.set_background("#202020")
        for actor in actors:
            view.add_actor(actor, reset_camera=False, render=False)
        view.renderer.ResetCamera()
        self.actors, self.drawn = actors, result
        self.view_label.setText(
            "merged mesh coloured by height, hole boundaries in red" if result.volume is None
            else "volume: isosurface (semi-transparent) and three orthogonal slices")
        view.render()

    # export ------------------------------------------------------------------------------------
    def ask_export(self, volume: bool) -> str | None:
        path, _ = QFileDialog.getSaveFileName(self, "Export volume" if volume else "Export mesh",
                                              "", VOLUME_FILTER if volume else MESH_FILTER)
        return path or None

    def close_view(self) -> None:
        if self.view3d is not None:
            self.view3d.close()
