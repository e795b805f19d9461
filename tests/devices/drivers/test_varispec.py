"""VariSpec LCTF driver against the emulated filter over a real pseudo-terminal."""
from __future__ import annotations

import math
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.drivers.varispec import (VariSpecFilter, VariSpecVersion, parse_varispec_ready,
                                      parse_varispec_version, parse_varispec_wavelength)
from devices.errors import DeviceProtocolError, DeviceTimeout
from devices.protocols import TunableFilter
from devices.sim.emulators import VariSpecFirmware

SETTLE_S = 0.08


@pytest.fixture
def lctf_emulator(serve):
    return serve(VariSpecFirmware(settle_time_s=SETTLE_S, init_time_s=0.05))


@pytest.fixture
def lctf(lctf_emulator, connected):
    return connected(VariSpecFilter(lctf_emulator.port_path, timeout_s=0.3,
                                    settle_timeout_s=0.5), lctf_emulator)


def without_busy_polls(commands: list[bytes]) -> list[bytes]:
    return [c for c in commands if c != b"!"]


def test_connect_reads_range_and_initialises(lctf_emulator, closing):
    lctf = closing(VariSpecFilter(lctf_emulator.port_path, timeout_s=0.3))
    lctf.connect()
    commands = lctf_emulator.firmware.commands()
    assert without_busy_polls(commands) == [b"V?\r", b"I1\r", b"W?\r"]
    assert commands[2] == b"!" and commands[-2] == b"!"     # waited for ready after I1
    assert lctf_emulator.firmware.replies().startswith(b"V?\rV 1.33 400 720 51034\rI1\r!")
    assert lctf.identify() == "VariSpec LCTF s/n 51034, firmware 1.33, 400–720 nm"
    assert lctf.wavelength_range_nm == (400.0, 720.0)
    assert lctf.wavelength_nm == 560.0
    assert isinstance(lctf, TunableFilter)


def test_tune_finishes_when_ready(lctf, lctf_emulator):
    started = time.monotonic()
    status = lctf.set_wavelength(612.5)
    assert not status.done
    status.wait(1.0)
    assert time.monotonic() - started >= SETTLE_S
    assert status.success and lctf.wavelength_nm == 612.5
    commands = lctf_emulator.firmware.commands()
    assert without_busy_polls(commands) == [b"W 612.500\r", b"W?\r"]
    assert commands.count(b"!") >= 2                # at least one busy answer, then ready
    replies = lctf_emulator.firmware.replies()
    assert replies.startswith(b"W 612.500\r!<") and replies.endswith(b"!>W?\rW 612.500\r")
    assert lctf.state() == {"connected": True, "wavelength_nm": 612.5, "ready": True,
                            "range_nm": [400.0, 720.0]}


def test_out_of_range_is_refused_before_sending(lctf, lctf_emulator):
    with pytest.raises(ValueError, match="400–720 nm"):
        lctf.set_wavelength(750.0)
    with pytest.raises(ValueError):
        lctf.set_wavelength(math.nan)
    assert lctf_emulator.firmware.commands() == []


def test_filter_answering_w_star_is_a_protocol_error(serve, closing):
    emulator = serve(VariSpecFirmware(accepted_range_nm=(420.0, 700.0), init_time_s=0.01))
    lctf = closing(VariSpecFilter(emulator.port_path, timeout_s=0.3))
    lctf.connect()
    status = lctf.set_wavelength(410.0)
    with pytest.raises(DeviceProtocolError, match="refused the wavelength") as caught:
        status.wait(1.0)
    assert caught.value.port == lctf.url and caught.value.command == "W 410.000"
    assert caught.value.reply == "W*"
    assert math.isnan(lctf.wavelength_nm)
    lctf.set_wavelength(500.0).wait(1.0)
    assert lctf.wavelength_nm == 500.0


def test_mute_gives_timeout(lctf, lctf_emulator):
    lctf_emulator.mute = True
    status = lctf.set_wavelength(500.0)
    with pytest.raises(DeviceTimeout) as caught:
        status.wait(1.0)
    assert caught.value.port == lctf.url and caught.value.command == "W 500.000"
    lctf_emulator.mute = False
    lctf.set_wavelength(500.0).wait(1.0)


def test_garbled_echo_is_a_protocol_error(lctf, lctf_emulator):
    lctf_emulator.garble = True
    with pytest.raises(DeviceProtocolError, match="echoed something else") as caught:
        lctf.state()
    assert caught.value.port == lctf.url and caught.value.command == "W?"
    assert caught.value.reply == bytes(b | 0x80 for b in b"W?")
    lctf_emulator.garble = False
    assert lctf.state()["ready"]


def test_disconnect_while_settling_then_reconnect(serve, connected, pull_cable):
    emulator = serve(VariSpecFirmware(settle_time_s=0.5, init_time_s=0.01))
    lctf = connected(VariSpecFilter(emulator.port_path, timeout_s=0.3), emulator)
    error = pull_cable(emulator, lctf.set_wavelength(450.0), sent=b"W 450.000\r", polled=b"!")
    assert error.port == lctf.url and error.command == "!"
    emulator.start()
    lctf.close()
    lctf.connect()
    assert "51034" in lctf.identify()


def test_settle_timeout(serve, closing):
    emulator = serve(VariSpecFirmware(settle_time_s=1.0, init_time_s=0.01))
    lctf = closing(VariSpecFilter(emulator.port_path, timeout_s=0.3, settle_timeout_s=0.1))
    lctf.connect()
    with pytest.raises(DeviceTimeout, match="still busy 0.1 s") as caught:
        lctf.set_wavelength(450.0).wait(1.0)
    assert caught.value.command == "W 450.000"


def test_self_test_tunes_away_and_back(lctf, lctf_emulator):
    result = lctf.self_test()
    assert result["test_wavelengths_nm"] == [570.0, 560.0]
    assert [c for c in lctf_emulator.firmware.commands() if c.startswith(b"W ")] == \
        [b"W 570.000\r", b"W 560.000\r"]
    assert lctf.wavelength_nm == 560.0


# -- parsers --------------------------------------------------------------------------

def test_parser_examples():
    assert parse_varispec_version(b"V 1.33 400 720 51034") == \
        VariSpecVersion("1.33", 400.0, 720.0, "51034")
    assert parse_varispec_wavelength(b"W 550.000") == 550.0
    assert parse_varispec_wavelength(b"W*") is None
    assert parse_varispec_ready(b"!>") and not parse_varispec_ready(b"!<")
    with pytest.raises(DeviceProtocolError):
        parse_varispec_version(b"V 1.33 720 400 51034")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=40))
def test_parsers_on_random_bytes_return_or_raise_protocol_error(data):
    for parse in (parse_varispec_version, parse_varispec_wavelength, parse_varispec_ready):
        try:
            parse(data)
        except DeviceProtocolError:
            pass


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 10**7).map(lambda n: n / 1000))
def test_wavelength_round_trip(wavelength_nm):
    assert parse_varispec_wavelength(f"W {wavelength_nm:.3f}\r".encode()) == \
        pytest.approx(wavelength_nm, abs=5e-4)
