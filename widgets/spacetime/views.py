"""Linked space-time views (seed Fig. 3.13): frame + scanline, S_v(u, t), S_u(v, t), g_t, g_u,
depth map t(u, v), with the detected surface points drawn on the slices and on the frame.

The views never read device data: `SpaceTimeViews.show` gets a stack (`SpaceTimeStack`), the
depth map to overlay and the current frame t, and redraws; the tab calls it from a QTimer.
Moving the scanline (v) or column (u) cursor on any view moves it on all of them.
"""
from __future__ import annotations

import time

import cv2
import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Signal
from PySide6.QtWidgets import QVBoxLayout, QWidget

from processing.spacetime.stack import SpaceTimeStack, slice_gradients

POINT_BRUSH = pg.mkBrush(255, 40, 40, 220)


def _gray8(image: np.ndarray, white: float) -> np.ndarray:
    """``image`` scaled so 0 … ``white`` becomes 0 … 255 (uint8, saturating; OpenCV, no GIL).

    pyqtgraph draws uint8 images without its own per-pixel rescale, which at GUI rate is the
    display's largest cost for 640 × 480 frames.
    """
    return cv2.convertScaleAbs(np.asarray(image), alpha=255.0 / max(float(white), 1e-9))


def _signed8(image: np.ndarray, level: float) -> np.ndarray:
    """Signed ``image`` with −``level`` … ``level`` mapped to 0 … 255 (uint8, saturating)."""
    scaled = np.asarray(image, np.float32) * np.float32(127.5 / max(level, 1e-9))
    return np.clip(scaled + np.float32(127.5), 0, 255).astype(np.uint8)


def _subsample_level(image: np.ndarray, percentile: float = 99.5) -> float:
    sample = np.abs(np.asarray(image)[::4, ::4])
    level = float(np.percentile(sample, percentile)) if sample.size else 1.0
    return level if level > 0 else 1.0


class _TimedGraphics(pg.GraphicsLayoutWidget):
    """The views' canvas; remembers how long its last paint took (``paint_s``)."""

    paint_s = 0.0

    def paintEvent(self, event) -> None:   # noqa: N802 (Qt)
        started = time.perf_counter()
        super().paintEvent(event)
        self.paint_s = time.perf_counter() - started


class SpaceTimeViews(QWidget):
    """The grid of linked views. ``cursor_moved(v, u)`` when a cursor is dragged."""

    cursor_moved = Signal(int, int)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.graphics = _TimedGraphics()
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.graphics)
        g = self.graphics
        self.frame_plot = self._plot(g, 0, 0, "frame I_t(u, v)", invert=True, aspect=True)
        self.slice_plot = self._plot(g, 0, 1, "slice S_v(u, t)", invert=True)
        self.slice_u_plot = self._plot(g, 0, 2, "slice S_u(v, t)", invert=True)
        self.depth_plot = self._plot(g, 1, 0, "depth map t(u, v)", invert=True, aspect=True)
        self.gt_plot = self._plot(g, 1, 1, "g_t of S_v", invert=True)
        self.gu_plot = self._plot(g, 1, 2, "g_u of S_v", invert=True)
        self.frame_item = self._image(self.frame_plot)
        self.slice_item = self._image(self.slice_plot)
        self.slice_u_item = self._image(self.slice_u_plot)
        self.depth_item = self._image(self.depth_plot, colormap="viridis")
        self.gt_item = self._image(self.gt_plot, colormap="CET-D1")
        self.gu_item = self._image(self.gu_plot, colormap="CET-D1")
        # the slice and its gradients share (u, t); the frame keeps its own aspect-locked view
        for plot in (self.gt_plot, self.gu_plot):
            plot.setXLink(self.slice_plot)
            plot.setYLink(self.slice_plot)
        pen = pg.mkPen(255, 200, 0, width=1)
        self.v_line = pg.InfiniteLine(angle=0, movable=True, pen=pen)
        self.u_line = pg.InfiniteLine(angle=90, movable=True, pen=pen)
        self.depth_v_line = pg.InfiniteLine(angle=0, movable=True, pen=pen)
        self.depth_u_line = pg.InfiniteLine(angle=90, movable=True, pen=pen)
        self.frame_plot.addItem(self.v_line)
        self.frame_plot.addItem(self.u_line)
        self.depth_plot.addItem(self.depth_v_line)
        self.depth_plot.addItem(self.depth_u_line)
        self.t_lines = []
        for plot in (self.slice_plot, self.slice_u_plot, self.gt_plot, self.gu_plot):
            line = pg.InfiniteLine(angle=0, movable=False, pen=pg.mkPen(80, 200, 255))
            plot.addItem(line)
            self.t_lines.append(line)
        self.frame_points = self._scatter(self.frame_plot)
        self.slice_points = self._scatter(self.slice_plot)
        self.slice_u_points = self._scatter(self.slice_u_plot)
        self.gt_points = self._scatter(self.gt_plot)
        self.v, self.u = 0, 0
        self._shape: tuple[int, int] | None = None
        self._capacity = 0
        self._white = 4095.0
        self._linking = False
        self.v_line.sigPositionChanged.connect(lambda line: self._moved(line.value(), None))
        self.u_line.sigPositionChanged.connect(lambda line: self._moved(None, line.value()))
        self.depth_v_line.sigPositionChanged.connect(
            lambda line: self._moved(line.value(), None))
        self.depth_u_line.sigPositionChanged.connect(
            lambda line: self._moved(None, line.value()))
        self.shown_frames = 0          # frames of the stack the views last drew
        self.shown_points = 0          # finite depth values drawn
        self.slice_image: np.ndarray | None = None

    @staticmethod
    def _plot(g, row: int, col: int, title: str, *, invert: bool, aspect: bool = False):
        plot = g.addPlot(row=row, col=col, title=title)
        plot.invertY(invert)
        plot.setAspectLocked(aspect)
        plot.setMenuEnabled(False)
        return plot

    @staticmethod
    def _image(plot, colormap: str | None = None) -> pg.ImageItem:
        item = pg.ImageItem(axisOrder="row-major")
        if colormap is not None:
            item.setColorMap(pg.colormap.get(colormap))
        plot.addItem(item)
        return item

    @staticmethod
    def _scatter(plot) -> pg.ScatterPlotItem:
        item = pg.ScatterPlotItem(size=3, pen=None, brush=POINT_BRUSH)
        plot.addItem(item)
        return item

    # cursors ----------------------------------------------------------------------------------
    def set_cursor(self, v: int | None = None, u: int | None = None) -> None:
        self._moved(v, u)

    def _moved(self, v: float | None, u: float | None) -> None:
        if self._linking or self._shape is None:
            return
        height, width = self._shape
        if v is not None:
            self.v = int(np.clip(round(v), 0, height - 1))
        if u is not None:
            self.u = int(np.clip(round(u), 0, width - 1))
        self._linking = True
        try:
            for line, value in ((self.v_line, self.v), (self.depth_v_line, self.v),
                                (self.u_line, self.u), (self.depth_u_line, self.u)):
                line.setValue(value + 0.5)
        finally:
            self._linking = False
        self.cursor_moved.emit(self.v, self.u)

    # drawing ----------------------------------------------------------------------------------
    def show(self, stack: SpaceTimeStack | None, depth: np.ndarray | None, t: int | None,
             *, white_level: float | None = None) -> None:   # noqa: A003 (not QWidget.show)
        """Redraw from ``stack`` (frames so far), overlaying ``depth`` (V, U) at frame ``t``."""
        if stack is None:
            return
        capacity = stack.data.shape[0]
        if (self._shape, self._capacity) != (stack.shape, capacity):
            self._shape, self._capacity = stack.shape, capacity
            self.set_cursor(stack.shape[0] // 2, stack.shape[1] // 2)
            rows, cols = stack.shape           # slices grow row by row: show the whole sweep
            self.slice_plot.setRange(xRange=(0, cols), yRange=(0, capacity), padding=0.02)
            self.slice_u_plot.setRange(xRange=(0, rows), yRange=(0, capacity), padding=0.02)
        frames = stack.count
        if frames == 0:
            return
        t = frames - 1 if t is None else int(np.clip(t, 0, frames - 1))
        frame = stack.frame(t)
        if white_level is None:
            white_level = max(self._white if frames > 1 else 0.0, _subsample_level(frame))
        self._white = white_level
        self.shown_frame = frame
        self.frame_item.setImage(_gray8(frame, white_level), autoLevels=False, levels=(0, 255))
        slice_v = stack.slice_v(self.v)
        slice_u = stack.slice_u(self.u)
        self.slice_image = slice_v
        self.slice_item.setImage(_gray8(slice_v, white_level), autoLevels=False, levels=(0, 255))
        self.slice_u_item.setImage(_gray8(slice_u, white_level), autoLevels=False,
                                   levels=(0, 255))
        g_t, g_u = slice_gradients(slice_v)
        self.gradient_images = (g_t, g_u)
        level = max(_subsample_level(g_t, 99.0), _subsample_level(g_u, 99.0))
        self.gt_item.setImage(_signed8(g_t, level), autoLevels=False, levels=(0, 255))
        self.gu_item.setImage(_signed8(g_u, level), autoLevels=False, levels=(0, 255))
        for line in self.t_lines:
            line.setValue(t + 0.5)
        self.shown_frames = frames
        self._overlay(depth, t)

    def _overlay(self, depth: np.ndarray | None, t: int) -> None:
        if depth is None:
            for item in (self.frame_points, self.slice_points, self.slice_u_points,
                         self.gt_points):
                item.setData([], [])
            self.depth_item.clear()
            self.shown_points = 0
            return
        finite = np.isfinite(depth)
        self.shown_points = int(finite.sum())
        if finite.any():
            low, high = float(np.nanmin(depth)), float(np.nanmax(depth))
            self.depth_item.setImage(np.where(finite, depth, np.nan), autoLevels=False,
                                     levels=(low, max(high, low + 1.0)))
        else:
            self.depth_item.clear()
        row = depth[self.v]
        u = np.flatnonzero(np.isfinite(row))
        self.slice_points.setData(u + 0.5, row[u] + 0.5)
        self.gt_points.setData(u + 0.5, row[u] + 0.5)
        column = depth[:, self.u]
        v = np.flatnonzero(np.isfinite(column))
        self.slice_u_points.setData(v + 0.5, column[v] + 0.5)
        near = finite & (np.abs(np.where(finite, depth, -1e9) - t) <= 0.5)
        fv, fu = np.nonzero(near)
        self.frame_points.setData(fu + 0.5, fv + 0.5)
