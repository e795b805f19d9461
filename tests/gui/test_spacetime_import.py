"""The Space-time viewer tab opens a session imported from a folder of TIFFs and shows it."""
from __future__ import annotations

import numpy as np
import tifffile

from devices.workflows.spacetime import SpaceTimeState
from processing.io.image_import import import_images
from processing.spacetime.synthetic import iter_frames, true_depth


def test_the_viewer_tab_opens_an_imported_session_and_shows_its_frames(qtbot, make_studio,
                                                                       tmp_path):
    from widgets.spacetime.tab import SpaceTimeTab

    tab = make_studio(connect=False, tab=1).findChild(SpaceTimeTab)
    frames = np.stack(list(iter_frames(true_depth((48, 64), 40, kind="sphere"), 40, seed=3)))
    (tmp_path / "in").mkdir()
    for index, frame in enumerate(frames):
        tifffile.imwrite(tmp_path / "in" / f"f{index}.tif", frame)
    import_images([tmp_path / "in"], tmp_path / "s")
    job = tab.open_session(str(tmp_path / "s"))
    qtbot.waitUntil(lambda: not job.running and tab.model.state is SpaceTimeState.READY,
                    timeout=30000)
    assert tab.model.stack.count == 40
    tab.t_slider.setValue(17)
    assert tab.current_t() == 17
    np.testing.assert_array_equal(tab.views.shown_frame, frames[17])
    tab.refresh(force=True)
    assert tab.views.shown_frames == 40 and tab.views.shown_points > 0
    assert "surface points" in tab.status_label.text()
    assert [n.message for n in tab.context.notifier.history if n.level == "error"] == []
