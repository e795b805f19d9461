"""The pseudo-terminal runner: a real tty, fault injection, replugging, `python -m`."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import serial

from devices.sim.emulators import (DEVICE, HOST, FW102CFirmware, GrblFirmware, PtyEmulator,
                                   create_firmware, garble)

REPO_ROOT = Path(__file__).resolve().parents[4]


def open_slave(path: str) -> serial.Serial:
    return serial.Serial(path, 115200, timeout=0.5)


def test_serves_a_real_tty_and_records_the_transcript():
    with PtyEmulator(FW102CFirmware()) as emulator:
        fd = os.open(emulator.slave_path, os.O_RDWR | os.O_NOCTTY)
        try:
            assert os.isatty(fd)
        finally:
            os.close(fd)
        with open_slave(emulator.slave_path) as port:
            port.write(b"pos?\r")
            assert port.read_until(b">") == b"pos?\r1\r>"
        assert emulator.firmware.transcript() == [(HOST, b"pos?\r"), (DEVICE, b"pos?\r1\r>")]
    assert not emulator.running


def test_mute_and_garble():
    with PtyEmulator(FW102CFirmware()) as emulator, open_slave(emulator.slave_path) as port:
        emulator.mute = True
        port.write(b"pos?\r")
        port.timeout = 0.1
        assert port.read(100) == b""
        emulator.mute, emulator.garble = False, True
        port.write(b"pos?\r")
        port.timeout = 0.5
        assert port.read_until(b">") == garble(b"pos?\r1\r>", b"\r>")
        assert garble(b"pos?\r1\r>", b"\r>") == b"\xf0\xef\xf3\xbf\r\xb1\r>"


def test_disconnect_hangs_up_the_slave_and_start_replugs(tmp_path):
    link = tmp_path / "ttyGRBL"
    emulator = PtyEmulator(GrblFirmware(), link_path=link).start()
    try:
        first = emulator.slave_path
        assert os.readlink(link) == first
        with open_slave(str(link)) as port:
            emulator.disconnect()
            with pytest.raises(serial.SerialException):
                port.read(1)
        assert not os.path.lexists(link)           # unplugged: the device node is gone
        emulator.start()
        assert os.readlink(link) == emulator.slave_path
        with open_slave(str(link)) as port:
            port.write(b"$I\n")
            assert port.read_until(b"ok\r\n").endswith(b"[OPT:V,15,128]\r\nok\r\n")
    finally:
        emulator.stop()
    assert not os.path.lexists(link)


def test_unknown_emulator_is_named():
    with pytest.raises(ValueError, match="expected one of fw102c, grbl, varispec"):
        create_firmware("fw103")


@pytest.mark.parametrize("inherited", [signal.SIG_DFL, signal.SIG_IGN], ids=["default", "ignored"])
def test_python_m_serves_until_ctrl_c(inherited):
    # "ignored": started as a shell's background job is (SIGINT ignored from the start)
    child = subprocess.Popen([sys.executable, "-m", "devices.sim.emulators", "grbl"],
                             cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, inherited))
    try:
        path = child.stdout.readline().strip()
        assert path.startswith("/dev/pts/")
        with open_slave(path) as port:
            port.write(b"\x18")
            assert port.read_until(b"help]\r\n").endswith(b"Grbl 1.1h ['$' for help]\r\n")
        child.send_signal(signal.SIGINT)
        assert child.wait(timeout=10) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stdout.close()
