"""Files from elsewhere, read by the tabs (issue 11): a garbled file is refused with one line
that names it, in the notification panel, and the tab is left as it was — nothing executed,
nothing written, nothing changed on screen.

- The calibration wizard's *Re-fit a saved session…* (``CalibrationWorkflow.start_fit``) on
  copies of a real small calibration session with its step log cut in a line, its group or
  array ``zarr.json`` garbled, a frame chunk deleted or flipped, or a folder that is no
  session.
- The waves tab's *Load preset…* and its actuator profile (a ``.toml`` file), garbled every
  way `tests.app.test_hostile_files` garbles them (truncated, bit-flipped, empty, blank, a
  calibration, a PNG, a folder, a pickle that would create a marker file).

(The space-time tab's calibration and session are covered in
tests/gui/test_spacetime_viewer.py and tests/app/test_damaged_frames.py.)
"""
from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from devices.workflows.calibration import CalibrationState
from processing.io.session import open_session
from tests.app.test_hostile_files import GARBLINGS, _garble, valid  # noqa: F401 (fixture)
from tests.gui.small_rig import record_calibration_session, small_rig_profile


def errors(window) -> list[str]:
    return [n.message for n in window.context.notifier.history if n.level == "error"]


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file of a folder and its bytes (a reader must not change what it refuses)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


# --- the calibration wizard's re-fit ------------------------------------------------------------

def _cut_log(session: Path) -> Path:
    """The step log cut in the middle of a line, half-way (a copy interrupted)."""
    log = session / "steps.jsonl"
    data = log.read_bytes()
    cut = data.index(b"\n", len(data) // 2) - 5
    log.write_bytes(data[:cut])
    return session


def _garble_json(path: Path) -> None:
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 6] = b"\xff\x00{]\x01\x02"
    path.write_bytes(bytes(data))


def _flip_chunk(session: Path, frame: int) -> None:
    path = open_session(session).chunk_path(frame)
    data = bytearray(path.read_bytes())
    for offset in range(len(data) // 2 - 4, len(data) // 2 + 4):
        data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


def _sheet_frame(session: Path) -> int:
    return next(r["frame"] for r in open_session(session).frame_records
                if r["metadata"]["role"] == "sheet")


# name → (garble the copy, return the file the message must name; what else it must say)
SESSION_GARBLINGS: dict[str, tuple[Callable[[Path], Path], str]] = {
    "log cut in a line": (_cut_log, "orientation"),
    "group zarr.json garbled": (lambda s: (_garble_json(s / "zarr.json"), s / "zarr.json")[1],
                                "not readable JSON"),
    "array zarr.json garbled": (lambda s: (_garble_json(s / "frames" / "zarr.json"),
                                           s / "frames" / "zarr.json")[1],
                                "not a readable Zarr array"),
    "chunk deleted": (lambda s: (open_session(s).chunk_path(_sheet_frame(s)).unlink(), s)[1],
                      "is missing"),
    "chunk flipped": (lambda s: (_flip_chunk(s, _sheet_frame(s)), s)[1], "is damaged"),
    "not a session": (lambda s: (shutil.rmtree(s), s.mkdir(), s)[2], "not a session"),
}


@pytest.fixture(scope="module")
def calibration_session(tmp_path_factory):
    return record_calibration_session(tmp_path_factory.mktemp("refit") / "calibration")


def test_the_wizard_refuses_a_garbled_session_and_is_left_as_it_was(qtbot, make_studio,
                                                                    tmp_path,
                                                                    calibration_session):
    from widgets.calibration.tab import CalibrationTab

    window = make_studio(profile=str(small_rig_profile(tmp_path / "small.toml")), tab=0)
    tab = window.findChild(CalibrationTab)
    model, studio = tab.model, window.context.studio
    # the intact session fits, and its calibration becomes the studio's
    model.start_fit(str(calibration_session))
    qtbot.waitUntil(lambda: model.state is not CalibrationState.FITTING, timeout=120000)
    assert model.state is CalibrationState.RESULTS, tab.status.text()
    saved = tmp_path / "calibration.npz"
    model.accept(saved)
    qtbot.waitUntil(lambda: model.state is CalibrationState.SAVED, timeout=30000)
    model.reject()                                   # back on the target page, to re-fit
    assert model.state is CalibrationState.SETUP and tab.stack.currentIndex() == 0
    shared = studio.calibration
    page = tab.target_page
    fields = (page.target_combo.currentText(), page.orientations_edit.text(),
              page.sheets_spin.value())
    results_text = tab.results_page.results_label.text()
    assert errors(window) == []

    for name, (garble, reason) in SESSION_GARBLINGS.items():
        folder = tmp_path / name.replace(" ", "-")
        shutil.copytree(calibration_session, folder)
        named = garble(folder)
        before = snapshot(folder)
        count = len(errors(window))
        model.start_fit(str(folder))
        qtbot.waitUntil(lambda: model.state is not CalibrationState.FITTING, timeout=120000)
        qtbot.waitUntil(lambda: len(errors(window)) > count, timeout=5000)
        new = errors(window)[count:]
        assert len(new) == 1, (name, new)
        message = new[0]
        assert str(named) in message and reason in message, (name, message)
        assert "\n" not in message and "Traceback" not in message, (name, message)
        assert "c00000" in tab.status.text(), name              # and in the status line, red
        # the tab as it was: the target page, its fields, no fit, the studio's calibration
        assert model.state is CalibrationState.SETUP and tab.stack.currentIndex() == 0, name
        assert (page.target_combo.currentText(), page.orientations_edit.text(),
                page.sheets_spin.value()) == fields, name
        assert model.fit is None and model.report is None, name
        assert tab.results_page.results_label.text() == results_text, name
        assert studio.calibration is shared and shared.path == saved, name
        assert snapshot(folder) == before, f"{name}: the refused session was changed"
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == ["calibration.npz",
                                                                        "small.toml"]


# --- the waves tab: presets and actuator profiles ---------------------------------------------------

def test_the_waves_tab_refuses_garbled_presets_and_actuators_and_is_left_as_it_was(
        qtbot, make_studio, valid, tmp_path):  # noqa: F811 (the fixture imported above)
    from widgets.waves.tab import WavesTab

    window = make_studio(tab=4)
    tab = window.findChild(WavesTab)
    model = tab.model
    qtbot.waitUntil(lambda: not window.context.tasks.active, timeout=30000)
    tab.request_y.spin.setValue(0.07)
    assert model.choose_actuator("small")
    request, actuator = model.request, model.actuator
    shown = (tab.request_y.value(), tab.actuator_combo.currentText())
    start = before = len(errors(window))
    cases = [("preset", g, model.load_preset) for g in GARBLINGS["preset"]]
    cases += [("actuator", g, model.choose_actuator) for g in GARBLINGS["actuator"]]
    for kind, garbling, load in cases:
        bad, marker = _garble(valid, kind, garbling, tmp_path / f"{kind}-{garbling.name}")
        where = f"{kind} {garbling.name}"
        assert load(bad) is False, where
        new = errors(window)[before:]
        assert len(new) == 1, (where, new)
        assert str(bad) in new[0] and "\n" not in new[0], (where, new[0])
        assert not marker.exists(), f"{where}: the file's code was executed"
        assert model.request == request and model.actuator is actuator, where
        assert (tab.request_y.value(), tab.actuator_combo.currentText()) == shown, where
        before += 1
    assert len(errors(window)) - start == len(cases) == 16        # one line per refused file
