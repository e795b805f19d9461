"""``ltstudio session import``: JSON contract, sidecar, one-line refusals, no half-made session."""
from __future__ import annotations

import json

import numpy as np
import tifffile

from app.cli import main
from processing.io.session import open_session


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def tiff_folder(folder, count: int = 8, shape=(30, 40)) -> list[np.ndarray]:
    folder.mkdir()
    rng = np.random.default_rng(5)
    frames = [rng.integers(0, 4096, shape, dtype=np.uint16) for _ in range(count)]
    for index, frame in enumerate(frames):
        tifffile.imwrite(folder / f"scan_{index + 1}.tif", frame)
    return frames


def test_import_reports_the_contract_keys_and_the_session_opens(tmp_path, capsys):
    frames = tiff_folder(tmp_path / "in")
    code, out, err = run(capsys, "session", "import", str(tmp_path / "in"),
                         "--out", str(tmp_path / "s"), "--angles", "0,90", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert (data["frames"], data["shape"], data["dtype"]) == (8, [30, 40], "uint16")
    assert (data["sweeps"], data["sheets"], data["angles_deg"]) == (2, 4, [0.0, 90.0])
    reader = open_session(tmp_path / "s")
    assert np.array_equal(reader.stack(), np.stack(frames))
    code, out, _ = run(capsys, "session", "info", str(tmp_path / "s"), "--verify", "--json")
    info = json.loads(out)
    assert code == 0 and info["complete"] and info["total_steps"] == 8
    assert info["verify"] == {"checked": 8, "corrupt": [], "missing": []}
    assert "plan_error" not in info and info["imported_from"] == str(tmp_path / "in")
    code, _, err = run(capsys, "session", "resume", str(tmp_path / "s"))
    assert code == 2 and "no plan to rebuild or resume" in err


def test_a_sidecar_orders_the_frames(tmp_path, capsys):
    frames = tiff_folder(tmp_path / "in", count=3)
    sidecar = tmp_path / "order.csv"
    sidecar.write_text("file,exposure_s\nscan_3.tif,0.5\nscan_1.tif,0.25\nscan_2.tif,1\n")
    code, out, err = run(capsys, "session", "import", str(tmp_path / "in"), "--out",
                         str(tmp_path / "s"), "--sidecar", str(sidecar), "--json")
    assert code == 0, err
    reader = open_session(tmp_path / "s")
    assert np.array_equal(reader.stack(), np.stack([frames[2], frames[0], frames[1]]))
    assert [r["metadata"]["exposure_s"] for r in reader.frame_records] == [0.5, 0.25, 1.0]


def test_bad_input_exits_2_with_one_line_naming_the_file_and_no_session(tmp_path, capsys):
    tiff_folder(tmp_path / "in", count=4)
    tifffile.imwrite(tmp_path / "in" / "scan_5.tif", np.zeros((31, 40), np.uint16))
    code, out, err = run(capsys, "session", "import", str(tmp_path / "in"),
                         "--out", str(tmp_path / "s"))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "scan_5.tif: 40×31 px, but scan_1.tif is 40×30" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]
    code, _, err = run(capsys, "session", "import",
                       *(str(tmp_path / "in" / f"scan_{i}.tif") for i in (1, 2, 3)),
                       "--out", str(tmp_path / "s"), "--channel", "r")
    assert code == 2 and "a grayscale image has no channel 'r'" in err
    code, _, err = run(capsys, "session", "import", str(tmp_path / "in"), "--out",
                       str(tmp_path / "s"), "--angles", "0,x")
    assert code == 2 and "--angles '0,x'" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]
