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
