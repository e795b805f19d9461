"""The emulated GRBL 1.1h, driven with an explicit clock (no pty, no sleeping)."""
from __future__ import annotations

import pytest

from devices.sim.emulators.grbl import BANNER, UNLOCK_HINT, GrblFirmware


@pytest.fixture
def grbl() -> GrblFirmware:
    firmware = GrblFirmware(homing_time_s=0.5, max_rate=600.0)   # 10 units/s
    assert firmware.power_on(0.0) == BANNER + UNLOCK_HINT
    firmware.exchange(b"$X\n", 0.0)
    return firmware


def test_power_up_alarm_locks_gcode_until_unlocked():
    firmware = GrblFirmware()
    assert firmware.power_on(0.0) == b"\r\nGrbl 1.1h ['$' for help]\r\n" \
                                     b"[MSG:'$H'|'$X' to unlock]\r\n"
    assert firmware.exchange(b"G1 X10 F100\n", 0.0) == b"error:9\r\n"
    assert firmware.exchange(b"$X\n", 0.0) == b"[MSG:Caution: Unlocked]\r\nok\r\n"
    assert firmware.exchange(b"G90\n", 0.0) == b"ok\r\n"
    assert GrblFirmware(homing_enabled=False).power_on(0.0) == BANNER


def test_crlf_line_ends_give_two_oks(grbl):
    assert grbl.exchange(b"G90\r\n", 0.0) == b"ok\r\nok\r\n"
    assert grbl.commands()[-2:] == [b"G90\r", b"\n"]


def test_motion_ramps_in_real_time(grbl):
    assert grbl.exchange(b"G1 X10 F300\n", 1.0) == b"ok\r\n"     # 5 units/s
    assert grbl.exchange(b"?", 2.0).startswith(b"<Run|MPos:5.000,0.000,0.000|FS:300,0")
    assert grbl.exchange(b"?", 3.5).startswith(b"<Idle|MPos:10.000,0.000,0.000|FS:0,0")


def test_g0_uses_the_max_rate_and_relative_mode(grbl):
    grbl.exchange(b"G91\nG0 X-20\n", 0.0)
    assert grbl.exchange(b"?", 1.0).startswith(b"<Run|MPos:-10.000,")
    assert grbl.exchange(b"?", 2.0).startswith(b"<Idle|MPos:-20.000,")


def test_feed_hold_and_resume(grbl):
    grbl.exchange(b"G1 X10 F600\n", 0.0)
    grbl.exchange(b"!", 0.5)
    assert grbl.exchange(b"?", 5.0).startswith(b"<Hold:0|MPos:5.000,")
    grbl.exchange(b"~", 5.0)
    assert grbl.exchange(b"?", 5.25).startswith(b"<Run|MPos:7.500,")
    assert grbl.exchange(b"?", 6.0).startswith(b"<Idle|MPos:10.000,")


def test_reset_in_motion_alarms_but_reset_in_hold_does_not(grbl):
    grbl.exchange(b"G1 X10 F600\n", 0.0)
    assert grbl.exchange(b"\x18", 0.5) == b"ALARM:3\r\n" + BANNER + UNLOCK_HINT
    assert grbl.state == "Alarm" and grbl.position[0] == pytest.approx(5.0)
    grbl.exchange(b"$X\nG1 X10 F600\n", 1.0)
    grbl.exchange(b"!", 1.2)
    assert grbl.exchange(b"\x18", 1.3) == BANNER
    assert grbl.state == "Idle" and grbl.position[0] == pytest.approx(7.0)
    assert grbl.exchange(b"G1 X0\n", 1.3) == b"error:22\r\n"        # reset forgot the feed


def test_homing_takes_time_holds_lines_and_ends_at_zero(grbl):
    grbl.exchange(b"G0 X3\n", 0.0)
    assert grbl.exchange(b"$H\nG90\n", 1.0) == b""
    assert grbl.exchange(b"?", 1.2).startswith(b"<Home|")
    assert grbl.exchange(b"", 1.6) == b"ok\r\nok\r\n"                 # $H, then the held G90
    assert grbl.position == (0.0, 0.0, 0.0) and grbl.state == "Idle"
    assert GrblFirmware(homing_enabled=False).exchange(b"$H\n", 0.0) == b"error:5\r\n"


def test_reset_during_homing_is_alarm_6(grbl):
    grbl.exchange(b"$H\n", 0.0)
    assert grbl.exchange(b"\x18", 0.1).startswith(b"ALARM:6\r\n")


@pytest.mark.parametrize("line, reply", [
    (b"M3 S100\n", b"error:20\r\n"),
    (b"G0 G1 X1\n", b"error:21\r\n"),
    (b"G1 X1\n", b"error:22\r\n"),
    (b"X1 X2\n", b"error:25\r\n"),
    (b"1X\n", b"error:1\r\n"),
    (b"G1 X\n", b"error:2\r\n"),
    (b"F-5\n", b"error:4\r\n"),
    (b"$Q\n", b"error:3\r\n"),
    (b"G0 X1" + b" " * 80 + b"\n", b"error:11\r\n"),
    (b"(comment) G0 X0 ; tail\n", b"ok\r\n"),
    (b"$110=900\n", b"ok\r\n"),
])
def test_parser_errors(grbl, line, reply):
    assert grbl.exchange(line, 0.0) == reply


def test_system_commands(grbl):
    settings = grbl.exchange(b"$$\n", 0.0)
    assert settings.startswith(b"$0=10\r\n") and b"$110=600.000\r\n" in settings
    assert settings.endswith(b"$132=200.000\r\nok\r\n")
    assert grbl.exchange(b"$I\n", 0.0) == b"[VER:1.1h.20190830:]\r\n[OPT:V,15,128]\r\nok\r\n"
    assert grbl.exchange(b"$G\n", 0.0) == b"[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]\r\nok\r\n"
    grbl.exchange(b"G1 X10 F600\n", 0.0)
    assert grbl.exchange(b"$$\n", 0.1) == b"error:8\r\n"


def test_status_reports_carry_wco_and_overrides_now_and_then(grbl):
    reports = [grbl.exchange(b"?", 0.0) for _ in range(10)]
    assert sum(b"|WCO:" in r for r in reports) == 1 and sum(b"|Ov:" in r for r in reports) == 1


def test_hard_limit_alarm_is_sent_with_the_next_exchange(grbl):
    grbl.exchange(b"G1 X10 F600\n", 0.0)
    grbl.trigger_alarm(1)
    assert grbl.exchange(b"", 0.2) == b"ALARM:1\r\n"
    assert grbl.exchange(b"?", 0.3).startswith(b"<Alarm|")
