"""Contract test: every registered device plugin against its role's protocol.

Each plugin found through the entry-point group must import, declare its name and kind, build
an instance without I/O that offers every member of its protocol, and fail a connection to an
unreachable URL with a `DeviceError` naming the URL. Plugins that can connect here — the
simulators, the serial drivers against their emulators on pseudo-terminals, the OpenCV camera
on a video file, the RAW-folder camera on a temporary folder — then run the behavioural
contract of their kind. Every registered plugin needs an entry in `CONNECTIONS` and
`UNREACHABLE`, so a new plugin cannot slip past the contract.
"""
from __future__ import annotations

import builtins
import inspect
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, Protocol

import numpy as np
import pytest

from devices.errors import DeviceCancelled, DeviceError, DeviceNotConnected
from devices.protocols import KIND_PROTOCOLS, Device, Frame, FrameMetadata
from devices.registry import PluginInfo, discover
from devices.sim.scene import reset_scenes
from tests.waiting import wait_until

PLUGINS: dict[str, PluginInfo] = discover(refresh=True)
WAIT_S = 15.0


@dataclass
class Connection:
    """How to connect one plugin here, and what its device can do."""

    url: str
    settings: dict[str, Any] = field(default_factory=dict)
    exposure_settable: bool = True
    wavelength_nm: float = 550.0           # a wavelength the filter can take
    feed: Callable[[], None] = lambda: None  # makes a new frame available (RAW folder)
    available: bool = True                 # False: no such hardware here, connect must say so


# -- per-plugin connections -----------------------------------------------------------------
def video_file(tmp_path: Path, frames: int = 40) -> Path:
    import cv2
    path = tmp_path / "contract.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, (64, 48))
    for i in range(frames):
        writer.write(np.full((48, 64, 3), 5 * i, np.uint8))
    writer.release()
    return path


def dng_feeder(folder: Path) -> Callable[[], None]:
    """Write a new minimal RGGB DNG into ``folder`` at each call (a DSLR taking a shot)."""
    import tifffile
    count = 0

    def feed() -> None:
        nonlocal count
        count += 1
        cfa = np.full((32, 48), 600 + count, np.uint16)
        identity = (1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1)
        tags = [(33421, "H", 2, (2, 2), True), (33422, "B", 4, (0, 1, 1, 2), True),
                (50706, "B", 4, (1, 4, 0, 0), True), (50708, "s", 0, "LTS contract", True),
                (50714, "H", 1, (512,), True), (50717, "H", 1, (16383,), True),
                (50721, "2i", 9, identity, True)]
        tifffile.imwrite(folder / f"IMG_{count:04d}.dng", cfa, photometric=32803,
                         extratags=tags)

    return feed


def raw_folder_connection(tmp_path: Path) -> Connection:
    folder = tmp_path / "tether"
    folder.mkdir()
    return Connection(str(folder), {"poll_interval_s": 0.02}, exposure_settable=False,
                      feed=dng_feeder(folder))


def replay_connection(tmp_path: Path) -> Connection:
    """A recorded 20-frame session, replayed in a loop at 50 frames/s."""
    from processing.io.session import SessionWriter
    writer = SessionWriter.create(tmp_path / "replay", profile={}, plan={"name": "count"},
                                  capacity=20)
    for index in range(20):
        writer.append_frame(np.full((48, 64), 100 + index, np.uint16), step_index=index,
                            metadata={})
    writer.finish(20)
    writer.close()
    return Connection(str(tmp_path / "replay"), {"fps": 50.0, "loop": True})


def sounddevice_connection(tmp_path: Path) -> Connection:
    """The default output; marked unavailable when this machine has no output device."""
    import sounddevice
    has_output = any(d["max_output_channels"] > 0 for d in sounddevice.query_devices())
    return Connection("default", {"samplerate": 48000}, available=has_output)


CONNECTIONS: dict[str, Callable[[Path], Connection]] = {
    "sim-camera": lambda tmp: Connection("sim://contract", {"width": 160, "height": 120}),
    "sim-sheet-projector": lambda tmp: Connection("sim://contract", {"sheet_count": 64}),
    "sim-turntable": lambda tmp: Connection("sim://contract", {"speed_deg_per_s": 360.0}),
    "sim-filter": lambda tmp: Connection("sim://contract/filter",
                                         {"min_nm": 400.0, "max_nm": 720.0, "settle_s": 0.01}),
    "sim-light-selector": lambda tmp: Connection("sim://contract",
                                                 {"sources": ["xenon", "uv-led-365"]}),
    "sim-audio": lambda tmp: Connection("sim://contract", {"samplerate": 8000}),
    "grbl-turntable": lambda tmp: Connection("pty-emulator://grbl"),
    "fw102c-wheel": lambda tmp: Connection("pty-emulator://fw102c",
                                           {"filters_nm": [400, 450, 500, 550, 600, 650]}),
    "varispec-lctf": lambda tmp: Connection("pty-emulator://varispec"),
    "opencv-camera": lambda tmp: Connection(str(video_file(tmp)), {"fps": 25},
                                            exposure_settable=False),
    "raw-folder-camera": raw_folder_connection,
    "replay-camera": replay_connection,
    "sounddevice-audio": sounddevice_connection,
    "sim-spot-camera": lambda tmp: Connection("sim://contract", {"width": 64, "height": 48,
                                                                 "exposure_s": 0.05}),
    "sim-gonio-camera": lambda tmp: Connection("sim://contract", {"width": 64, "height": 48,
                                                                  "material": "spectralon"}),
}

MISSING_PORT = "/dev/ttyLTS-contract-missing"
UNREACHABLE: dict[str, Callable[[Path], tuple[str, dict[str, Any]]]] = {
    "sim-camera": lambda tmp: ("nosim://rig", {}),
    "sim-sheet-projector": lambda tmp: ("nosim://rig", {}),
    "sim-turntable": lambda tmp: ("nosim://rig", {}),
    "sim-filter": lambda tmp: ("nosim://rig", {}),
    "sim-light-selector": lambda tmp: ("nosim://rig", {}),
    "sim-audio": lambda tmp: ("nosim://rig", {}),
    "grbl-turntable": lambda tmp: (MISSING_PORT, {}),
    "fw102c-wheel": lambda tmp: (MISSING_PORT, {"filters_nm": [400, 450, 500, 550, 600, 650]}),
    "varispec-lctf": lambda tmp: (MISSING_PORT, {}),
    "opencv-camera": lambda tmp: (str(tmp / "no-camera.avi"), {}),
    "raw-folder-camera": lambda tmp: (str(tmp / "no-such-folder"), {}),
    "replay-camera": lambda tmp: (str(tmp / "no-such-session"), {}),
    "sounddevice-audio": lambda tmp: ("no-such-sound-card-LTS", {}),
    "sim-spot-camera": lambda tmp: ("nosim://rig", {}),
    "sim-gonio-camera": lambda tmp: ("nosim://rig", {}),
}


@pytest.fixture(autouse=True)
def fresh_scenes():
    reset_scenes()
    yield
    reset_scenes()


def loaded(name: str) -> PluginInfo:
    info = PLUGINS[name]
    if not info.ok:
        pytest.fail(f"plugin {name} ({info.target}) failed to import: {info.error}\n"
                    f"{info.traceback or ''}")
    return info


def protocol_members(protocol: type) -> set[str]:
    """Public members a protocol declares, its base protocols included."""
    names: set[str] = set()
    for base in protocol.__mro__:
        if base in (Protocol, Generic, object) or not getattr(base, "_is_protocol", False):
            continue
        names |= {n for n in (*vars(base), *getattr(base, "__annotations__", {}))
                  if not n.startswith("_")}
    return names


# -- checks every plugin passes -------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(PLUGINS))
def test_plugin_imports(name):
    loaded(name)


@pytest.mark.parametrize("name", sorted(PLUGINS))
def test_plugin_is_covered_by_this_contract(name):
    assert name in CONNECTIONS and name in UNREACHABLE, (
        f"add plugin {name!r} to CONNECTIONS and UNREACHABLE in {Path(__file__).name}")


@pytest.mark.parametrize("name", sorted(PLUGINS))
def test_plugin_declares_its_name_and_kind(name):
    info = loaded(name)
    assert info.cls.plugin_name == name
    assert info.cls.kind in KIND_PROTOCOLS and info.kind == info.cls.kind


@pytest.mark.parametrize("name", sorted(PLUGINS))
def test_instance_offers_every_member_of_its_protocol(name, tmp_path):
    info = loaded(name)
    url, settings = UNREACHABLE[name](tmp_path)
    device = info.create(url, **settings)
    # Looked up statically: on Python 3.11 isinstance() on a runtime protocol evaluates the
    # properties, which may rightly raise DeviceNotConnected before connect().
    missing = []
    for member in sorted(protocol_members(KIND_PROTOCOLS[info.kind])):
        try:
            inspect.getattr_static(device, member)
        except AttributeError:
            missing.append(member)
    assert missing == [], f"{name} lacks {missing} of the {info.kind} protocol"
    assert device.url == url and device.connected is False


class IOAttempted(AssertionError):
    pass


@pytest.mark.parametrize("name", sorted(PLUGINS))
def test_constructor_does_no_io(name, tmp_path, monkeypatch):
    import cv2
    import serial
    info = loaded(name)
    url, settings = UNREACHABLE[name](tmp_path)
    attempts: list[str] = []

    def refuse(what: str) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            attempts.append(what)
            raise IOAttempted(f"constructor of {name} called {what}")
        return call

    with monkeypatch.context() as patch:
        for owner, attribute in [(builtins, "open"), (os, "open"), (os, "scandir"),
                                 (os, "listdir"), (os, "openpty"), (socket.socket, "connect"),
                                 (serial, "serial_for_url"), (serial.Serial, "open"),
                                 (cv2, "VideoCapture"), (threading.Thread, "start"),
                                 (subprocess, "Popen")]:
            patch.setattr(owner, attribute, refuse(f"{getattr(owner, '__name__', owner)}."
                                                   f"{attribute}"))
        try:
            device = info.create(url, **settings)
        except IOAttempted:
            pass
    assert attempts == [], f"{name}(...) did I/O in its constructor: {attempts}"
    assert not device.connected


@pytest.mark.parametrize("name", sorted(PLUGINS))
def test_connecting_to_an_unreachable_url_raises_a_device_error_naming_it(name, tmp_path):
    info = loaded(name)
    url, settings = UNREACHABLE[name](tmp_path)
    device = info.create(url, **settings)
    try:
        with pytest.raises(DeviceError) as caught:
            device.connect()
        assert url in str(caught.value)
        assert not device.connected
    finally:
        device.close()


# -- behaviour, for the plugins that can connect here --------------------------------------
@pytest.mark.parametrize("name", sorted(PLUGINS))
def test_behavioural_contract_of_the_kind(name, tmp_path):
    info = loaded(name)
    connection = CONNECTIONS[name](tmp_path)
    device = info.create(connection.url, **connection.settings)
    if not connection.available:   # no such hardware on this machine: connect must say so
        with pytest.raises(DeviceNotConnected, match=connection.url):
            device.connect()
        return
    device.connect()
    try:
        assert device.connected
        assert isinstance(device, Device) and isinstance(device, KIND_PROTOCOLS[info.kind])
        assert isinstance(device.identify(), str) and device.identify()
        json.dumps(device.state())
        KIND_CONTRACTS[info.kind](device, connection)
        json.dumps(device.self_test())
    finally:
        device.close()
    assert not device.connected


def camera_contract(camera: Any, connection: Connection) -> None:
    connection.feed()
    first = camera.snap(timeout_s=WAIT_S)
    rows, cols = camera.sensor_shape
    assert isinstance(first, Frame) and isinstance(first.meta, FrameMetadata)
    assert first.image.shape[:2] == (rows, cols) and first.image.dtype in (np.uint16, np.uint8)
    connection.feed()
    second = camera.snap(timeout_s=WAIT_S)
    assert second.meta.frame_index == first.meta.frame_index + 1
    assert second.meta.timestamp_s >= first.meta.timestamp_s
    json.dumps(second.meta.to_json())

    if connection.exposure_settable:
        camera.set_exposure(0.02)
        assert camera.exposure_s == pytest.approx(0.02)
        connection.feed()
        assert camera.snap(timeout_s=WAIT_S).meta.exposure_s == pytest.approx(0.02)
    else:
        with pytest.raises(DeviceError):
            camera.set_exposure(0.02)

    roi = (1, 2, cols // 2, rows // 2)
    camera.set_roi(roi)
    assert camera.roi == roi
    connection.feed()
    cropped = camera.snap(timeout_s=WAIT_S)
    assert cropped.image.shape[:2] == (rows // 2, cols // 2) and cropped.meta.roi == roi
    camera.set_roi(None)
    assert camera.roi is None
    with pytest.raises(ValueError):
        camera.set_roi((0, 0, cols + 1, rows))

    frames: list[Frame] = []
    two = threading.Event()

    def on_frame(frame: Frame) -> None:
        frames.append(frame)
        if len(frames) >= 2:
            two.set()

    camera.start_stream(on_frame)
    try:
        assert camera.streaming
        for count in (1, 2):            # one at a time: a RAW folder's files are frames in order
            connection.feed()
            wait_until(lambda: len(frames) >= count, WAIT_S, what=f"streamed frame {count}")
        assert two.wait(WAIT_S), f"stream delivered {len(frames)} frames"
    finally:
        camera.stop_stream()
    assert not camera.streaming
    assert frames[0].image.shape[:2] == (rows, cols)


def sheet_projector_contract(projector: Any, connection: Connection) -> None:
    count = projector.sheet_count
    assert count >= 2
    projector.set_sheet(count / 2)
    assert projector.sheet == pytest.approx(count / 2)
    middle_angle = projector.galvo_angle_rad
    projector.set_sheet(0)
    assert projector.galvo_angle_rad != pytest.approx(middle_angle)
    projector.set_galvo_angle(middle_angle)
    assert projector.sheet == pytest.approx(count / 2)
    with pytest.raises(ValueError):
        projector.set_sheet(count + 5)
    projector.set_laser(True)
    assert projector.laser_on is True
    projector.set_laser(False)
    assert projector.laser_on is False


def turntable_contract(turntable: Any, connection: Connection) -> None:
    target = turntable.angle_rad + math.radians(10.0)
    status = turntable.move_to(target)
    status.wait(timeout=WAIT_S)
    assert status.done and status.success
    assert turntable.angle_rad == pytest.approx(target, abs=1e-3)

    far = target + 4 * math.pi
    status = turntable.move_to(far)
    wait_until(lambda: turntable.angle_rad > target + 1e-3, WAIT_S, what="the table turning")
    status.cancel()
    assert status.done and not status.success
    with pytest.raises(DeviceCancelled):
        status.wait(timeout=WAIT_S)
    stopped = turntable.angle_rad
    assert target - 1e-3 <= stopped < far - math.radians(1.0)

    turntable.home().wait(timeout=WAIT_S)
    assert turntable.angle_rad == pytest.approx(0.0, abs=1e-3)
    turntable.stop()


def tunable_filter_contract(tunable: Any, connection: Connection) -> None:
    low, high = tunable.wavelength_range_nm
    target = connection.wavelength_nm
    assert low <= target <= high
    status = tunable.set_wavelength(target)
    status.wait(timeout=WAIT_S)
    assert status.success
    assert tunable.wavelength_nm == pytest.approx(target)
    # a wavelength outside the range is the caller's error, refused before the device moves
    with pytest.raises(ValueError):
        tunable.set_wavelength(high + 50.0)
    with pytest.raises(ValueError):
        tunable.set_wavelength(low - 50.0)
    assert tunable.wavelength_nm == pytest.approx(target)


def light_selector_contract(selector: Any, connection: Connection) -> None:
    sources = selector.sources
    assert len(sources) >= 1 and all(isinstance(s, str) for s in sources)
    selector.select(sources[-1])
    assert selector.selected == sources[-1]
    selector.select(None)
    assert selector.selected is None
    with pytest.raises(ValueError):
        selector.select("no-such-light-source")


def audio_out_contract(audio: Any, connection: Connection) -> None:
    assert audio.samplerate > 0 and audio.channels >= 1
    calls, shapes, three = [], set(), threading.Event()

    def render(out: np.ndarray) -> None:
        shapes.add((out.shape, out.dtype))
        out.fill(0.0)
        calls.append(len(out))
        if len(calls) >= 3:
            three.set()

    audio.start(render, blocksize=128)
    try:
        assert audio.running
        assert three.wait(WAIT_S), f"render called {len(calls)} times"
    finally:
        audio.stop()
    assert not audio.running
    assert shapes == {((128, audio.channels), np.dtype(np.float32))}
    after_stop = len(calls)
    time.sleep(0.05)                    # time passes after stop: no render call may come
    assert len(calls) == after_stop
    assert isinstance(audio.underflows, int)


KIND_CONTRACTS: dict[str, Callable[[Any, Connection], None]] = {
    "camera": camera_contract,
    "sheet_projector": sheet_projector_contract,
    "turntable": turntable_contract,
    "tunable_filter": tunable_filter_contract,
    "light_selector": light_selector_contract,
    "audio_out": audio_out_contract,
}


def test_every_kind_has_a_behavioural_contract():
    assert set(KIND_CONTRACTS) == set(KIND_PROTOCOLS)


def test_a_plugin_asked_for_by_name_imports_only_its_own_module():
    """`get_plugin` imports the one plugin (connecting a virtual rig does not load the
    goniometer's optics or a serial driver); `discover` still lists every plugin, loaded."""
    script = ("import sys\n"
              "from devices.registry import discover, get_plugin\n"
              "assert get_plugin('sim-camera').ok\n"
              "before = {m for m in ('devices.sim.goniometer', 'devices.drivers.grbl') "
              "if m in sys.modules}\n"
              "plugins = discover()\n"
              "print(sorted(before), all(p.ok for p in plugins.values()), len(plugins))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120, cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["[]", "True", str(len(PLUGINS))]
