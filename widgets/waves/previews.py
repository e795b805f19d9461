"""The Wave-synthesis previews: reflection-angle PDFs per axis (Fig. 5.8), the predicted
highlight beside the time-averaged laser trajectory (Fig. 5.12) and a checkerboard seen in the
time-averaged surface (Fig. 5.14/5.15). It only draws a `processing.waves.preview.Preview`."""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QTabWidget, QVBoxLayout, QWidget

from processing.waves.preview import Preview

#: the PDF curves of each axis: (name, colour, line style)
CURVES = (("arcsine (1 term)", "#1f77b4", Qt.SolidLine),
          ("exact A.9 (1 term)", "#17becf", Qt.DashLine),
          ("n-fold convolution", "#2ca02c", Qt.SolidLine),
          ("Gaussian", "#d62728", Qt.DashLine),
          ("Ward lobe", "#9467bd", Qt.DotLine))
IMAGE_TITLES = ("Predicted highlight<br>(Gaussian)", "Laser trajectory<br>(time average)",
                "Checkerboard seen<br>in it")


class WavePreviews(QWidget):
    """Three pages — the two PDF plots one above the other, the highlight beside the laser
    trajectory, the checkerboard — so each keeps its legend and axes whole in the narrow
    column the controls leave at 1280 × 800; `show_preview` replaces what they show."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("wave-previews")
        pdfs = pg.GraphicsLayoutWidget()
        pdfs.setBackground("w")
        self.pdf_plots, self.pdf_curves = [], []
        for col, axis in enumerate("xy"):
            plot = pdfs.addPlot(row=col, col=0, title=f"PDF of δ_{axis}")
            plot.addLegend(offset=(5, 5), labelTextSize="7pt")
            plot.setLabel("bottom", f"reflection angle δ_{axis}", units="rad")
            curves = {"histogram": pg.PlotDataItem(
                stepMode="center", fillLevel=0, brush=(120, 120, 120, 70),
                pen=pg.mkPen("#777777"), name="synthesized field")}
            plot.addItem(curves["histogram"])
            for name, colour, style in CURVES:
                curves[name] = plot.plot(pen=pg.mkPen(colour, width=2, style=style), name=name)
            self.pdf_plots.append(plot)
            self.pdf_curves.append(curves)
        highlight, checker = pg.GraphicsLayoutWidget(), pg.GraphicsLayoutWidget()
        self.highlight_items: list[pg.ImageItem] = []
        for col, title in enumerate(IMAGE_TITLES):
            images = highlight if col < 2 else checker
            images.setBackground("w")
            view = images.addViewBox(row=0, col=col if col < 2 else 0, lockAspect=True)
            item = pg.ImageItem(axisOrder="row-major")
            if col < 2:
                item.setColorMap(pg.colormap.get("inferno"))
                self.highlight_items.append(item)
            else:
                self.checker_item = item
            view.addItem(item)
            label = images.addLabel(title, row=1, col=col if col < 2 else 0, size="8pt")
            if col == 2:
                self.checker_label = label
        self.pages = QTabWidget()
        self.pages.addTab(pdfs, "PDFs")
        self.pages.addTab(highlight, "Highlight")
        self.pages.addTab(checker, "Checkerboard")
        column = QVBoxLayout(self)
        column.setContentsMargins(0, 0, 0, 0)
        column.addWidget(self.pages, 1)

    def show_preview(self, preview: Preview) -> None:
        for curves, axis in zip(self.pdf_curves, (preview.x, preview.y)):
            grid = axis.delta_rad
            edges = np.linspace(grid[0], grid[-1], len(axis.histogram) + 1)
            curves["histogram"].setData(edges, axis.histogram)
            # the arcsine's poles would flatten everything else: cap the curves
            top = max(float(np.max(axis.nfold)), float(np.max(axis.histogram)), 1e-9) * 1.6
            for name, values in (("arcsine (1 term)", axis.single_linear),
                                 ("exact A.9 (1 term)", axis.single_exact),
                                 ("n-fold convolution", axis.nfold), ("Gaussian", axis.gaussian),
                                 ("Ward lobe", axis.ward)):
                curves[name].setData(grid, np.minimum(values, top))
        for item, image in zip(self.highlight_items, (preview.highlight_predicted,
                                                      preview.highlight_trajectory)):
            item.setImage(image, levels=(0.0, max(float(image.max()), 1e-12)))
        self.checker_item.setImage(preview.checkerboard * 255, levels=(0, 255))
        self.checker_label.setText(f"Checkerboard seen<br>(R at 30° = {preview.fresnel:.3f})",
                                   size="8pt")
