"""The emulated VariSpec LCTF, driven with an explicit clock."""
from __future__ import annotations

import pytest

from devices.sim.emulators.varispec import VariSpecFirmware


@pytest.fixture
def lctf() -> VariSpecFirmware:
    firmware = VariSpecFirmware(settle_time_s=0.05, init_time_s=0.2)
    firmware.power_on(0.0)
    return firmware


def test_version_and_initialisation(lctf):
    assert lctf.exchange(b"V?\r", 0.0) == b"V?\rV 1.33 400 720 51034\r"
    assert lctf.exchange(b"W?\r", 0.0) == b"W?\rW*\r"                 # not initialised
    assert lctf.exchange(b"I1\r", 0.0) == b"I1\r"
    assert lctf.exchange(b"!", 0.1) == b"!<"
    assert lctf.exchange(b"!", 0.25) == b"!>"
    assert lctf.exchange(b"W?\r", 0.25) == b"W?\rW 560.000\r"


def test_tune_settles_then_reads_back(lctf):
    lctf.exchange(b"I1\r", 0.0)
    assert lctf.exchange(b"W 612.345\r", 1.0) == b"W 612.345\r"
    assert lctf.exchange(b"!", 1.04) == b"!<"
    assert lctf.exchange(b"!", 1.06) == b"!>"
    assert lctf.exchange(b"W?\r", 1.06) == b"W?\rW 612.345\r"


@pytest.mark.parametrize("tune", [b"W 300.000\r", b"W 721\r", b"W abc\r"])
def test_refused_tune_answers_w_star(lctf, tune):
    lctf.exchange(b"I1\rW 500\r", 0.0)
    assert lctf.exchange(tune, 1.0) == tune                            # only the echo
    assert lctf.exchange(b"W?\r", 1.0) == b"W?\rW*\r"


def test_echo_is_byte_by_byte(lctf):
    assert lctf.exchange(b"V", 0.0) == b"V"
    assert lctf.exchange(b"?\r", 0.0) == b"?\rV 1.33 400 720 51034\r"
    assert lctf.commands() == [b"V?\r"]
