"""Guided scan tab, volume mode on the virtual rig: from the scan page to the rendered volume.

A volume scan of the rig's ``cylinders`` (seed Fig. 3.19) at 160 × 120 px over a 48-sheet sweep
(the sim projector's ±10°: about 2.4 mm between sheets at the cylinders), with the calibration
of the rig's TRUE geometry (`tests.calibrations.write_rig_truth_calibration`: a volume-mode
calibration run would cost minutes of rendering). Mode & object → orientation & sheets →
calibration (accepted) → Scan → the reconstruction → the result page (2D slices; the 3D view
under Xvfb, ``-m xvfb``) → OME-Zarr export read back. The truth: the volume equals ``ltstudio
reconstruct volume`` on the same session and calibration, and the rig's true solid scores it
(`processing.rig.volume_truth.volume_ground_truth`; measured IoU 0.88 at 0.5 mm voxels — the
sheet spacing, not the pipeline, bounds it at this sweep).
"""
from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
import tomli_w

from app.cli import main
from devices.workflows.scan import ScanState
from tests.calibrations import write_rig_truth_calibration
from tests.gui.small_rig import HEIGHT, WIDTH, small_rig_profile

SHEETS = 48
VOXEL_MM = 0.5
SCAN_TIMEOUT_MS = 180000


@pytest.fixture
def volume_tab(make_studio, tmp_path):
    from widgets.scan.tab import ScanTab

    profile = small_rig_profile(tmp_path / "small.toml")
    data = tomllib.loads(profile.read_text())
    data["sheet_projector"]["sheet_count"] = SHEETS
    profile.write_text(tomli_w.dumps(data))
    window = make_studio(profile=str(profile))
    tab = window.findChild(ScanTab)
    window.tab_widget.setCurrentWidget(tab)
    return tab


def scan_cylinders(qtbot, tab, folder):
    """The volume scan, step by step as a technician does it; returns the calibration."""
    calib = write_rig_truth_calibration(folder / "truth.npz", None, WIDTH, HEIGHT, "volume",
                                        SHEETS)
    tab.go_to(0)
    tab.object_page.mode_combo.setCurrentText("volume")
    tab.object_page.object_combo.setCurrentText("cylinders")
    tab.go_to(1)
    tab.orientations_page.orientations_edit.setText("0")
    tab.orientations_page.sheets_spin.setValue(SHEETS)
    tab.reconstruction_page.voxel_spin.setValue(VOXEL_MM)
    tab.go_to(2)
    tab.choose_calibration(str(calib))
    qtbot.waitUntil(lambda: "✓" in tab.calibration_page.check_label.text(), timeout=20000)
    assert "truth.npz fits this scan" in tab.calibration_page.check_label.text()
    tab.go_to(3)
    tab.scan_page.start_button.click()
    qtbot.waitUntil(lambda: tab.model.state is ScanState.SCANNING, timeout=30000)
    qtbot.waitUntil(lambda: tab.model.state in (ScanState.RESULT, ScanState.SETUP,
                                                ScanState.INTERRUPTED), timeout=SCAN_TIMEOUT_MS)
    assert tab.model.state is ScanState.RESULT, tab.status_label.text()
    assert tab.stack.currentWidget() is tab.result_page
    return calib


def rig_scores(result):
    from processing.io.session import open_session
    from processing.rig.scene import SceneSetup
    from processing.rig.volume_truth import volume_ground_truth

    setup = SceneSetup.from_json(open_session(result.session).plan["scene"])
    assert (setup.object, setup.mode) == ("cylinders", "volume")
    volume = result.volume
    return volume_ground_truth(setup, volume.occupancy, volume.origin_mm, volume.voxel_mm,
                               volume.mesh_vertices)


def test_a_volume_scan_of_the_cylinders_reaches_its_volume_equal_to_the_command(
        qtbot, volume_tab, tmp_path, capsys):
    from processing.volume.formats import read_ome_zarr

    tab = volume_tab
    calib = scan_cylinders(qtbot, tab, tmp_path)
    result, page = tab.model.result, tab.result_page
    assert tab.scan_page.views.shown_frames == SHEETS          # the live view saw the sweep
    assert page.caption.text() == result.summary() and result.summary().startswith("volume ")
    volume = result.volume
    assert volume.voxel_mm == VOXEL_MM
    # the slices shown are the volume's middle slices
    z, y, x = (n // 2 for n in volume.occupancy.shape)
    slices = [plot.items[0].image for plot in page.preview_plots]
    np.testing.assert_array_equal(slices[0], volume.occupancy[z])
    np.testing.assert_array_equal(slices[1], volume.occupancy[:, y, :])
    np.testing.assert_array_equal(slices[2], volume.occupancy[:, :, x])
    # the rig's true cylinders score it
    scores = rig_scores(result)
    assert scores["iou"] > 0.85 and scores["outside_voxels"] == 0, scores
    assert scores["surface_rms_mm"] < 0.5, scores
    assert [c["position"] for c in scores["cylinders"]] == ["near", "middle", "far"]
    # the command on the same session and calibration: the same volume
    cli_out = tmp_path / "cli.ome.zarr"
    capsys.readouterr()
    assert main(["reconstruct", "volume", str(result.session), "--calibration", str(calib),
                 "--out", str(cli_out), "--voxel-mm", str(VOXEL_MM), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    cli_volume, cli_origin, cli_voxel = read_ome_zarr(cli_out)
    assert list(volume.occupancy.shape) == data["shape"]
    np.testing.assert_array_equal(volume.occupancy, cli_volume)
    np.testing.assert_allclose(volume.origin_mm, cli_origin)
    assert data["mesh_triangles"] == len(result.faces)
    # exported from the result page and read back
    out = tmp_path / "exported.ome.zarr"
    tab.export(str(out))
    qtbot.waitUntil(lambda: tab.status_label.text() == f"exported {out}", timeout=20000)
    exported, origin, voxel = read_ome_zarr(out)
    np.testing.assert_array_equal(exported, volume.occupancy)
    np.testing.assert_allclose(origin, volume.origin_mm)
    assert voxel == pytest.approx(VOXEL_MM)
    # reconstructed again with a parameter file loaded on the reconstruction step: the
    # command's volume with the same --params (downsampled 2×, the seed's setting)
    params = tmp_path / "coarse.toml"
    params.write_text("[volume]\ndownsample = 2\n")
    assert tab.load_volume_params(str(params))
    assert tab.reconstruction_page.volume_params_edit.text() == str(params)
    assert tab.reconstruct_again()
    qtbot.waitUntil(lambda: tab.model.state is ScanState.RESULT
                    and tab.model.result is not result, timeout=SCAN_TIMEOUT_MS)
    coarse = tab.model.result.volume
    assert coarse.voxel_mm == pytest.approx(2 * VOXEL_MM)
    capsys.readouterr()
    assert main(["reconstruct", "volume", str(result.session), "--calibration", str(calib),
                 "--out", str(tmp_path / "coarse.ome.zarr"), "--voxel-mm", str(VOXEL_MM),
                 "--params", str(params), "--json"]) == 0
    cli_coarse, _origin, _voxel = read_ome_zarr(tmp_path / "coarse.ome.zarr")
    np.testing.assert_array_equal(coarse.occupancy, cli_coarse)


@pytest.mark.xvfb
def test_the_scanned_volume_is_rendered_with_its_isosurface_and_orthogonal_slices(
        qtbot, volume_tab, tmp_path):
    tab = volume_tab
    scan_cylinders(qtbot, tab, tmp_path)
    page, result = tab.result_page, tab.model.result
    page.show3d_button.click()
    qtbot.waitUntil(lambda: page.drawn is result, timeout=60000)
    iso, *slices = page.actors
    assert iso.mapper.dataset.n_cells == len(result.faces) and iso.prop.opacity < 1
    assert len(slices) == 3
    for actor in slices:
        values = np.asarray(actor.mapper.dataset.point_data["occupancy"])
        assert values.max() > 0.9 and values.min() < 0.1
    # the 3D view has the room (the previews are the other tab, not a strip above it)
    assert page.view3d.height() >= 0.6 * page.height(), (page.view3d.height(), page.height())
    image = page.view3d.screenshot(return_img=True)
    rgb = image[..., :3].astype(int)
    background = np.array([0x20, 0x20, 0x20])
    drawn = np.abs(rgb - background).sum(axis=-1) > 30
    assert drawn.mean() > 0.05, "the volume is not drawn"
    # the isosurface's plasma colours (orange-yellow or purple, not grey) are in the picture
    coloured = (np.abs(rgb[..., 0] - rgb[..., 2]) > 40)
    assert coloured.sum() > 200, "the isosurface is not drawn"
    # the slices' grey levels: black liquid, and the object's white (seen through the
    # isosurface: pale, every channel bright)
    black = (np.ptp(rgb, axis=-1) < 12) & (rgb.max(axis=-1) < 15)
    assert black.sum() > 50 and (rgb.min(axis=-1) > 150).sum() > 50
    assert page.view_label.text().startswith("volume: isosurface")


def test_volume_parameter_files_load_save_and_stay_with_the_tab(qtbot, make_studio, tmp_path):
    from processing.volume.params import VolumeParams, load_volume_params
    from widgets.scan.tab import ScanTab

    first = make_studio(connect=False)
    tab = first.findChild(ScanTab)
    tab.object_page.mode_combo.setCurrentText("volume")
    recon = tab.reconstruction_page
    assert recon.volume_box.isEnabled() and not recon.params_panel.isEnabled()
    assert tab.model.settings.volume_params is None          # the seed's defaults
    # Save… with no file loaded writes the defaults, and --params reads them back equal
    saved = tmp_path / "params" / "seed.toml"
    assert tab.save_volume_params(str(saved))
    assert load_volume_params(saved) == VolumeParams()
    assert recon.volume_params_edit.text() == str(saved)
    # a file with other values is used for the next reconstruction
    custom = tmp_path / "custom.toml"
    custom.write_text("[volume]\nmin_region_px = 50\nthreshold_fraction = 0.4\n")
    assert tab.load_volume_params(str(custom))
    assert tab.model.settings.volume_params == VolumeParams(min_region_px=50,
                                                            threshold_fraction=0.4)
    # a bad file is refused with its name and why; the parameters in use stay
    bad = tmp_path / "bad.toml"
    bad.write_text("[volume]\nmin_region = 50\n")
    assert not tab.load_volume_params(str(bad))
    assert tab.status_label.text().startswith("volume parameters not loaded: ")
    assert "bad.toml" in tab.status_label.text() and "min_region" in tab.status_label.text()
    assert tab.model.settings.volume_params.min_region_px == 50
    assert recon.volume_params_edit.text() == str(custom)
    # Save… over a folder: refused, nothing half-written
    assert not tab.save_volume_params(str(tmp_path))
    assert "not written" in tab.status_label.text()
    # voxel size and dask are settings of the reconstruction step
    recon.voxel_spin.setValue(0.25)
    recon.dask_check.setChecked(True)
    assert tab.apply_settings()
    assert (tab.model.settings.voxel_mm, tab.model.settings.use_dask) == (0.25, True)
    first.close()
    # saved with the tab: the file is loaded again, the voxel and dask choice restored
    again = make_studio(connect=False).findChild(ScanTab)
    qtbot.waitUntil(lambda: again.model.settings.volume_params is not None, timeout=5000)
    settings = again.model.settings
    assert settings.volume_params == VolumeParams(min_region_px=50, threshold_fraction=0.4)
    assert (settings.volume_params_path, settings.voxel_mm, settings.use_dask) == \
        (str(custom), 0.25, True)
    assert again.reconstruction_page.volume_params_edit.text() == str(custom)
