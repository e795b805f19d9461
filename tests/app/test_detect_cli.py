"""``ltstudio detect``: peak times of an imported stripe sequence, contract keys, refusals."""
from __future__ import annotations

import json

import numpy as np
import pytest
import tifffile

from app.cli import main
from processing.io.session import SessionWriter
from tests.processing.spacetime.test_peak import T, stripe_stack, true_peak_times


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture
def imported(tmp_path, capsys):
    """Two stripe sweeps as 16-bit TIFFs imported at 0° and 90°; the second peaks 5 frames
    later."""
    (tmp_path / "in").mkdir()
    sweeps = [stripe_stack(seed=1), np.roll(stripe_stack(seed=2), 5, axis=0)]
    for index, frame in enumerate(np.concatenate(sweeps)):
        tifffile.imwrite(tmp_path / "in" / f"line_{index:03d}.tif", frame)
    code, _, err = run(capsys, "session", "import", str(tmp_path / "in"), "--out",
                       str(tmp_path / "s"), "--angles", "0,90")
    assert code == 0, err
    return tmp_path / "s"


def test_peak_detection_on_an_imported_session_gives_the_known_peak_times(imported, tmp_path,
                                                                           capsys):
    for orientation, shift in ((0, 0.0), (1, 5.0)):
        out = tmp_path / f"depth{orientation}.tif"
        code, stdout, err = run(capsys, "detect", str(imported), "--mode", "peak",
                                "--orientation", str(orientation), "--depth-map", str(out),
                                "--json")
        assert code == 0, err
        data = json.loads(stdout)
        depth = tifffile.imread(out)
        assert depth.dtype == np.float32 and depth.shape == true_peak_times().shape
        assert np.abs(depth - (true_peak_times() + shift)).max() < 0.05
        assert data["coverage"] == 1.0 and data["pixels"] == depth.size
        assert data["frames"] == T and data["mode"] == "peak" and data["seconds"] > 0
        assert data["angle_deg"] == (0.0, 90.0)[orientation]


def test_edge_mode_is_the_default_and_finds_no_sheet_edge_in_a_stripe(imported, tmp_path,
                                                                      capsys):
    """A stripe whose time changes by 0.01 frame per pixel has almost no g_u: the edge
    detector's θ_u (an edge must darken along the laser direction) keeps nothing."""
    out = tmp_path / "edge.tif"
    code, stdout, err = run(capsys, "detect", str(imported), "--depth-map", str(out), "--json")
    assert code == 0, err
    data = json.loads(stdout)
    assert data["mode"] == "edge"
    assert data["coverage"] == 0.0 and data["pixels"] == 0 and data["t_range"] is None
    assert np.isnan(tifffile.imread(out)).all()


def test_bad_input_is_one_line_and_writes_no_depth_map(imported, tmp_path, capsys):
    out = tmp_path / "d.tif"
    code, _, err = run(capsys, "detect", str(imported), "--orientation", "2",
                       "--depth-map", str(out))
    assert code == 2 and "--orientation 2" in err and "has 2 orientation(s)" in err
    with SessionWriter.create(tmp_path / "colour", profile={}, plan={"name": "x"}) as writer:
        for step in range(3):
            writer.append_frame(np.zeros((8, 8, 3), np.uint8), step_index=step,
                                metadata={"sheet": step})
        writer.finish(3)
    code, _, err = run(capsys, "detect", str(tmp_path / "colour"), "--depth-map", str(out))
    assert code == 2 and "colour" in err and err.count("\n") == 1
    with SessionWriter.create(tmp_path / "empty", profile={}, plan={"name": "x"}) as writer:
        writer.finish(0)
    code, _, err = run(capsys, "detect", str(tmp_path / "empty"), "--depth-map", str(out))
    assert code == 2 and "the session has no frames" in err
    code, _, err = run(capsys, "detect", str(tmp_path / "nowhere"), "--depth-map", str(out))
    assert code == 2 and "nowhere" in err
    assert not out.exists() and not list(tmp_path.glob(".d.*"))
