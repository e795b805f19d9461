"""The step log (``steps.jsonl``) under hypothesis: a log as the writer writes it reads back
exactly; a torn last line is dropped; any damage to the file is read or refused with
`SessionError` naming the file, nothing else."""
from __future__ import annotations

import json
import logging

from hypothesis import given, settings
from hypothesis import strategies as st

from processing.io.session import (CAPTURE_KIND, END_KIND, SessionError, _json_line,
                                   read_step_log)
from tests.hostile import mutated, read_damaged

STEP_KINDS = ("set_sheet", "set_laser", "move_turntable", "set_filter", "wait", "checkpoint",
              "decision")
# What JSON reads back as it was written (no NaN: it is written, but NaN != NaN).
json_scalars = (st.none() | st.booleans() | st.integers(-2 ** 53, 2 ** 53)
                | st.floats(allow_nan=False) | st.text(max_size=8))
json_tables = st.dictionaries(st.text(max_size=6), json_scalars | st.lists(json_scalars,
                                                                         max_size=3),
                              max_size=3)


@st.composite
def step_logs(draw, *, finished: bool | None = None) -> list[dict]:
    """The records of a log in the writer's order: steps 0, 1, … without gaps, captures
    numbered 0, 1, …, and (if ``finished``, or by chance) the final 'end' line."""
    records, frames = [], 0
    for step in range(draw(st.integers(0, 12))):
        time_s = draw(st.floats(0, 1e6, allow_nan=False))
        if draw(st.booleans()):
            records.append({"step": step, "kind": CAPTURE_KIND, "frame": frames,
                            "crc32": draw(st.integers(0, 2 ** 32 - 1)),
                            "metadata": draw(json_tables), "time_s": time_s})
            frames += 1
        else:
            record = {"step": step, "kind": draw(st.sampled_from(STEP_KINDS)),
                      "params": draw(json_tables)}
            if draw(st.booleans()):
                record["result"] = draw(json_tables)
            records.append({**record, "time_s": time_s})
    if finished if finished is not None else draw(st.booleans()):
        records.append({"kind": END_KIND, "steps": len(records), "frames": frames,
                        "time_s": 1.0})
    return records


def encode(records: list[dict]) -> bytes:
    return b"".join(_json_line(record) for record in records)


class Recorder(logging.Handler):
    """Keeps the log records (pytest's caplog is per test, hypothesis runs many examples)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@settings(max_examples=100, deadline=None)
@given(step_logs())
def test_a_log_as_written_reads_back_exactly(module_tmp_path, records):
    path = module_tmp_path / "steps.jsonl"
    path.write_bytes(encode(records))
    log = read_step_log(path)
    assert log.records == records
    assert log.valid_bytes == path.stat().st_size and not log.truncated_tail


@settings(max_examples=100, deadline=None)
@given(step_logs(finished=False), st.data())
def test_a_torn_last_line_is_dropped(module_tmp_path, records, data):
    """A crash mid-write leaves part of the next line (never its newline): the complete lines
    are the log, the torn rest is reported and ignored, whatever its bytes."""
    complete = encode(records)
    following = {"step": len(records), "kind": "set_sheet", "params": {"index": 3},
                 "time_s": 2.0}
    line = _json_line(following)
    torn = data.draw(st.one_of(
        st.integers(1, len(line) - 1).map(lambda n: line[:n]),     # the next line, cut short
        st.binary(min_size=1, max_size=40).map(lambda b: b.replace(b"\n", b""))
        .filter(bool)))                                             # or garbage
    path = module_tmp_path / "torn.jsonl"
    path.write_bytes(complete + torn)
    logger = logging.getLogger("processing.io.session")
    handler = Recorder()
    logger.addHandler(handler)
    try:
        log = read_step_log(path)
    finally:
        logger.removeHandler(handler)
    assert log.records == records
    assert log.valid_bytes == len(complete) and log.truncated_tail
    assert [r.getMessage() for r in handler.records] == [
        f"{path}: ignoring a torn last line of {len(torn)} bytes"]


@st.composite
def damaged_logs(draw) -> bytes:
    return draw(mutated(encode(draw(step_logs(finished=True)))))


@settings(max_examples=300, deadline=None)
@given(damaged_logs())
def test_a_damaged_log_is_read_or_refused(module_tmp_path, data):
    path = module_tmp_path / "damaged.jsonl"
    log = read_damaged(read_step_log, path, data, SessionError, prefix=str(path))
    if log is None:
        return
    # What is accepted is a log the runner can resume from: the lines are consecutive
    # steps and frames, the 'end' line (if any) last and agreeing with them.
    steps = [r for r in log.records if r["kind"] != END_KIND]
    assert [r["step"] for r in steps] == list(range(len(steps)))
    captures = [r for r in steps if r["kind"] == CAPTURE_KIND]
    assert [r["frame"] for r in captures] == list(range(len(captures)))
    assert all(isinstance(r["crc32"], int) and isinstance(r["metadata"], dict)
               for r in captures)
    ends = [i for i, r in enumerate(log.records) if r["kind"] == END_KIND]
    assert ends in ([], [len(log.records) - 1])
    if ends:
        assert log.records[-1]["steps"] == len(steps)
    complete = data[:log.valid_bytes]
    assert complete.count(b"\n") == len(log.records) and (not complete or complete[-1:] == b"\n")
    assert log.truncated_tail == (log.valid_bytes < len(data))
    assert [json.loads(line) for line in complete.split(b"\n")[:-1]] == log.records
