"""Files from elsewhere, garbled every way a disk, a network or a colleague can garble them.

Every kind of file the studio reads — calibration ``.npz``, meshes (PLY, STL, OBJ), detection
parameters, actuator profiles, device profiles, rig descriptions, target definitions, wave
presets — is truncated, bit-flipped, emptied, replaced by a file of another kind or a folder,
or by a pickle whose unpickling would create a marker file; every command that reads it must
then exit 2 with one line naming the file: no traceback, no crash, nothing executed, no output
left behind. The cases run in-process through ``app.cli.main`` (fast); for every command one
case also runs as a real ``python -m app`` process (a crash there would be a signal, not an
exception).
"""
from __future__ import annotations

import os
import pathlib
import pickle
import re
import shutil
import subprocess
import sys
import zlib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

from app.cli import main
from resources import VIRTUAL_PROFILE, resource_path
from tests.calibrations import write_parallel_calibration
from tests.cli_server import run as cli_run

REPO = Path(__file__).resolve().parents[2]


class PlantedPayload:
    """Unpickling this creates ``marker``: proof that a reader executed a file's code."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.marker),))


def _png() -> bytes:
    """A real 1×1 PNG image."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return (len(body).to_bytes(4, "big") + kind + body
                + zlib.crc32(kind + body).to_bytes(4, "big"))
    header = (1).to_bytes(4, "big") * 2 + bytes([8, 0, 0, 0, 0])
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
            + chunk(b"IDAT", zlib.compress(b"\x00\x00")) + chunk(b"IEND", b""))


def _flip(data: bytes, *offsets: int) -> bytes:
    flipped = bytearray(data)
    for offset in offsets:
        flipped[offset] ^= 0xFF
    return bytes(flipped)


def _cut_toml(data: bytes) -> bytes:
    """Cut in the middle of the last ``key = value`` line, right after its ``=``."""
    last = list(re.finditer(rb"(?m)^[ \t]*[A-Za-z_][A-Za-z0-9_]*[ \t]*=", data))[-1]
    return data[:last.end()]


def _ply_binary_face_flip(data: bytes) -> bytes:
    """Flip the high byte of the first face's first vertex index (sphere: 'list uchar int')."""
    header_end = data.index(b"end_header\n") + len(b"end_header\n")
    vertices = int(re.search(rb"element vertex (\d+)", data).group(1))
    properties = len(re.findall(rb"property float", data[:header_end]))
    return _flip(data, header_end + vertices * 4 * properties + 1 + 3)


# --- valid inputs: each loader accepts them (test_valid_inputs_are_accepted) ------------------

def _calibration(path: Path) -> Path:
    return write_parallel_calibration(path, 6, 4, sheets=4, samples=60,
                                      bounds_mm=[[-10.0, -10, -60], [10, 10, 60]])


@pytest.fixture(scope="module")
def valid(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("valid")
    sphere = pv.Sphere(theta_resolution=6, phi_resolution=5)
    files = {"calibration": _calibration(folder / "calib.npz")}
    for name, suffix, binary in (("ply", ".ply", True), ("ply-ascii", ".ply", False),
                                 ("stl", ".stl", True), ("stl-ascii", ".stl", False),
                                 ("obj", ".obj", None)):
        files[name] = folder / f"{name}{suffix}"
        sphere.save(files[name], **({} if binary is None else {"binary": binary}))
    for name, source in (("params", resource_path("presets", "detection", "default.toml")),
                         ("actuator", resource_path("actuators", "small.toml")),
                         ("profile", VIRTUAL_PROFILE),
                         ("rig", resource_path("rigs", "default.toml")),
                         ("target", resource_path("targets", "dots-10mm.toml")),
                         ("preset", resource_path("presets", "waves", "anisotropic-small.json"))):
        files[name] = Path(shutil.copy(source, folder / f"{name}{source.suffix}"))
    files["points"] = folder / "points.csv"
    files["points"].write_text("u,v,t\n1,2,1.5\n")
    files["image"] = folder / "board.png"
    files["image"].write_bytes(_png())
    return files


# --- the garblings ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Garbling:
    name: str
    # (valid file's bytes, target, marker, all valid files) → the garbled bytes, or None when
    # ``make`` created the target itself
    make: Callable[[bytes, Path, Path, dict], bytes | None]


def _folder(data: bytes, target: Path, marker: Path, valid: dict) -> None:
    target.mkdir()


def _pickle(data: bytes, target: Path, marker: Path, valid: dict) -> bytes:
    return pickle.dumps(PlantedPayload(marker))


def _object_npz(data: bytes, target: Path, marker: Path, valid: dict) -> None:
    with open(target, "wb") as stream:
        np.savez(stream, ray_origin=np.array([PlantedPayload(marker)], dtype=object))


def _single_npy(data: bytes, target: Path, marker: Path, valid: dict) -> None:
    with open(target, "wb") as stream:
        np.save(stream, np.zeros((4, 6, 3)))


def _other_npz(data: bytes, target: Path, marker: Path, valid: dict) -> None:
    with open(target, "wb") as stream:
        np.savez(stream, frames=np.zeros((2, 4, 6), np.uint16))


def _simple(name: str, make: Callable[[bytes], bytes]) -> Garbling:
    return Garbling(name, lambda data, target, marker, valid: make(data))


COMMON = [_simple("empty", lambda data: b""),
          _simple("png", lambda data: _png()),
          Garbling("folder", _folder),
          Garbling("pickle", _pickle)]
TEXT = [_simple("truncated", _cut_toml),
        _simple("bit-flipped", lambda data: _flip(data, len(data) // 2)),
        _simple("white-space", lambda data: b" \n\t\n"),
        Garbling("calibration-npz", lambda data, target, marker, valid:
                 valid["calibration"].read_bytes()),
        *COMMON]
GARBLINGS: dict[str, list[Garbling]] = {
    "calibration": [_simple("truncated", lambda data: data[:len(data) // 2]),
                    _simple("truncated-to-header", lambda data: data[:30]),
                    _simple("bit-flipped", lambda data: _flip(data, len(data) // 3)),
                    _simple("bit-flipped-directory", lambda data: _flip(data, len(data) - 30)),
                    _simple("text", lambda data: b"u,v,t\n1,2,3\n"),
                    Garbling("object-array", _object_npz),
                    Garbling("single-npy", _single_npy),
                    Garbling("other-npz", _other_npz),
                    *COMMON],
    "ply": [_simple("truncated", lambda data: data[:len(data) * 2 // 3]),
            _simple("truncated-header", lambda data: data[:60]),
            _simple("bit-flipped-faces", _ply_binary_face_flip),
            _simple("bit-flipped-header", lambda data: _flip(data, data.index(b"element face")
                                                             + len(b"element face "))),
            _simple("text", lambda data: b"hello\n"), *COMMON],
    "ply-ascii": [_simple("truncated", lambda data: data[:len(data) // 2]),
                  _simple("bit-flipped", lambda data: _flip(data, len(data) * 3 // 4))],
    "stl": [_simple("truncated", lambda data: data[:len(data) // 2]),
            _simple("bit-flipped-count", lambda data: _flip(data, 81)), *COMMON],
    "stl-ascii": [_simple("truncated", lambda data: data[:len(data) // 2]),
                  _simple("bit-flipped", lambda data: _flip(data, len(data) // 2))],
    "obj": [_simple("truncated", lambda data: data[:len(data) // 2]),
            _simple("bit-flipped", lambda data: _flip(data, data.index(b"\nf ") + 3)),
            *COMMON],
    "params": TEXT, "actuator": TEXT, "profile": TEXT, "rig": TEXT, "target": TEXT,
    "preset": [_simple("truncated", lambda data: data[:len(data) // 2]),
               *[g for g in TEXT if g.name != "truncated"]],
}

# Every command that reads each kind: argv for (bad file, valid inputs, output folder).
Argv = Callable[[Path, dict, Path], list[str]]
COMMANDS: dict[str, dict[str, Argv]] = {
    "calibration": {
        "triangulate": lambda bad, v, out: ["triangulate", "--calibration", str(bad),
                                            "--points", str(v["points"])],
        "reconstruct surface": lambda bad, v, out: [
            "reconstruct", "surface", str(out / "session"), "--calibration", str(bad),
            "--out", str(out / "mesh.ply")],
        "calibrate validate": lambda bad, v, out: [
            "calibrate", "validate", "--calibration", str(bad), "--keep-scan",
            str(out / "scan")]},
    "mesh": {"simulate scan --mesh": lambda bad, v, out: [
        "simulate", "scan", "--mesh", str(bad), "--resolution", "32x24", "--frames", "4",
        "--out", str(out / "session")]},
    "params": {"reconstruct surface --params": lambda bad, v, out: [
        "reconstruct", "surface", str(out / "session"), "--calibration",
        str(v["calibration"]), "--params", str(bad), "--out", str(out / "mesh.ply")]},
    "actuator": {"waves render --actuator": lambda bad, v, out: [
        "waves", "render", "--alpha-x", "0.1", "--alpha-y", "0.05", "--seconds", "0.1",
        "--actuator", str(bad), "--out", str(out / "drive.wav")]},
    "profile": {
        "devices check --profile": lambda bad, v, out: ["devices", "check", "--profile",
                                                        str(bad)],
        "acquire --profile": lambda bad, v, out: ["acquire", "sweep", "-p", "sheets=2",
                                                  "--profile", str(bad), "--out",
                                                  str(out / "session")]},
    "rig": {"simulate scan --rig": lambda bad, v, out: [
        "simulate", "scan", "--rig", str(bad), "--resolution", "32x24", "--frames", "4",
        "--out", str(out / "session")]},
    "target": {"calibrate intrinsics --target": lambda bad, v, out: [
        "calibrate", "intrinsics", "--target", str(bad), str(v["image"])]},
}
MESH_KINDS = ("ply", "ply-ascii", "stl", "stl-ascii", "obj")
SUFFIX = {"calibration": ".npz", "ply": ".ply", "ply-ascii": ".ply", "stl": ".stl",
          "stl-ascii": ".stl", "obj": ".obj", "params": ".toml", "actuator": ".toml",
          "profile": ".toml", "rig": ".toml", "target": ".toml", "preset": ".json"}


def _command_cases():
    for kind, garblings in GARBLINGS.items():
        family = "mesh" if kind in MESH_KINDS else kind
        for command in COMMANDS.get(family, {}):
            for garbling in garblings:
                yield pytest.param(kind, garbling, command,
                                   id=f"{command}-{kind}-{garbling.name}")


CASES = list(_command_cases())


def _garble(valid: dict[str, Path], kind: str, garbling: Garbling, folder: Path
            ) -> tuple[Path, Path]:
    """The garbled file (named like a file of its kind) and the payload's marker path."""
    folder.mkdir()
    bad, marker = folder / f"bad-{garbling.name}{SUFFIX[kind]}", folder / "EXECUTED"
    data = garbling.make(valid[kind].read_bytes(), bad, marker, valid)
    if data is not None:
        bad.write_bytes(data)
    return bad, marker


def _assert_refused(code: int, err: str, bad: Path, marker: Path, out: Path) -> None:
    lines = err.strip().splitlines()
    assert code == 2, err
    assert "Traceback" not in err
    assert len(lines) == 1 and lines[0].startswith("ltstudio: error: "), err
    assert str(bad) in lines[0], f"the message does not name {bad}: {lines[0]}"
    assert not marker.exists(), "the file's code was executed"
    assert out.is_dir() and not any(out.iterdir()), f"left behind: {list(out.iterdir())}"


def test_the_payload_would_run_if_unpickled(tmp_path):
    """The pickle cases can fail: unpickling the payload does create the marker."""
    marker = tmp_path / "EXECUTED"
    pickle.loads(pickle.dumps(PlantedPayload(marker)))
    assert marker.exists()
    marker.unlink()
    _object_npz(b"", tmp_path / "object.npz", marker, {})
    with np.load(tmp_path / "object.npz", allow_pickle=True) as data:
        data["ray_origin"]
    assert marker.exists()


def test_valid_inputs_are_accepted(valid):
    """The garbled files start from files every reader accepts."""
    from devices.profile import load_profile
    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.targets import load_target
    from processing.rig.description import load_rig
    from processing.rig.shapes import read_mesh
    from processing.spacetime.params import load_params
    from processing.waves.actuators import load_actuator
    from processing.waves.presets import read_preset

    assert load_calibration(valid["calibration"]).resolution == (6, 4)
    for kind in MESH_KINDS:
        assert read_mesh(valid[kind]).n_cells == pv.Sphere(theta_resolution=6,
                                                           phi_resolution=5).n_cells
    load_params(valid["params"]), load_actuator(valid["actuator"]), load_rig(valid["rig"])
    assert load_profile(valid["profile"]).roles and load_target(valid["target"]).point_count
    assert read_preset(valid["preset"])["terms"] == 5


@pytest.mark.parametrize(("kind", "garbling", "command"), CASES)
def test_a_command_refuses_a_garbled_file(valid, tmp_path, capsys, kind, garbling, command):
    bad, marker = _garble(valid, kind, garbling, tmp_path / "in")
    out = tmp_path / "out"
    out.mkdir()
    family = "mesh" if kind in MESH_KINDS else kind
    code = main(COMMANDS[family][command](bad, valid, out))
    _assert_refused(code, capsys.readouterr().err, bad, marker, out)


@pytest.mark.parametrize("garbling", GARBLINGS["preset"], ids=lambda g: g.name)
def test_a_garbled_preset_is_refused(valid, tmp_path, garbling):
    """Presets have no command: the GUI reads them through `read_preset` (one error type)."""
    from processing.waves.presets import PresetError, read_preset

    bad, marker = _garble(valid, "preset", garbling, tmp_path / "in")
    with pytest.raises(PresetError) as refused:
        read_preset(bad)
    message = str(refused.value)
    assert message.startswith(str(bad)) and "\n" not in message
    assert not marker.exists()


# --- the same as real processes: one case per command -----------------------------------------

def ltstudio(*args: str) -> subprocess.CompletedProcess:
    return cli_run([sys.executable, "-m", "app", *args], cwd=REPO, capture_output=True,
                   text=True, timeout=180,
                   env={**os.environ, "QT_QPA_PLATFORM": "offscreen"})


PROCESS_CASES = [("calibration", "bit-flipped", "triangulate"),
                 ("calibration", "truncated", "reconstruct surface"),
                 ("calibration", "object-array", "calibrate validate"),
                 ("ply", "truncated", "simulate scan --mesh"),
                 ("ply", "bit-flipped-faces", "simulate scan --mesh"),
                 ("actuator", "truncated", "waves render --actuator"),
                 ("profile", "png", "devices check --profile"),
                 ("profile", "empty", "acquire --profile"),
                 ("target", "pickle", "calibrate intrinsics --target")]
PROCESS_IDS = [f"{command}-{kind}-{garbling}" for kind, garbling, command in PROCESS_CASES]


@pytest.fixture(scope="module")
def process_results(valid, tmp_path_factory) -> dict[str, tuple]:
    """Every process case, run two at a time (each process spends ~2 s importing)."""
    runs = {}
    for case_id, (kind, garbling_name, command) in zip(PROCESS_IDS, PROCESS_CASES):
        folder = tmp_path_factory.mktemp("process")
        garbling = next(g for g in GARBLINGS[kind] if g.name == garbling_name)
        bad, marker = _garble(valid, kind, garbling, folder / "in")
        out = folder / "out"
        out.mkdir()
        family = "mesh" if kind in MESH_KINDS else kind
        runs[case_id] = (COMMANDS[family][command](bad, valid, out), bad, marker, out)
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = dict(zip(runs, pool.map(lambda run: ltstudio(*run[0]), runs.values())))
    return {case_id: (results[case_id], *runs[case_id][1:]) for case_id in runs}


@pytest.mark.parametrize("case_id", PROCESS_IDS)
def test_a_real_process_refuses_a_garbled_file(process_results, case_id):
    result, bad, marker, out = process_results[case_id]
    assert result.returncode == 2, f"exit {result.returncode} (a negative code is a signal)"
    _assert_refused(result.returncode, result.stderr, bad, marker, out)


# --- outputs that cannot be written -----------------------------------------------------------

def _unwritable(tmp_path: Path) -> list[Path]:
    (tmp_path / "a-file").write_text("x")
    outs = [Path("/proc/x/out.ply"), Path("/proc/out.ply"), tmp_path / "a-file" / "out.ply",
            tmp_path / "a-folder.ply"]
    for suffix in (".ply", ".tif", ".wav", ".npz"):      # a folder where the file would go
        outs[-1].with_suffix(suffix).mkdir()
    if os.geteuid() != 0:                 # root writes into read-only folders anyway
        locked = tmp_path / "read-only"
        locked.mkdir(mode=0o555)
        outs.append(locked / "out.ply")
    return outs


def _tree(folder: Path) -> list[Path]:
    return sorted(folder.rglob("*"))


def test_an_unwritable_out_is_refused_before_any_work(valid, tmp_path, capsys):
    outs = _unwritable(tmp_path)
    before = _tree(tmp_path)
    for out in outs:
        wav = out.with_suffix(".wav")
        for argv in (["reconstruct", "surface", str(tmp_path / "no-session"), "--calibration",
                      str(valid["calibration"]), "--out", str(out)],
                     ["reconstruct", "surface", str(tmp_path / "no-session"), "--calibration",
                      str(valid["calibration"]), "--out", str(tmp_path / "fine.ply"),
                      "--depth-map", str(out.with_suffix(".tif"))],
                     ["waves", "render", "--alpha-x", "0.1", "--alpha-y", "0.05", "--seconds",
                      "0.1", "--out", str(wav)],
                     ["calibrate", "scanner", str(tmp_path / "no-session"), "--out",
                      str(out.with_suffix(".npz"))]):
            code = main(argv)
            err = capsys.readouterr().err
            assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
            named = argv[argv.index("--depth-map") + 1] if "--depth-map" in argv \
                else argv[argv.index("--out") + 1]
            assert named in err, err
    assert _tree(tmp_path) == before          # nothing created, nothing left


def test_every_reader_error_exits_2_even_where_a_command_does_not_convert_it(valid, tmp_path):
    """`app.cli.file_errors` holds the error type of every reader and of the writer."""
    from app.cli import file_errors
    from devices.profile import load_profile
    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.targets import load_target
    from processing.io.atomic import check_writable
    from processing.rig.description import load_rig
    from processing.rig.shapes import read_mesh
    from processing.spacetime.params import load_params
    from processing.waves.actuators import load_actuator
    from processing.waves.presets import read_preset

    empty = tmp_path / "empty"
    empty.mkdir()
    readers = {"calibration": load_calibration, "ply": read_mesh, "params": load_params,
               "actuator": load_actuator, "profile": load_profile, "rig": load_rig,
               "target": load_target, "preset": read_preset,
               "out": lambda path: check_writable(Path("/proc/x") / path.name)}
    for kind, reader in readers.items():
        path = empty / f"empty{SUFFIX.get(kind, '.ply')}"
        path.write_bytes(b"")
        with pytest.raises(file_errors()) as refused:
            reader(path)
        assert type(refused.value).__name__.endswith("Error"), kind
