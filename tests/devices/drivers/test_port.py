"""The shared serial transport: framing, deadlines, typed errors, the pty-emulator:// scheme."""
from __future__ import annotations

import os
import threading
import time

import pytest

from devices.drivers.port import (Deadline, ReplyBuffer, SerialPort, decode_ascii, located,
                                  positive_setting)
from devices.errors import (DeviceDisconnected, DeviceNotConnected, DeviceProtocolError,
                            DeviceTimeout)
from devices.sim.emulators import FW102CFirmware, PtyEmulator
from tests.waiting import is_inside, wait_until


@pytest.fixture
def loop_port():
    port = SerialPort("loop://", timeout_s=0.2)
    port.open()
    yield port
    port.close()


def test_reply_buffer_splits_across_chunks():
    buffer = ReplyBuffer()
    buffer.feed(b"ok\r")
    assert buffer.pop_until(b"\r\n") is None
    buffer.feed(b"\nerr")
    assert buffer.pop_until(b"\r\n") == b"ok"
    assert buffer.pop_exactly(4) is None and buffer.pop_exactly(3) == b"err"
    assert len(buffer) == 0


def test_read_until_and_exactly_over_a_loop(loop_port):
    loop_port.write(b"pos?\r2\r>!>", command="pos?")
    assert loop_port.read_until(b">", command="pos?") == b"pos?\r2\r"
    assert loop_port.read_exactly(2, command="!") == b"!>"


def test_timeout_names_port_command_and_partial_reply(loop_port):
    loop_port.write(b"half a rep", command="W?")
    started = time.monotonic()
    with pytest.raises(DeviceTimeout) as caught:
        loop_port.read_until(b"\r", command="W?", deadline=Deadline.after(0.1))
    assert 0.1 <= time.monotonic() - started < 0.3
    error = caught.value
    assert (error.port, error.command, error.reply) == ("loop://", "W?", b"half a rep")
    assert "no reply within 0.1 s" in str(error)


def test_stale_input_is_discarded_before_the_next_command(loop_port):
    loop_port.write(b"late", command="x")
    with pytest.raises(DeviceTimeout):
        loop_port.read_until(b"\r", command="x", deadline=Deadline.after(0.05))
    loop_port.discard_stale_input()
    loop_port.write(b"fresh\r", command="y")
    assert loop_port.read_until(b"\r", command="y") == b"fresh"


def test_missing_device_is_disconnected_not_a_crash(tmp_path):
    port = SerialPort(str(tmp_path / "ttyUSB9"))
    with pytest.raises(DeviceDisconnected) as caught:
        port.open()
    assert caught.value.port == str(tmp_path / "ttyUSB9")
    with pytest.raises(ValueError, match="nosuch://x"):
        SerialPort("nosuch://x").open()


def test_pulled_cable_is_disconnected_on_read_and_write():
    with PtyEmulator(FW102CFirmware()) as emulator:
        path = emulator.port_path
        port = SerialPort(path, timeout_s=0.5)
        port.open()
        try:
            emulator.disconnect()
            with pytest.raises(DeviceDisconnected) as caught:
                port.read_until(b">", command="pos?")
            assert caught.value.port == path and caught.value.command == "pos?"
            with pytest.raises(DeviceDisconnected, match="lost earlier"):
                port.write(b"pos?\r", command="pos?")
        finally:
            port.close()


def test_close_wakes_a_waiting_reader(loop_port):
    errors = []

    def wait_for_reply():
        try:
            loop_port.read_until(b"\r", command="W?", deadline=Deadline.after(5.0))
        except DeviceNotConnected as exc:
            errors.append(exc)

    reader = threading.Thread(target=wait_for_reply)
    reader.start()
    wait_until(lambda: is_inside(reader, "_await"), what="the reader waiting for its reply")
    started = time.monotonic()
    loop_port.close()
    reader.join(1.0)
    assert not reader.is_alive() and time.monotonic() - started < 0.5
    assert errors and errors[0].command == "W?"


def test_pty_emulator_url_starts_and_stops_an_emulator():
    port = SerialPort("pty-emulator://fw102c", baudrate=115200, timeout_s=0.5)
    port.open()
    try:
        assert port.device_path.startswith("/dev/pts/")
        assert os.path.exists(port.device_path)
        port.write(b"*idn?\r", command="*idn?")
        assert port.read_until(b">", command="*idn?") == \
            b"*idn?\rTHORLABS FW102C/FW212C Filter Wheel version 1.07\r"
    finally:
        port.close()
    assert port.emulator is None
    assert not [t for t in threading.enumerate() if t.name.startswith("pty-emulator")]
    with pytest.raises(ValueError, match="unknown emulator 'nosuch'; expected one of fw102c, "
                                         "grbl, varispec"):
        SerialPort("pty-emulator://nosuch").open()


def test_socket_url_errors_become_disconnected():
    with pytest.raises(DeviceDisconnected, match="cannot open the serial port") as caught:
        SerialPort("socket://127.0.0.1:9", timeout_s=0.2).open()   # nothing listens there
    assert caught.value.port == "socket://127.0.0.1:9"


def test_helpers():
    with pytest.raises(DeviceProtocolError) as caught:
        decode_ascii(b"ok\xef", what="reply", command="G90")
    assert caught.value.reply == b"ok\xef" and caught.value.command == "G90"
    assert decode_ascii(b"pos?\r1\r", what="reply") == "pos?\r1\r"
    error = located(DeviceTimeout("late", command="pos?"), "/dev/ttyUSB0")
    assert (error.port, error.command, type(error)) == ("/dev/ttyUSB0", "pos?", DeviceTimeout)
    with pytest.raises(ValueError, match="timeout_s must be > 0"):
        positive_setting("timeout_s", -1)
