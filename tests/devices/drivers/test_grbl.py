"""GRBL turntable driver against the emulated GRBL 1.1h over a real pseudo-terminal."""
from __future__ import annotations

import math
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.drivers.grbl import (GRBL_STATES, GrblTurntable, parse_grbl_line,
                                  parse_grbl_status)
from devices.drivers.port import ReplyBuffer
from devices.errors import (DeviceCancelled, DeviceDisconnected, DeviceError,
                            DeviceNotConnected, DeviceProtocolError, DeviceTimeout)
from devices.protocols import Turntable
from devices.sim.emulators import GrblFirmware
from tests.waiting import wait_until

FAST = dict(timeout_s=0.3, speed_deg_per_s=300.0, poll_interval_s=0.01, move_margin_s=0.5,
            startup_timeout_s=0.5)


@pytest.fixture
def grbl(serve):
    return serve(GrblFirmware(homing_time_s=0.1, max_rate=36000.0))  # 600 °/s


@pytest.fixture
def table(grbl, connected):
    return connected(GrblTurntable(grbl.port_path, **FAST), grbl)


def polls_removed(commands: list[bytes]) -> list[bytes]:
    return [c for c in commands if c != b"?"]


def test_connect_resets_unlocks_and_identifies(grbl, closing):
    table = closing(GrblTurntable(grbl.port_path, **FAST))
    table.connect()
    assert grbl.firmware.commands() == [b"\x18", b"?", b"$X\n", b"$I\n", b"G90\n"]
    assert isinstance(table, Turntable)
    assert "GRBL 1.1h.20190830" in table.identify()
    assert table.state() == {"connected": True, "machine_state": "Idle", "angle_rad": 0.0,
                             "moving": False, "homed": False}


def test_lines_end_in_newline_only(table, grbl):
    table.move_to(math.radians(5)).wait(1.0)
    table.send_line("$$")
    lines = [c for c in grbl.firmware.commands() if len(c) > 1]
    assert lines and all(c.endswith(b"\n") and b"\r" not in c for c in lines)


def test_home_on_connect_homes_instead_of_unlocking(grbl, closing):
    grbl.firmware.position = (42.0, 0.0, 0.0)
    table = closing(GrblTurntable(grbl.port_path, home_on_connect=True, **FAST))
    table.connect()
    assert polls_removed(grbl.firmware.commands()) == [b"\x18", b"$H\n", b"$I\n", b"G90\n"]
    assert table.homed and table.angle_rad == 0.0


def test_move_ramps_and_finishes_at_target(table, grbl):
    status = table.move_to(math.radians(60.0))    # 0.2 s at 300 °/s
    assert not status.done
    angles = []
    while not status.done:
        angles.append(math.degrees(table.angle_rad))
        time.sleep(0.01)                         # sample the angle along the move
    status.wait(0)
    assert status.success
    assert polls_removed(grbl.firmware.commands()) == [b"G1 X60.000 F18000.0\n"]
    assert any(0.0 < a < 60.0 for a in angles), angles
    assert angles == sorted(angles)
    assert math.degrees(table.angle_rad) == pytest.approx(60.0, abs=1e-3)
    assert grbl.firmware.state == "Idle"


def test_units_per_degree_scales_the_axis(grbl, closing):
    table = closing(GrblTurntable(grbl.port_path, units_per_degree=2.5, **FAST))
    table.connect()
    table.move_to(math.radians(10.0)).wait(1.0)
    assert b"G1 X25.000 F45000.0\n" in grbl.firmware.commands()
    assert grbl.firmware.position[0] == pytest.approx(25.0)
    assert math.degrees(table.angle_rad) == pytest.approx(10.0, abs=1e-3)


def test_wait_timeout_then_completion(table):
    status = table.move_to(math.radians(60.0))   # 0.2 s at 300 °/s
    with pytest.raises(DeviceTimeout):
        status.wait(0.01)
    status.wait(1.5)
    assert status.success


def test_cancel_holds_then_resets_and_keeps_position(table, grbl):
    status = table.move_to(math.radians(90.0))
    wait_until(lambda: table.angle_rad > 0.0, what="the table starting to turn")
    status.cancel()
    with pytest.raises(DeviceCancelled):
        status.wait(1.0)
    after_move = polls_removed(grbl.firmware.commands())
    assert after_move == [b"G1 X90.000 F18000.0\n", b"!", b"\x18"]
    assert grbl.firmware.state == "Idle"            # a reset from a completed hold: no alarm
    stopped_at = math.degrees(table.angle_rad)
    assert 0.0 < stopped_at < 90.0
    table.move_to(0.0).wait(1.0)                     # usable again at once
    assert table.angle_rad == pytest.approx(0.0, abs=1e-4)


def test_stop_cancels_the_move(table, grbl):
    status = table.move_to(math.radians(90.0))
    wait_until(lambda: table.angle_rad > 0.0, what="the table starting to turn")
    table.stop()
    assert status.done and isinstance(status.error, DeviceCancelled)
    assert not grbl.firmware._moves and grbl.firmware.state == "Idle"


def test_second_move_while_moving_is_refused(table):
    status = table.move_to(math.radians(60.0))
    with pytest.raises(DeviceError, match="busy"):
        table.move_to(0.0)
    status.wait(1.5)


def test_home_status_and_cancel(table, grbl):
    table.move_to(math.radians(10.0)).wait(1.0)
    status = table.home()
    assert not status.done
    status.wait(1.0)
    assert table.homed and table.angle_rad == 0.0
    status = table.home()
    wait_until(lambda: grbl.firmware.state == "Home", what="GRBL starting to home")
    status.cancel()
    with pytest.raises(DeviceCancelled):
        status.wait(1.0)
    assert grbl.firmware.state == "Alarm"           # GRBL: reset during homing is ALARM:6
    assert b"ALARM:6\r\n" in grbl.firmware.replies()


def test_error_reply_names_code_meaning_port_and_command(table):
    with pytest.raises(DeviceProtocolError) as caught:
        table.send_line("M3 S1000")
    error = caught.value
    assert "error 20" in str(error) and "unsupported or invalid G-code" in str(error)
    assert error.port == table.url and error.command == "M3 S1000"
    assert error.reply == b"error:20\r"


def test_alarm_during_move_then_gcode_locked_out(table, grbl):
    status = table.move_to(math.radians(90.0))
    wait_until(lambda: table.angle_rad > 0.0, what="the table starting to turn")
    grbl.firmware.trigger_alarm(1)
    with pytest.raises(DeviceProtocolError, match="alarm 1: hard limit") as caught:
        status.wait(1.0)
    assert caught.value.port == table.url
    with pytest.raises(DeviceProtocolError, match="error 9: G-code locked out during alarm"):
        table.move_to(0.0)
    table.send_line("$X")
    table.move_to(0.0).wait(1.0)


def test_move_timeout_halts_the_table(serve, closing):
    slow = serve(GrblFirmware(max_rate=600.0))     # 10 °/s although the driver expects 300
    table = closing(GrblTurntable(slow.port_path, **{**FAST, "move_margin_s": 0.2}))
    table.connect()
    status = table.move_to(math.radians(30.0))
    with pytest.raises(DeviceTimeout, match="not finished within") as caught:
        status.wait(2.0)
    assert caught.value.command == "G1 X30.000 F18000.0"
    assert slow.firmware.state == "Idle" and not slow.firmware._moves
    assert 0.0 < slow.firmware.position[0] < 30.0


def test_mute_gives_timeout_naming_port_and_command(table, grbl):
    grbl.mute = True
    with pytest.raises(DeviceTimeout) as caught:
        table.send_line("G90")
    assert caught.value.port == table.url and caught.value.command == "G90"
    assert "no reply within 0.3 s" in str(caught.value)
    grbl.mute = False
    assert table.send_line("G90") == []


def test_garbled_reply_is_a_protocol_error(table, grbl):
    grbl.garble = True
    with pytest.raises(DeviceProtocolError) as caught:
        table.send_line("G90")
    error = caught.value
    assert error.port == table.url and error.command == "G90"
    assert error.reply == bytes(b | 0x80 for b in b"ok") + b"\r"
    grbl.garble = False
    assert table.send_line("G90") == []


def test_disconnect_mid_move_then_reconnect(table, grbl, pull_cable):
    error = pull_cable(grbl, table.move_to(math.radians(90.0)), sent=b"G1 X90.000 F18000.0\n",
                       polled=b"?")
    assert error.port == table.url and error.command == "?"
    assert "during turntable move to 90.000°" in str(error)
    with pytest.raises(DeviceDisconnected):
        table.state()
    grbl.start()                                     # cable plugged back in (same link path)
    table.close()
    table.connect()
    assert "GRBL 1.1h" in table.identify()
    table.move_to(math.radians(1.0)).wait(1.0)


def test_no_banner_is_a_timeout_and_leaves_nothing_open(grbl):
    grbl.mute = True
    table = GrblTurntable(grbl.port_path, **FAST)
    with pytest.raises(DeviceTimeout, match="no GRBL banner") as caught:
        table.connect()
    assert caught.value.command == "Ctrl-X" and caught.value.port == grbl.port_path
    assert not table.connected and table.port is None


def test_operations_need_a_connection(grbl):
    table = GrblTurntable(grbl.port_path, **FAST)
    with pytest.raises(DeviceNotConnected):
        table.move_to(0.0)
    with pytest.raises(DeviceNotConnected):
        table.angle_rad


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="speed_deg_per_s"):
        GrblTurntable("loop://", speed_deg_per_s=0)
    with pytest.raises(TypeError):
        GrblTurntable("loop://", steps_per_degree=2)


def test_self_test_moves_one_degree_and_back(table, grbl):
    result = table.self_test()
    assert result["test_move"]["reached_rad"] == pytest.approx(math.radians(1.0), abs=1e-5)
    assert result["test_move"]["returned_rad"] == pytest.approx(0.0, abs=1e-5)
    assert polls_removed(grbl.firmware.commands()) == [b"G1 X1.000 F18000.0\n",
                                                       b"G1 X0.000 F18000.0\n"]


# -- reply parsers ---------------------------------------------------------------------

def test_parse_status_examples():
    report = parse_grbl_status(b"<Hold:0|MPos:-12.500,0.000,3.250|Bf:15,128|FS:0,0|WCO:0,0,0>")
    assert (report.state, report.substate) == ("Hold", 0)
    assert report.machine_position == (-12.5, 0.0, 3.25)
    assert (report.feed, report.spindle) == (0.0, 0.0)
    assert parse_grbl_status("<Run|MPos:1.000,2.000,3.000|F:500>").feed == 500.0
    with pytest.raises(DeviceProtocolError, match="MPos"):
        parse_grbl_status("<Idle|WPos:0.000,0.000,0.000|FS:0,0>")
    with pytest.raises(DeviceProtocolError, match="unknown state"):
        parse_grbl_status("<Dancing|MPos:0,0,0>")


def test_parse_line_kinds():
    assert parse_grbl_line(b"ok\r").kind == "ok"
    assert (parse_grbl_line(b"error:22\r").code, parse_grbl_line(b"ALARM:3").kind) == (22, "alarm")
    assert parse_grbl_line(b"Grbl 1.1h ['$' for help]\r").text == "1.1h"
    assert parse_grbl_line(b"[MSG:'$H'|'$X' to unlock]\r").kind == "message"
    assert parse_grbl_line(b"$110=7200.000\r").kind == "setting"
    with pytest.raises(DeviceProtocolError):
        parse_grbl_line(b"okay\r")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=80))
def test_parsers_on_random_bytes_return_or_raise_protocol_error(data):
    for parse in (parse_grbl_status, parse_grbl_line):
        try:
            parse(data)
        except DeviceProtocolError:
            pass


_positions = st.lists(st.integers(-10**7, 10**7).map(lambda n: n / 1000), min_size=3,
                      max_size=3)
_reports = st.tuples(st.sampled_from(sorted(GRBL_STATES)), _positions,
                     st.integers(0, 30000), st.booleans())


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in zip(points, points[1:])]


@settings(max_examples=200, deadline=None)
@given(st.lists(_reports, min_size=1, max_size=5), st.lists(st.integers(0, 10**6), max_size=20))
def test_chunked_valid_reports_parse_exactly(reports, cuts):
    stream = b"".join(
        f"<{state}|MPos:{','.join(f'{v:.3f}' for v in pos)}|FS:{feed},0"
        f"{'|Ov:100,100,100' if ov else ''}>\r\n".encode() for state, pos, feed, ov in reports)
    buffer, parsed = ReplyBuffer(), []
    for chunk in _chunks(stream, cuts):
        buffer.feed(chunk)
        while (line := buffer.pop_until(b"\n")) is not None:
            parsed.append(parse_grbl_status(parse_grbl_line(line).text))
    assert [(p.state, list(p.machine_position), p.feed) for p in parsed] == \
        [(state, pos, float(feed)) for state, pos, feed, _ in reports]
