"""The BRRDF tab's result pages: the reconstruction against the ground truth at one turntable
angle (with the error figures and the export of a reradiation matrix), and the rendering
previews (seed Figs. 4.13–4.16) with each representation's ΔE2000 to the bispectral one.
They only draw a `devices.workflows.brrdf_results.AngleComparison` and a `PreviewSet`."""
from __future__ import annotations

import html

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QComboBox, QHBoxLayout, QLabel, QLineEdit, QPushButton,
                               QVBoxLayout, QWidget)

from widgets.brrdf.analysis_pages import keep_labels_inside
from widgets.common.layout import main_beside_column, wrapped

IMAGE_TITLES = ("reconstructed f̃", "ground truth f̃", "difference")
REPRESENTATION_TITLES = {"bispectral": "bispectral", "spectral": "spectral BRDF",
                         "rgbxrgb": "RGB×RGB (integrated)",
                         "rgbxrgb-reduced": "RGB×RGB (reduced)", "rgb": "RGB"}
ILLUMINANT_TITLES = {"D65": "D65", "blackbody:5600": "5600 K", "led:400": "400 nm LED"}


class ReconstructionPage(QWidget):
    """Reconstruction vs ground truth at one angle and one pair, the figures, the export."""

    def __init__(self):
        super().__init__()
        self.angle_combo = QComboBox()
        self.angle_combo.setToolTip("the turntable angle compared (a non-key angle: its pairs "
                                    "were completed by the PCA)")
        self.pair_combo = QComboBox()
        self.pair_combo.setMinimumContentsLength(22)     # "(520, 460) nm, measured"
        self.pair_combo.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
        self.pair_combo.setToolTip("the wavelength pair shown (λ_o, λ_i); measured pairs are "
                                   "marked")
        self.figures = wrapped(rich=True)
        self.figures.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.images = pg.GraphicsLayoutWidget()
        self.images.setBackground("w")
        self.image_items: list[pg.ImageItem] = []
        self.image_titles: list[pg.LabelItem] = []
        for column, title in enumerate(IMAGE_TITLES):
            view = self.images.addViewBox(row=1, col=column, lockAspect=True, invertY=True)
            view.setMenuEnabled(False)
            item = pg.ImageItem(axisOrder="row-major")
            view.addItem(item)
            self.image_items.append(item)
            self.image_titles.append(self.images.addLabel(title, row=0, col=column, size="8pt"))
        self.value_bar = pg.ColorBarItem(values=(0.0, 1.0), colorMap=pg.colormap.get("viridis"),
                                         interactive=False, width=12)
        self.value_bar.setImageItem(self.image_items[:2])
        self.images.addItem(self.value_bar, row=1, col=3)
        self.error_bar = pg.ColorBarItem(values=(-0.1, 0.1), colorMap=pg.colormap.get("CET-D1"),
                                         interactive=False, width=12)
        self.error_bar.setImageItem(self.image_items[2])
        self.images.addItem(self.error_bar, row=1, col=4)
        for bar in (self.value_bar, self.error_bar):
            keep_labels_inside(bar)
        self.export_angles = QLineEdit("0,30,180")
        self.export_angles.setToolTip("θ_o, θ_i, φ_d in degrees (θ in 0…90, φ_d in 0…180)")
        self.export_button = QPushButton("Export matrix (BFC/CSV)…")
        self.reconstruct_button = QPushButton("Reconstruct again")
        self.reconstruct_button.setToolTip("with the table bins of the sample & plan page")
        self.table_label = wrapped()
        self.table_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        choose = QHBoxLayout()
        choose.addWidget(QLabel("Angle β:"))
        choose.addWidget(self.angle_combo)
        choose.addWidget(QLabel("Pair:"))
        choose.addWidget(self.pair_combo)
        choose.addStretch(1)
        export = QHBoxLayout()
        export.addWidget(QLabel("θ_o,θ_i,φ_d (°):"))
        export.addWidget(self.export_angles)
        export.addWidget(self.export_button)
        export.addStretch(1)
        export.addWidget(self.reconstruct_button)
        left = QVBoxLayout()
        left.addLayout(choose)
        left.addWidget(self.images, 1)
        left.addLayout(export)
        side = QVBoxLayout()
        side.addWidget(self.figures)
        side.addWidget(self.table_label)
        side.addStretch(1)
        main_beside_column(self, left, side, min_width=280)
        self.comparison = None
        self.figures.setText("No reconstruction yet: it follows a complete measurement (or "
                             "open a session).")

    def set_choices(self, angles: list[float], grid, measured: list[int], pair: int,
                    beta: float | None) -> None:
        """The angles and pairs to choose from (signals blocked: the tab asks for the images)."""
        for combo in (self.angle_combo, self.pair_combo):
            combo.blockSignals(True)
            combo.clear()
        for angle in angles:
            self.angle_combo.addItem(f"{angle:g}°", float(angle))
        if beta is not None:
            self.angle_combo.setCurrentIndex(max(0, self.angle_combo.findData(float(beta))))
        for k, (emission, excitation) in enumerate(grid.pairs):
            mark = " · measured" if k in measured else ""
            self.pair_combo.addItem(f"({emission:g}, {excitation:g}) nm{mark}", k)
        self.pair_combo.setCurrentIndex(max(0, self.pair_combo.findData(int(pair))))
        for combo in (self.angle_combo, self.pair_combo):
            combo.blockSignals(False)

    def show_figures(self, outcome, comparison) -> None:
        """The session's error figures and the shown angle's."""
        lines = []
        result = outcome.reconstruction if outcome is not None else None
        if result is not None:
            lines.append(f"{'×'.join(map(str, result.table.bins))} bins from "
                         f"{result.captures} captures ({result.frames} frames); key angles "
                         f"{', '.join(f'{k:g}°' for k in result.key_angles_deg)}")
            truth = result.ground_truth
            if truth is not None:
                lines.append(
                    "<b>ground truth</b> at the non-key angles (bin means): relative RMS <b>"
                    f"{truth.relative_rms_error:.4f}</b>, outside the highlight <b>"
                    f"{truth.relative_rms_error_diffuse:.4f}</b>; PSNR highlight "
                    f"{_db(truth.psnr_highlight_db)}, rest {_db(truth.psnr_rest_db)}")
                pixel = getattr(truth, "per_pixel", None)
                if pixel:
                    lines.append(f"per pixel: relative RMS {pixel['relative_rms_error']:.4f}, "
                                 "outside the highlight "
                                 f"{pixel['relative_rms_error_diffuse']:.4f}")
            if outcome.reciprocity is not None:
                lines.append(f"reciprocity (outside the highlight): relative RMS asymmetry "
                             f"{outcome.reciprocity.relative_rms_asymmetry:.4f} "
                             "(meaningful for a non-fluorescent sample)")
        if comparison is not None and comparison.relative_rms_error is not None:
            lines.append(f"the table at β = {comparison.beta_deg:g}°, pixel by pixel, against "
                         f"the truth: relative RMS {comparison.relative_rms_error:.4f}, outside "
                         f"the highlight {comparison.relative_rms_error_diffuse:.4f} (binning "
                         "included)")
        elif comparison is not None:
            lines.append("no ground truth: the session was not simulated")
        self.figures.setText("<br>".join(lines) or "—")

    def show_pair(self, comparison, pair: int) -> None:
        """The images of ``pair`` at the comparison's angle."""
        self.comparison = comparison
        estimate, truth, difference = comparison.pair_images(int(pair))
        values = [v for v in (estimate, truth) if v is not None]
        top = max(float(np.nanmax(v)) if np.isfinite(v).any() else 0.0 for v in values)
        top = top if top > 0 else 1.0
        for item, image in zip(self.image_items[:2], (estimate, truth)):
            if image is None:
                item.clear()
            else:
                item.setImage(image, autoLevels=False, levels=(0.0, top))
        self.value_bar.setLevels((0.0, top))
        if difference is None:
            self.image_items[2].clear()
            self.image_titles[1].setText("no ground truth", size="8pt")
            return
        self.image_titles[1].setText(IMAGE_TITLES[1], size="8pt")
        spread = float(np.nanmax(np.abs(difference))) if np.isfinite(difference).any() else 0.0
        spread = spread if spread > 0 else 1e-3
        self.image_items[2].setImage(difference, autoLevels=False, levels=(-spread, spread))
        self.error_bar.setLevels((-spread, spread))


def _db(value) -> str:
    return "—" if value is None else f"{value:.1f} dB"


class PreviewsPage(QWidget):
    """A grid of sphere images: illuminants down, representations across, each image's ΔE2000
    to the bispectral one beside it (beside, not below: the rows keep the height)."""

    def __init__(self):
        from processing.brrdf.render import PREVIEW_ILLUMINANTS, REPRESENTATIONS

        super().__init__()
        self.caption = wrapped("No previews yet: they follow a reconstruction, or press "
                               "<i>Preview the sample</i> on the sample & plan page.", rich=True)
        self.grid = pg.GraphicsLayoutWidget()
        self.grid.setBackground("w")
        self.items: dict[tuple[str, str], pg.ImageItem] = {}
        self.labels: dict[tuple[str, str], pg.LabelItem] = {}
        layout = self.grid.ci.layout
        for column, name in enumerate(REPRESENTATIONS):
            self.grid.addLabel(REPRESENTATION_TITLES[name], row=0, col=2 * column + 1,
                               colspan=2, size="8pt")
        for row, light in enumerate(PREVIEW_ILLUMINANTS):
            # horizontal: a rotated name would make its row as tall as the name is long
            self.grid.addLabel(ILLUMINANT_TITLES.get(light, light), row=row + 1, col=0,
                               size="8pt")
            layout.setRowStretchFactor(row + 1, 1)
            for column, name in enumerate(REPRESENTATIONS):
                view = self.grid.addViewBox(row=row + 1, col=2 * column + 1, lockAspect=True,
                                            invertY=True, enableMouse=False)
                view.setMenuEnabled(False)
                item = pg.ImageItem(axisOrder="row-major")
                view.addItem(item)
                self.items[light, name] = item
                label = self.grid.addLabel("", row=row + 1, col=2 * column + 2, size="7pt",
                                           justify="left")
                label.setFixedWidth(58)
                self.labels[light, name] = label
        box = QVBoxLayout(self)
        box.addWidget(self.caption)
        box.addWidget(self.grid, 1)
        self.previews = None

    def show_previews(self, previews) -> None:
        """Draw a `PreviewSet`."""
        self.previews = previews
        for key, item in self.items.items():
            image = previews.images.get(key)
            if image is None:
                item.clear()
                self.labels[key].setText("")
                continue
            item.setImage(image, autoLevels=False, levels=(0, 255))
            error = previews.delta_e[key]
            self.labels[key].setText("reference" if key[1] == "bispectral" else
                                     f"ΔE {error['mean']:.2f}<br>p95 {error['p95']:.1f}",
                                     size="7pt")
        self.caption.setText(f"Previews of {html.escape(previews.source)} at β = 45°; beside "
                             "each: ΔE2000 to the bispectral rendering (mean, 95th percentile "
                             "over the sphere).")

    def delta_e_text(self, light: str, representation: str) -> str:
        item = self.labels.get((light, representation))
        return "" if item is None else item.text
