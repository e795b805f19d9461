"""The BRRDF tab's PCA and pairs pages (seed §4.5, Figs. 4.7–4.8).

`PcaPage` draws the eigen-spectra of the key angles' PCA as λ_o × λ_i heat maps with one
colour bar, and the residual energy against the number of components. `PairsPage` draws the
bispectral grid with the chosen pairs marked in the order they were chosen, and the residual
error against the number of pairs. Both only draw what the model gives them (a
`devices.workflows.brrdf_results.PcaView`, a `PlanEstimate`, a PCA decision).
"""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QRectF, Qt
from PySide6.QtWidgets import QHBoxLayout, QLabel, QVBoxLayout, QWidget

from widgets.common.layout import wrapped

#: Eigen-spectra shown (the first ones: the rest is mostly noise).
SHOWN_COMPONENTS = 6
COLUMNS = 3


def _curve(plot: pg.PlotWidget) -> pg.PlotDataItem:
    """A curve of ``plot`` drawn as blue dots joined by a line."""
    return plot.plot(pen=pg.mkPen("#1f5fbf", width=2), symbol="o", symbolSize=5,
                     symbolBrush="#1f5fbf")


def _lay_out(page: QWidget, caption: QLabel, *parts: tuple[QWidget, int]) -> None:
    """``caption`` above ``parts`` side by side (each ``(widget, stretch)``)."""
    row = QHBoxLayout()
    for widget, stretch in parts:
        row.addWidget(widget, stretch)
    layout = QVBoxLayout(page)
    layout.addWidget(caption)
    layout.addLayout(row, 1)


def _grid_rect(grid) -> QRectF:
    """The heat map's extent in nm: λ_i across (columns), λ_o up (rows), one cell per band."""
    ex, em = np.asarray(grid.excitation_nm), np.asarray(grid.emission_nm)
    step_x = float(ex[1] - ex[0]) if ex.size > 1 else 20.0
    step_y = float(em[1] - em[0]) if em.size > 1 else 20.0
    return QRectF(ex[0] - step_x / 2, em[0] - step_y / 2, step_x * ex.size, step_y * em.size)


class PcaPage(QWidget):
    """Eigen-spectra heat maps (left) and the residual energy per component (right)."""

    def __init__(self):
        super().__init__()
        self.maps = pg.GraphicsLayoutWidget()
        self.maps.setBackground("w")
        self.map_plots: list[pg.PlotItem] = []
        self.map_images: list[pg.ImageItem] = []
        for index in range(SHOWN_COMPONENTS):
            plot = self.maps.addPlot(row=index // COLUMNS, col=index % COLUMNS,
                                     title=f"component {index + 1}")
            plot.titleLabel.setText(f"component {index + 1}", size="8pt")
            image = pg.ImageItem(axisOrder="row-major")
            plot.addItem(image)
            plot.setMenuEnabled(False)
            plot.setMouseEnabled(False, False)
            for axis in ("left", "bottom"):
                plot.getAxis(axis).setStyle(tickFont=_small_font())
            self.map_plots.append(plot)
            self.map_images.append(image)
        self.colour_bar = pg.ColorBarItem(values=(-0.3, 0.3), colorMap=pg.colormap.get("CET-D1"),
                                          interactive=False, width=12)
        self.colour_bar.setImageItem(self.map_images)
        self.maps.addItem(self.colour_bar, row=0, col=COLUMNS, rowspan=2)
        keep_labels_inside(self.colour_bar)
        self.energy_plot = pg.PlotWidget(title="residual energy")
        self.energy_plot.setBackground("w")
        self.energy_plot.setLogMode(y=True)
        self.energy_plot.setLabel("bottom", "components")
        self.energy_curve = _curve(self.energy_plot)
        self.caption = wrapped("The PCA of the key angles appears once they are measured "
                               "(the estimate shows its residual energy). Heat maps: λ_i "
                               "across, λ_o up (nm).")
        _lay_out(self, self.caption, (self.maps, 3), (self.energy_plot, 2))
        self.view = None

    def show_energy(self, energy, source: str) -> None:
        """The residual energy of an estimate (before any PCA of a session is shown)."""
        if self.view is not None or not energy:
            return
        self._plot_energy(np.asarray(energy, float))
        self.caption.setText(f"Residual energy of the estimate ({source}); the eigen-spectra "
                             "appear once the key angles of a measurement are stored.")

    def _plot_energy(self, energy: np.ndarray) -> None:
        shown = np.clip(energy, 1e-12, None)
        self.energy_curve.setData(np.arange(shown.size, dtype=float), shown)

    def show_pca(self, view) -> None:
        """Draw a `PcaView`: the first eigen-spectra, their shared colour scale, the energy."""
        self.view = view
        count = min(SHOWN_COMPONENTS, view.basis.shape[1])
        top = float(np.nanmax(np.abs(view.basis[:, :count]))) if count else 1.0
        rect = _grid_rect(view.grid)
        for index, (plot, image) in enumerate(zip(self.map_plots, self.map_images)):
            if index < count:
                image.setImage(view.eigen_matrix(index), autoLevels=False, levels=(-top, top))
                image.setRect(rect)
                plot.titleLabel.setText(f"component {index + 1}", size="8pt")
            else:
                image.clear()
        self.colour_bar.setLevels((-top, top))
        self._plot_energy(np.asarray(view.residual_energy[:24], float))
        domain = "saturated values" if view.saturated else "radiance factors"
        self.caption.setText(f"PCA of {view.samples} key-angle samples ({domain}); the plan "
                             f"keeps {view.components} components. Heat maps: λ_i across, "
                             "λ_o up (nm); blank where λ_o < λ_i (right of the diagonal).")


def keep_labels_inside(bar: pg.ColorBarItem) -> None:
    """A colour bar beside the maps, not inside a plot: its axes must not draw (nor claim)
    labels past the bar's ends, where the view ends too."""
    for name in ("left", "right"):
        bar.getAxis(name).setStyle(hideOverlappingLabels=True)


def _small_font():
    from PySide6.QtGui import QFont

    font = QFont()
    font.setPointSize(7)
    return font


class PairsPage(QWidget):
    """The bispectral grid with the chosen pairs (left), the residual curve (right)."""

    def __init__(self):
        super().__init__()
        self.grid_plot = pg.PlotWidget(title="pairs on the bispectral grid")
        self.grid_plot.setBackground("w")
        self.grid_plot.setLabel("bottom", "λ_i (nm)")
        self.grid_plot.setLabel("left", "λ_o (nm)")
        self.grid_plot.setAspectLocked(True)
        self.all_pairs = pg.ScatterPlotItem(size=7, symbol="s", pen=None,
                                            brush=pg.mkBrush(170, 170, 170))
        self.diagonal = pg.ScatterPlotItem(size=8, symbol="s", pen=pg.mkPen("#707070"),
                                           brush=pg.mkBrush(215, 215, 215))
        self.chosen = pg.ScatterPlotItem(size=13, symbol="o", pen=pg.mkPen("k"),
                                         brush=pg.mkBrush("#e0501a"))
        for item in (self.all_pairs, self.diagonal, self.chosen):
            self.grid_plot.addItem(item)
        self.order_labels: list[pg.TextItem] = []
        self.curve_plot = pg.PlotWidget(title="residual error")
        self.curve_plot.setBackground("w")
        self.curve_plot.setLabel("bottom", "pairs")
        self.curve_plot.setLabel("left", "relative RMS")
        self.curve = _curve(self.curve_plot)
        self.chosen_line = pg.InfiniteLine(angle=90, pen=pg.mkPen("#e0501a", width=2))
        self.target_line = pg.InfiniteLine(angle=0, pen=pg.mkPen("#2a9d2a", style=Qt.DashLine))
        self.curve_plot.addItem(self.chosen_line)
        self.curve_plot.addItem(self.target_line)
        self.chosen_line.hide()
        self.target_line.hide()
        self.caption = wrapped("No pairs chosen yet: estimate the plan or measure the key "
                               "angles. Grey: every pair (outlined: λ_o = λ_i, reflectance); "
                               "orange: the pairs measured at the other angles, numbered in "
                               "the order chosen.")
        _lay_out(self, self.caption, (self.grid_plot, 1), (self.curve_plot, 1))

    def show_pairs(self, grid, pairs: list[int], source: str, *, curve=None,
                   target_error: float | None = None, predicted_error: float | None = None
                   ) -> None:
        """Mark ``pairs`` (indices into ``grid``, in the order chosen) and draw ``curve``."""
        emission, excitation = grid.pairs[:, 0], grid.pairs[:, 1]
        self.grid_plot.setXRange(float(excitation.min()) - 20, float(excitation.max()) + 20)
        self.grid_plot.setYRange(float(emission.min()) - 20, float(emission.max()) + 20)
        off = ~grid.diagonal
        self.all_pairs.setData(excitation[off], emission[off])
        self.diagonal.setData(excitation[grid.diagonal], emission[grid.diagonal])
        chosen = [int(k) for k in pairs]
        self.chosen.setData(excitation[chosen], emission[chosen])
        for label in self.order_labels:
            self.grid_plot.removeItem(label)
        self.order_labels = []
        for order, k in enumerate(chosen, start=1):
            label = pg.TextItem(str(order), color="k", anchor=(-0.7, 0.5))   # right of it
            label.setPos(float(excitation[k]), float(emission[k]))
            self.grid_plot.addItem(label)
            self.order_labels.append(label)
        if curve:
            values = np.asarray(curve, float)
            self.curve.setData(np.arange(1, values.size + 1, dtype=float), values)
        self.chosen_line.setVisible(bool(chosen))
        if chosen:
            self.chosen_line.setValue(len(chosen))
        self.target_line.setVisible(target_error is not None)
        if target_error is not None:
            self.target_line.setValue(float(target_error))
        text = (f"{len(chosen)} pairs from {source}: "
                + ", ".join(f"({emission[k]:g}, {excitation[k]:g})" for k in chosen) + " nm")
        if predicted_error is not None and np.isfinite(predicted_error):
            text += f"; predicted error {predicted_error:.4f}"
        if not curve:
            text += " (the residual curve comes with a target error or a measured PCA)"
        self.caption.setText(text)
