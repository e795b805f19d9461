"""Guided scan tab: a scan from the scan page to the merged model on screen and exported.

The truth is ``ltstudio reconstruct surface`` on the session the tab recorded: the tab runs the
same code, so the mesh it shows and exports has the command's vertices. Small rig (160 × 120,
24 sheets, `tests.gui.small_rig`) and the orthographic calibration of `tests.calibrations` at
that resolution and sheet count. The 3D view's checks run under Xvfb (``-m xvfb``).
"""
from __future__ import annotations

import numpy as np
import pytest

from app.cli import main
from devices.workflows.scan import ScanState
from processing.mesh.export import read_mesh_file
from tests.calibrations import write_orthographic_calibration
from tests.gui.small_rig import HEIGHT, SHEET_COUNT, WIDTH, small_rig_profile

SCAN_TIMEOUT_MS = 180000


@pytest.fixture
def scan_tab(make_studio, tmp_path):
    from widgets.scan.tab import ScanTab

    window = make_studio(profile=str(small_rig_profile(tmp_path / "small.toml")))
    tab = window.findChild(ScanTab)
    window.tab_widget.setCurrentWidget(tab)
    return tab


def calibrate(qtbot, tab, folder):
    path = write_orthographic_calibration(folder / "calib.npz", WIDTH, HEIGHT,
                                          metadata={"sheet_count": SHEET_COUNT})
    tab.go_to(2)
    tab.choose_calibration(str(path))
    qtbot.waitUntil(lambda: "✓" in tab.calibration_page.check_label.text(), timeout=20000)
    assert "calib.npz fits this scan" in tab.calibration_page.check_label.text()
    return path


def scan_sphere(qtbot, tab, folder):
    tab.object_page.mode_combo.setCurrentText("surface")
    tab.object_page.object_combo.setCurrentText("sphere")
    tab.orientations_page.orientations_edit.setText("0, 120, 240")
    tab.orientations_page.sheets_spin.setValue(SHEET_COUNT)
    calib = calibrate(qtbot, tab, folder)
    tab.go_to(3)
    assert tab.stack.currentWidget() is tab.scan_page
    tab.scan_page.start_button.click()
    qtbot.waitUntil(lambda: tab.model.state is ScanState.SCANNING, timeout=30000)
    assert tab.scan_page.stop_button.isEnabled() and not tab.scan_page.start_button.isEnabled()
    qtbot.waitUntil(lambda: tab.model.state in (ScanState.RESULT, ScanState.SETUP,
                                                ScanState.INTERRUPTED), timeout=SCAN_TIMEOUT_MS)
    assert tab.model.state is ScanState.RESULT, tab.status_label.text()
    return calib


def command_line_mesh(session, calib, out):
    assert main(["reconstruct", "surface", str(session), "--calibration", str(calib),
                 "--out", str(out)]) == 0
    return read_mesh_file(out)


def test_a_three_orientation_scan_reaches_the_merged_mesh_and_its_export(qtbot, scan_tab,
                                                                         tmp_path):
    tab = scan_tab
    calib = scan_sphere(qtbot, tab, tmp_path)
    result = tab.model.result
    # the live space-time view showed the last sweep, all of its frames
    assert tab.scan_page.views.shown_frames == SHEET_COUNT
    assert tab.scan_page.sweep_label.text().startswith("sweep 3 of 3 at 240°: 24 of 24 frames")
    # the result page is shown, with the numbers of the merged mesh
    assert tab.stack.currentWidget() is tab.result_page
    assert tab.result_page.caption.text() == result.summary()
    assert "merged mesh of 3 orientation(s)" in result.summary()
    assert tab.reconstruction_page.progress_bar.value() == 1000
    expected = command_line_mesh(result.session, calib, tmp_path / "cli.ply")
    np.testing.assert_allclose(result.vertices, np.asarray(expected.points), atol=1e-5)
    # the previews plot the mesh and its open boundary
    front = tab.result_page.preview_plots[0].listDataItems()
    assert len(front) == 2 and len(front[1].data) == len(np.unique(result.boundary_edges)) > 0
    # export: the file holds the command's mesh
    out = tmp_path / "exported.obj"
    tab.export(str(out))
    qtbot.waitUntil(lambda: "exported" in tab.status_label.text(), timeout=20000)
    exported = read_mesh_file(out)
    assert exported.n_points == expected.n_points
    np.testing.assert_allclose(np.asarray(exported.points), np.asarray(expected.points),
                               atol=1e-4)
    assert tab.status_label.text() == f"exported {out}"
    # reopened and reconstructed again with other parameters: fewer points
    tab.reconstruction_page.params_panel.n_min.setValue(400)
    assert tab.reconstruct_again()
    qtbot.waitUntil(lambda: tab.model.state is ScanState.RESULT
                    and tab.model.result is not result, timeout=SCAN_TIMEOUT_MS)
    assert len(tab.model.result.vertices) < len(result.vertices)


def test_a_calibration_of_another_mode_is_refused_on_the_calibration_page(qtbot, scan_tab,
                                                                          tmp_path):
    tab = scan_tab
    path = write_orthographic_calibration(tmp_path / "volume.npz", WIDTH, HEIGHT,
                                          metadata={"sheet_count": SHEET_COUNT,
                                                    "mode": "volume"})
    tab.orientations_page.sheets_spin.setValue(SHEET_COUNT)
    tab.choose_calibration(str(path))
    qtbot.waitUntil(lambda: "volume.npz" in tab.calibration_page.check_label.text(),
                    timeout=20000)
    assert "✗" in tab.calibration_page.check_label.text()
    assert "volume-mode calibration" in tab.calibration_page.check_label.text()
    tab.go_to(3)
    tab.scan_page.start_button.click()
    assert tab.model.state is ScanState.SETUP
    assert tab.status_label.text().startswith("scan not started: ")
    # the same calibration fits once the scan is a volume scan
    tab.go_to(0)
    tab.object_page.mode_combo.setCurrentText("volume")
    qtbot.waitUntil(lambda: "✓" in tab.calibration_page.check_label.text(), timeout=5000)


@pytest.mark.xvfb
def test_the_merged_mesh_is_drawn_in_3d_with_its_hole_boundaries(qtbot, scan_tab, tmp_path):
    tab = scan_tab
    scan_sphere(qtbot, tab, tmp_path)
    page = tab.result_page
    result = tab.model.result
    assert page.view3d is None                     # created on first use
    page.show3d_button.click()
    qtbot.waitUntil(lambda: page.drawn is result, timeout=60000)
    mesh_actor, boundary_actor = page.actors
    assert mesh_actor.mapper.dataset.n_points == len(result.vertices)
    assert boundary_actor.mapper.dataset.n_lines == len(result.boundary_edges)
    image = page.view3d.screenshot(return_img=True)
    red = (image[..., 0] > 200) & (image[..., 1] < 80) & (image[..., 2] < 80)
    assert red.sum() > 20, "the hole boundaries are not drawn"
    assert page.view_label.text() == "merged mesh coloured by height, hole boundaries in red"


def open_volume_scan(qtbot, tab, folder):
    """Open a synthetic volume sweep (`tests.devices.workflows.test_scan.write_volume_scan`)
    as a volume scan; the result page shows its volume."""
    from tests.devices.workflows.test_scan import write_volume_scan

    session, calib = write_volume_scan(folder)
    tab.orientations_page.orientations_edit.setText("0")
    tab.orientations_page.sheets_spin.setValue(SHEET_COUNT)
    tab.object_page.mode_combo.setCurrentText("volume")
    tab.choose_calibration(str(calib))
    qtbot.waitUntil(lambda: "✓" in tab.calibration_page.check_label.text(), timeout=20000)
    assert tab.calibration_page.path_edit.text() == str(calib)
    tab.open_scan(str(session))
    qtbot.waitUntil(lambda: tab.model.state is ScanState.RESULT, timeout=SCAN_TIMEOUT_MS)
    assert tab.stack.currentWidget() is tab.result_page
    return session, calib


def test_a_volume_scan_reaches_its_slices_and_exports_the_volume(qtbot, scan_tab, tmp_path):
    from processing.volume.formats import read_ome_zarr

    tab = scan_tab
    open_volume_scan(qtbot, tab, tmp_path)
    page, result = tab.result_page, tab.model.result
    assert page.caption.text() == result.summary() and result.summary().startswith("volume ")
    slices = [plot.items[0].image for plot in page.preview_plots]
    occupancy = result.volume.occupancy
    z, y, x = (n // 2 for n in occupancy.shape)
    np.testing.assert_array_equal(slices[0], occupancy[z])
    np.testing.assert_array_equal(slices[2], occupancy[:, :, x])
    assert slices[0].max() == pytest.approx(1.0, abs=0.01)   # the sphere's centre is inside
    assert page.export_volume_button.isEnabled()
    out = tmp_path / "exported.ome.zarr"
    tab.export(str(out))
    qtbot.waitUntil(lambda: tab.status_label.text() == f"exported {out}", timeout=20000)
    volume, _origin, voxel = read_ome_zarr(out)
    np.testing.assert_array_equal(volume, occupancy)


@pytest.mark.xvfb
def test_the_volume_is_rendered_with_its_isosurface_and_orthogonal_slices(qtbot, scan_tab,
                                                                         tmp_path):
    tab = scan_tab
    open_volume_scan(qtbot, tab, tmp_path)
    page, result = tab.result_page, tab.model.result
    page.show3d_button.click()
    qtbot.waitUntil(lambda: page.drawn is result, timeout=60000)
    iso, *slices = page.actors
    assert iso.mapper.dataset.n_cells == len(result.faces) and iso.prop.opacity < 1
    assert len(slices) == 3
    for actor in slices:                    # the occupancy sampled on each plane
        values = np.asarray(actor.mapper.dataset.point_data["occupancy"])
        assert values.max() > 0.9 and values.min() < 0.1
    image = page.view3d.screenshot(return_img=True)
    assert image.reshape(-1, image.shape[-1]).std(axis=0).max() > 10   # not a blank view
    assert page.view_label.text().startswith("volume: isosurface")


def test_the_tab_keeps_its_settings(qtbot, make_studio):
    from widgets.scan.tab import ScanTab

    first = make_studio(connect=False)
    tab = first.findChild(ScanTab)
    tab.object_page.mode_combo.setCurrentText("volume")
    tab.object_page.object_combo.setCurrentText("torus")
    tab.object_page.size_spin.setValue(25.0)
    tab.orientations_page.orientations_edit.setText("30, 90")
    tab.orientations_page.sheets_spin.setValue(64)
    tab.reconstruction_page.voxel_spin.setValue(0.2)
    tab.reconstruction_page.params_panel.n_min.setValue(77)
    first.close()
    again = make_studio(connect=False).findChild(ScanTab)
    assert again.object_page.mode_combo.currentText() == "volume"
    assert again.object_page.object_combo.currentText() == "torus"
    assert again.object_page.size_spin.value() == 25.0
    # restored, then shown as the model took it: a volume scan sweeps one orientation
    assert again.orientations_page.orientations_edit.text() == "30"
    assert (again.orientations_page.sheets_spin.value(), again.reconstruction_page.voxel_spin.value(),
            again.reconstruction_page.params_panel.n_min.value()) == (64, 0.2, 77)
    settings = again.model.settings            # restored into the model (volume: one angle)
    assert (settings.mode, settings.orientations_deg, settings.sheets, settings.params.n_min) \
        == ("volume", (30.0,), 64, 77)
