"""The emulated FW102C filter wheel, driven with an explicit clock."""
from __future__ import annotations

import pytest

from devices.sim.emulators.fw102c import FW102CFirmware


@pytest.fixture
def wheel() -> FW102CFirmware:
    firmware = FW102CFirmware(step_time_s=0.1)
    firmware.power_on(0.0)
    return firmware


# The wheel echoes each command, then answers (a value line, an error line or nothing), then
# prompts with ">".
ANSWERS = {b"*idn?\r": b"THORLABS FW102C/FW212C Filter Wheel version 1.07\r",
           b"pos?\r": b"1\r", b"pcount?\r": b"6\r", b"pos=1\r": b""}
ERRORS = {b"pos=7\r": b"CMD_ARG_INVALID", b"pos=x\r": b"CMD_ARG_INVALID",
          b"home=1\r": b"CMD_NOT_DEFINED", b"pos?\n\r": b"CMD_NOT_DEFINED"}


@pytest.mark.parametrize("command, answer", ANSWERS.items())
def test_replies_echo_value_prompt(wheel, command, answer):
    assert wheel.exchange(command, 0.0) == command + answer + b">"


@pytest.mark.parametrize("command, error", ERRORS.items())
def test_a_bad_command_is_echoed_with_its_error(wheel, command, error):
    assert wheel.exchange(command, 0.0) == command + b"Command error " + error + b"\r>"


def test_move_prompt_comes_on_arrival_and_input_waits(wheel):
    assert wheel.exchange(b"pos=4\r", 0.0) == b"pos=4\r"          # 3 steps: 0.3 s
    assert wheel.exchange(b"pos?\r", 0.1) == b""
    assert wheel.exchange(b"", 0.29) == b""
    assert wheel.exchange(b"", 0.31) == b">pos?\r4\r>"


def test_shorter_way_round_and_slow_mode(wheel):
    wheel.exchange(b"speed=0\r", 0.0)
    wheel.exchange(b"pos=6\r", 0.0)                                  # one step back, 0.2 s slow
    assert wheel.exchange(b"", 0.19) == b""
    assert wheel.exchange(b"", 0.21) == b">"


def test_chunked_commands(wheel):
    out = b"".join(wheel.exchange(bytes([byte]), 0.0) for byte in b"pcount=12\rpcount?\r")
    assert out == b"pcount=12\r>pcount?\r12\r>"
    assert wheel.commands() == [b"pcount=12\r", b"pcount?\r"]
