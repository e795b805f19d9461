"""The viewer's detection mode selector: peak mode on an imported stripe session finds the
stripe, a failed peak detection says why in its own terms, the mode is restored and carried
by parameter files."""
from __future__ import annotations

import numpy as np
import pytest
import tifffile

from devices.workflows.detection_modes import shipped_preset
from devices.workflows.spacetime import SpaceTimeState
from processing.io.image_import import import_images
from processing.spacetime import DetectionParams
from processing.spacetime.params import load_params, save_params
from tests.processing.spacetime.test_peak import stripe_stack, true_peak_times


def viewer(make_studio):
    from widgets.spacetime.tab import SpaceTimeTab

    return make_studio(connect=False, tab=1).findChild(SpaceTimeTab)


def import_stripe(tmp_path):
    (tmp_path / "in").mkdir()
    for index, frame in enumerate(stripe_stack(seed=4)):
        tifffile.imwrite(tmp_path / "in" / f"f{index}.tif", frame)
    import_images([tmp_path / "in"], tmp_path / "s")
    return tmp_path / "s"


def wait_detected(qtbot, tab, mode: str, **params) -> None:
    """Until the depth map shown is the one of ``mode`` (and ``params``), detection at rest."""
    model = tab.model

    def detected():
        result = model._result_params
        return (model.state is SpaceTimeState.READY and result is not None
                and result.mode == mode
                and all(getattr(result, key) == value for key, value in params.items()))

    qtbot.waitUntil(detected, timeout=30000)


def shown_rows(panel) -> set[str]:
    form = panel.form
    return {form.labelForField(widget).text() for widget in (
        panel.theta_t, panel.theta_u, panel.theta_alpha, panel.blur, panel.relit,
        panel.peak_contrast, panel.peak_half_width, panel.n_min)
        if form.isRowVisible(widget)}


def test_peak_mode_finds_the_stripe_of_an_imported_session(qtbot, make_studio, tmp_path):
    tab = viewer(make_studio)
    panel = tab.params_panel
    assert panel.mode == "edge"
    assert shown_rows(panel) == {"θ_t:", "θ_u:", "θ_α:", "Blur σ:", "Relit edges:", "n_min:"}
    job = tab.open_session(str(import_stripe(tmp_path)))
    qtbot.waitUntil(lambda: not job.running and tab.model.state is SpaceTimeState.READY,
                    timeout=30000)
    edge_depth = tab.model.depth.copy()
    panel.set_mode("peak")
    assert shown_rows(panel) == {"Peak contrast:", "Fit half width:", "n_min:"}
    assert panel.params() == shipped_preset("peak")          # the preset's values, shown
    wait_detected(qtbot, tab, "peak")
    depth = tab.model.depth
    assert np.abs(depth - true_peak_times()).max() < 0.05     # the stripe's true peak times
    assert not np.allclose(np.nan_to_num(edge_depth), depth)  # not the edge detector's map
    assert "surface points (100.0 % of the pixels)" in tab.status_label.text()
    # a contrast above the stripe's (≈1500 counts): nothing, and the status says why
    panel.peak_contrast.setValue(3000.0)
    wait_detected(qtbot, tab, "peak", peak_contrast=3000.0)
    assert not np.isfinite(tab.model.depth).any()
    text = tab.status_label.text()
    assert "no stripe brighter than the background by peak_contrast = 3000 counts" in text
    assert "θ_t" not in text
    tab.refresh(force=True)
    assert tab.views.shown_points == 0
    assert [n.message for n in tab.context.notifier.history if n.level == "error"] == []


@pytest.mark.parametrize("last_mode", ["peak", "edge"])
def test_the_mode_and_both_modes_values_are_restored(qtbot, make_studio, last_mode):
    first = viewer(make_studio)
    panel = first.params_panel
    panel.theta_t.setValue(-70.0)
    panel.set_mode("peak")
    panel.peak_contrast.setValue(55.0)
    panel.peak_half_width.setValue(3)
    panel.median.setChecked(True)
    if last_mode == "edge":
        panel.set_mode("edge")
        assert panel.theta_t.value() == -70.0 and panel.median.isChecked()   # edge's own
    first.window().close()                                # the window saves its tabs
    tab = viewer(make_studio)
    panel = tab.params_panel
    assert panel.mode == last_mode and tab.model.params == panel.params()
    assert panel.form.isRowVisible(panel.peak_contrast) == (last_mode == "peak")
    panel.set_mode("peak")
    assert (panel.peak_contrast.value(), panel.peak_half_width.value()) == (55.0, 3)
    assert panel.median.isChecked()
    panel.set_mode("edge")
    assert panel.theta_t.value() == -70.0 and panel.params().mode == "edge"


def test_parameter_files_carry_the_mode(qtbot, make_studio, tmp_path):
    tab = viewer(make_studio)
    panel = tab.params_panel
    panel.set_mode("peak")
    panel.peak_contrast.setValue(42.5)
    assert panel.save_file(tmp_path / "mine.toml")
    assert load_params(tmp_path / "mine.toml") == panel.params()     # what --params reads
    assert load_params(tmp_path / "mine.toml").mode == "peak"
    panel.set_mode("edge")
    panel.theta_t.setValue(-66.0)
    # an edge file loaded while in peak mode switches to edge; peak's values are remembered
    panel.set_mode("peak")
    save_params(DetectionParams(theta_t=-90.0, blur_sigma=25.0, n_min=7), tmp_path / "e.toml")
    assert panel.load_file(tmp_path / "e.toml")
    assert panel.mode == "edge" and panel.theta_t.value() == -90.0 and panel.n_min.value() == 7
    assert panel.form.isRowVisible(panel.theta_t)
    assert "blur_sigma 25.0 → 20.0" in panel.file_label.text()       # the field's maximum
    qtbot.waitUntil(lambda: tab.model.params.mode == "edge"
                    and tab.model.params.theta_t == -90.0, timeout=5000)
    panel.set_mode("peak")
    assert panel.peak_contrast.value() == 42.5
    # a bad file: refused with the file's name and why, the fields stay, the error is told
    (tmp_path / "bad.toml").write_text('[detection]\nmode = "laser"\n')
    before = panel.params()
    assert not panel.load_file(tmp_path / "bad.toml")
    text = panel.file_label.text()
    assert text.startswith("parameters not loaded: ") and str(tmp_path / "bad.toml") in text
    assert "mode" in text and panel.params() == before
    assert [n.message for n in tab.context.notifier.history if n.level == "error"] == [text]
    # an unwritable target: refused, nothing written
    (tmp_path / "file").write_text("")
    assert not panel.save_file(tmp_path / "file" / "p.toml")
    assert panel.file_label.text().startswith("parameters not saved: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "e.toml", "file",
                                                          "mine.toml"]
