"""FW102C filter wheel driver against the emulated wheel over a real pseudo-terminal."""
from __future__ import annotations

import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.drivers.fw102c import FW102CWheel, parse_fw102c_reply
from devices.drivers.port import ReplyBuffer
from devices.errors import DeviceCancelled, DeviceProtocolError, DeviceTimeout
from devices.protocols import TunableFilter
from devices.sim.emulators import FW102CFirmware

FILTERS = [400, 450, 500, 550, 600, 650]
STEP_S = 0.06


@pytest.fixture
def wheel_emulator(serve):
    return serve(FW102CFirmware(step_time_s=STEP_S))


@pytest.fixture
def wheel(wheel_emulator, connected):
    return connected(FW102CWheel(wheel_emulator.port_path, filters_nm=FILTERS, timeout_s=0.3,
                                 move_timeout_s=1.0), wheel_emulator)


def test_connect_identifies_and_reads_the_wheel(wheel_emulator, closing):
    wheel = closing(FW102CWheel(wheel_emulator.port_path, filters_nm=FILTERS, timeout_s=0.3))
    wheel.connect()
    assert wheel_emulator.firmware.commands() == [b"*idn?\r", b"pcount?\r", b"pos?\r"]
    assert wheel_emulator.firmware.replies() == (
        b"*idn?\rTHORLABS FW102C/FW212C Filter Wheel version 1.07\r>pcount?\r6\r>pos?\r1\r>")
    assert wheel.identify() == "THORLABS FW102C/FW212C Filter Wheel version 1.07 (6 positions)"
    assert (wheel.position, wheel.wavelength_nm, wheel.wavelength_range_nm) == (1, 400.0,
                                                                                (400.0, 650.0))
    assert isinstance(wheel, TunableFilter)


def test_set_position_answers_on_arrival(wheel, wheel_emulator):
    start = time.monotonic()
    status = wheel.set_position(4)                 # 3 steps of 60 ms
    assert not status.done
    status.wait(1.0)
    assert time.monotonic() - start >= 3 * STEP_S  # the wheel moved all the way first
    assert status.success and wheel.position == 4
    assert wheel_emulator.firmware.commands() == [b"pos=4\r"]
    assert wheel_emulator.firmware.transcript() == [("host", b"pos=4\r"),
                                                    ("device", b"pos=4\r"), ("device", b">")]
    assert wheel.state()["position"] == 4


def test_set_wavelength_picks_the_filter_within_tolerance(wheel, wheel_emulator):
    wheel.set_wavelength(550.8).wait(1.0)
    assert (wheel.position, wheel.wavelength_nm) == (4, 550.0)
    with pytest.raises(ValueError, match=r"no filter within ±1 nm of 525 nm; the wheel holds "
                                         r"400, 450, 500, 550, 600, 650 nm"):
        wheel.set_wavelength(525.0)
    assert wheel_emulator.firmware.commands() == [b"pos=4\r"]


def test_cancel_stops_waiting_but_the_wheel_arrives(wheel):
    status = wheel.set_position(4)
    status.cancel()
    with pytest.raises(DeviceCancelled):
        status.wait(0)
    assert wheel.state()["position"] == 4          # waits for the wheel, which got there


def test_rejected_commands_name_the_error(wheel):
    with pytest.raises(DeviceProtocolError, match="CMD_ARG_INVALID") as caught:
        wheel.send_command("pos=9")
    assert caught.value.port == wheel.url and caught.value.command == "pos=9"
    assert caught.value.reply == b"pos=9\rCommand error CMD_ARG_INVALID\r"
    with pytest.raises(DeviceProtocolError, match="CMD_NOT_DEFINED"):
        wheel.send_command("home?")
    with pytest.raises(ValueError):
        wheel.set_position(7)


def test_filters_must_match_the_wheel(wheel_emulator):
    with pytest.raises(ValueError, match="lists 5 filters, but the wheel has 6 positions"):
        FW102CWheel(wheel_emulator.port_path, filters_nm=FILTERS[:5], timeout_s=0.3).connect()
    with pytest.raises(ValueError, match="set filters_nm"):
        FW102CWheel(wheel_emulator.port_path).connect()
    with pytest.raises(ValueError, match="filters_nm"):
        FW102CWheel(wheel_emulator.port_path, filters_nm="400,450")


def test_mute_gives_timeout(wheel, wheel_emulator):
    wheel_emulator.mute = True
    with pytest.raises(DeviceTimeout) as caught:
        wheel.state()
    assert caught.value.port == wheel.url and caught.value.command == "pos?"
    wheel_emulator.mute = False
    assert wheel.state()["position"] == 1


def test_garbled_reply_is_a_protocol_error(wheel, wheel_emulator):
    wheel_emulator.garble = True
    with pytest.raises(DeviceProtocolError) as caught:
        wheel.state()
    assert caught.value.port == wheel.url and caught.value.command == "pos?"
    assert caught.value.reply == bytes(b | 0x80 for b in b"pos?") + b"\r\xb1\r"
    wheel_emulator.garble = False
    assert wheel.state()["position"] == 1


def test_disconnect_mid_move_then_reconnect(wheel, wheel_emulator, pull_cable):
    error = pull_cable(wheel_emulator, wheel.set_position(4), sent=b"pos=4\r")
    assert error.port == wheel.url and error.command == "pos=4"
    wheel_emulator.start()
    wheel.close()
    wheel.connect()
    assert wheel.state()["position"] == 4


def test_self_test_turns_to_the_next_filter_and_back(wheel, wheel_emulator):
    result = wheel.self_test()
    assert result["test_wavelengths_nm"] == [450.0, 400.0]
    assert [c for c in wheel_emulator.firmware.commands() if c.startswith(b"pos=")] == \
        [b"pos=2\r", b"pos=1\r"]


# -- reply splitter and parser --------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["pos?", "pos=3", "*idn?", "pcount?"]), st.binary(max_size=60))
def test_parser_on_random_bytes_returns_or_raises_protocol_error(command, data):
    try:
        value = parse_fw102c_reply(command, data)
    except DeviceProtocolError:
        return
    assert value is None or isinstance(value, str)


_replies = st.one_of(
    st.tuples(st.just("pos?"), st.integers(1, 12).map(str)),
    st.tuples(st.just("*idn?"), st.just("THORLABS FW102C/FW212C Filter Wheel version 1.07")),
    st.tuples(st.integers(1, 12).map(lambda n: f"pos={n}"), st.none()),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(_replies, min_size=1, max_size=6), st.lists(st.integers(0, 10**6), max_size=30))
def test_chunked_replies_split_and_parse_exactly(replies, cuts):
    stream = b"".join(f"{cmd}\r{value}\r>".encode() if value is not None else f"{cmd}\r>".encode()
                      for cmd, value in replies)
    points = sorted({c % (len(stream) + 1) for c in cuts} | {0, len(stream)})
    buffer, pending, parsed = ReplyBuffer(), iter(replies), []
    for a, b in zip(points, points[1:]):
        buffer.feed(stream[a:b])
        while (raw := buffer.pop_until(b">")) is not None:
            command, _ = next(pending)
            parsed.append((command, parse_fw102c_reply(command, raw)))
    assert parsed == replies
