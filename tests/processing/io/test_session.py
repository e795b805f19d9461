"""Session folders: writing through one thread, reading back, validation, crash leftovers."""
from __future__ import annotations

import datetime as dt
import json
import pathlib
import threading
import time
import zlib
from importlib.metadata import version

import numpy as np
import pytest

from processing.io.session import (
    LOG_NAME, SessionError, SessionWriteError, SessionWriter, frame_crc32, open_session,
    read_step_log,
)

PROFILE = {"profile": {"name": "test"}, "camera": {"plugin": "sim-camera", "url": "sim://rig"}}
PLAN = {"name": "count", "params": {"n": 3}}


def frames(count: int, shape=(6, 8), seed=0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 4096, size=shape, dtype=np.uint16) for _ in range(count)]


def write_session(path, images, *, capacity=None, finish=True, steps_between=True):
    writer = SessionWriter.create(path, profile=PROFILE, plan=PLAN, settings={"queue": 4},
                                  capacity=capacity or len(images))
    step = 0
    for index, image in enumerate(images):
        if steps_between:
            writer.log_step(step, "set_sheet", {"index": index})
            step += 1
        writer.append_frame(image, step_index=step, metadata={"sheet": index})
        step += 1
    if finish:
        writer.finish(step)
    writer.close()
    return step


def test_frames_and_steps_round_trip(tmp_path):
    images = frames(4)
    steps = write_session(tmp_path / "s", images)
    reader = open_session(tmp_path / "s")
    assert reader.complete and reader.frames_written == 4 and reader.steps_done == steps == 8
    np.testing.assert_array_equal(reader.stack(), np.stack(images))
    assert reader.frame_shape == (6, 8) and reader.dtype == np.uint16
    assert [r["metadata"]["sheet"] for r in reader.frame_records] == [0, 1, 2, 3]
    assert [r["crc32"] for r in reader.frame_records] == [zlib.crc32(i.tobytes()) for i in images]
    assert reader.verify().ok and reader.verify().checked == 4
    assert reader.records[0] == {"step": 0, "kind": "set_sheet", "params": {"index": 0},
                                 "time_s": reader.records[0]["time_s"]}


def test_session_attributes(tmp_path):
    write_session(tmp_path / "s", frames(1))
    attrs = open_session(tmp_path / "s").attributes
    assert attrs["software_version"] == version("light-transport-studio")
    assert attrs["profile"] == PROFILE and attrs["plan"] == PLAN
    assert attrs["settings"] == {"queue": 4}
    created = dt.datetime.fromisoformat(attrs["created"])
    assert abs((dt.datetime.now(dt.timezone.utc) - created).total_seconds()) < 60


def test_the_array_is_one_frame_per_chunk_and_preallocated(tmp_path):
    import zarr

    writer = SessionWriter.create(tmp_path / "s", profile=PROFILE, plan=PLAN, capacity=10)
    writer.append_frame(frames(1)[0], step_index=0, metadata={})
    writer.flush()
    array = zarr.open_array(tmp_path / "s" / "frames", mode="r", zarr_format=3)
    assert array.shape == (10, 6, 8) and array.chunks == (1, 6, 8)
    assert array.metadata.dimension_names == ("t", "v", "u")
    writer.finish(1)
    writer.close()
    assert zarr.open_array(tmp_path / "s" / "frames", mode="r").shape == (1, 6, 8)  # trimmed


@pytest.mark.parametrize("level", [1, 0])
def test_frames_are_zstd_level_1_and_sessions_of_the_old_default_still_open(tmp_path,
                                                                            monkeypatch, level):
    """Level 1 is what the writer uses; level 0 (zarr's default, Zstandard level 3) is what
    sessions written before it hold: both open, verify and read back the same pixels."""
    import zarr
    from zarr.codecs import ZstdCodec

    import processing.io.session as session

    monkeypatch.setattr(session, "FRAME_COMPRESSORS", (ZstdCodec(level=level),)
                        if level != 1 else session.FRAME_COMPRESSORS)
    images = [np.asarray(i * 7 + np.arange(480 * 640).reshape(480, 640) % 4000, np.uint16)
              for i in range(3)]
    write_session(tmp_path / "s", images)
    codecs = zarr.open_array(tmp_path / "s" / "frames", mode="r").metadata.codecs
    assert [(type(c).__name__, getattr(c, "level", None)) for c in codecs] \
        == [("BytesCodec", None), ("ZstdCodec", level)]
    reader = open_session(tmp_path / "s")
    assert reader.verify().ok and reader.verify().checked == 3
    np.testing.assert_array_equal(reader.stack(), np.stack(images))


def test_capacity_grows_when_a_plan_captures_more(tmp_path):
    images = frames(5)
    write_session(tmp_path / "s", images, capacity=2)
    reader = open_session(tmp_path / "s")
    np.testing.assert_array_equal(reader.stack(), np.stack(images))


def test_a_full_queue_blocks_the_producer_and_drops_nothing(tmp_path, monkeypatch):
    original = SessionWriter._write_frame

    def slow_write(self, *args):
        time.sleep(0.01)                      # a slow disk: the queue fills up
        original(self, *args)

    monkeypatch.setattr(SessionWriter, "_write_frame", slow_write)
    images = frames(30)
    writer = SessionWriter.create(tmp_path / "s", profile=PROFILE, plan=PLAN, capacity=30,
                                  queue_size=2)
    start = time.perf_counter()
    for index, image in enumerate(images):
        writer.append_frame(image, step_index=index, metadata={})
    producer_s = time.perf_counter() - start
    writer.finish(30)
    writer.close()
    assert producer_s >= (30 - 3) * 0.01  # the producer waited for the writer
    reader = open_session(tmp_path / "s")
    assert reader.frames_written == 30
    np.testing.assert_array_equal(reader.stack(), np.stack(images))


def test_the_writer_copies_the_image(tmp_path):
    image = frames(1)[0]
    expected = image.copy()
    writer = SessionWriter.create(tmp_path / "s", profile=PROFILE, plan=PLAN)
    writer.append_frame(image, step_index=0, metadata={})
    image[:] = 0  # a camera reusing its buffer
    writer.close()
    np.testing.assert_array_equal(open_session(tmp_path / "s").read_frame(0), expected)


def test_a_writer_thread_error_is_raised_at_the_next_call(tmp_path, monkeypatch):
    def broken(self, line):
        raise OSError(28, "No space left on device")

    writer = SessionWriter.create(tmp_path / "s", profile=PROFILE, plan=PLAN)
    monkeypatch.setattr(SessionWriter, "_write_line", broken)
    writer.log_step(0, "wait", {})
    with pytest.raises(SessionWriteError, match="No space left"):
        writer.flush()
    with pytest.raises(SessionWriteError, match="No space left"):
        writer.log_step(1, "wait", {})
    writer.close()  # already reported: closing does not raise it again


def test_a_writer_error_never_leaves_the_producer_blocked(tmp_path, monkeypatch):
    def broken(self, *args):
        raise OSError("disk gone")

    monkeypatch.setattr(SessionWriter, "_write_frame", broken)
    writer = SessionWriter.create(tmp_path / "s", profile=PROFILE, plan=PLAN, queue_size=1)
    result: dict = {}

    def produce():
        try:
            for index, image in enumerate(frames(50)):
                writer.append_frame(image, step_index=index, metadata={})
        except SessionWriteError as exc:
            result["error"] = exc
        writer.close()

    producer = threading.Thread(target=produce)
    producer.start()
    producer.join(10.0)
    assert not producer.is_alive(), "the producer stayed blocked on the full queue"
    assert "disk gone" in str(result["error"])


def test_frames_must_keep_shape_and_dtype(tmp_path):
    with SessionWriter.create(tmp_path / "s", profile=PROFILE, plan=PLAN) as writer:
        writer.append_frame(frames(1)[0], step_index=0, metadata={})
        with pytest.raises(SessionWriteError, match="does not match"):
            writer.append_frame(frames(1, shape=(6, 9))[0], step_index=1, metadata={})
        with pytest.raises(SessionWriteError, match="does not match"):
            writer.append_frame(np.zeros((6, 8), np.uint8), step_index=1, metadata={})
        with pytest.raises(SessionWriteError, match="not JSON"):
            writer.append_frame(frames(1)[0], step_index=1, metadata={"x": object()})


def test_numpy_metadata_is_stored_as_json(tmp_path):
    with SessionWriter.create(tmp_path / "s", profile=PROFILE, plan=PLAN) as writer:
        writer.append_frame(frames(1)[0], step_index=0,
                            metadata={"angle": np.float32(0.5), "roi": np.arange(4)})
    assert open_session(tmp_path / "s").frame_records[0]["metadata"] == {
        "angle": 0.5, "roi": [0, 1, 2, 3]}


def test_update_attributes_is_ordered_with_the_writes(tmp_path):
    with SessionWriter.create(tmp_path / "s", profile=PROFILE, plan=PLAN) as writer:
        writer.update_attributes({"ground_truth": {"sheet_count": 256}})
    attrs = open_session(tmp_path / "s").attributes
    assert attrs["ground_truth"] == {"sheet_count": 256} and attrs["plan"] == PLAN


def test_a_torn_last_line_is_ignored_and_cut_on_reopen(tmp_path):
    images = frames(3)
    write_session(tmp_path / "s", images, finish=False, steps_between=False)
    log_path = tmp_path / "s" / LOG_NAME
    with open(log_path, "ab") as handle:
        handle.write(b'{"step":3,"kind":"capture","fra')
    reader = open_session(tmp_path / "s")
    assert reader.step_log.truncated_tail and reader.frames_written == 3 and not reader.complete
    writer = SessionWriter.reopen(tmp_path / "s")
    assert writer.frames_written == 3
    extra = frames(1, seed=9)[0]
    writer.append_frame(extra, step_index=3, metadata={})
    writer.finish(4)
    writer.close()
    reader = open_session(tmp_path / "s")
    assert reader.complete and not reader.step_log.truncated_tail and reader.verify().ok
    np.testing.assert_array_equal(reader.stack(), np.stack([*images, extra]))


def test_reopen_removes_leftovers_of_a_killed_write(tmp_path):
    write_session(tmp_path / "s", frames(2), finish=False)
    leftover = tmp_path / "s" / "frames" / "c" / "2" / "0" / "0.0123abcd.partial"
    leftover.parent.mkdir(parents=True)
    leftover.write_bytes(b"half a chunk")
    SessionWriter.reopen(tmp_path / "s").close()
    assert not leftover.exists()


def test_a_complete_session_cannot_be_reopened_for_writing(tmp_path):
    write_session(tmp_path / "s", frames(1))
    with pytest.raises(SessionError, match="already complete"):
        SessionWriter.reopen(tmp_path / "s")


def test_only_one_writer_at_a_time(tmp_path):
    writer = SessionWriter.create(tmp_path / "s", profile=PROFILE, plan=PLAN)
    try:
        with pytest.raises(SessionError, match="another process is writing"):
            SessionWriter.reopen(tmp_path / "s")
    finally:
        writer.close()
    SessionWriter.reopen(tmp_path / "s").close()


def test_create_refuses_a_folder_with_content(tmp_path):
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "notes.txt").write_text("mine")
    with pytest.raises(SessionError, match="already exists"):
        SessionWriter.create(tmp_path / "s", profile=PROFILE, plan=PLAN)


def test_verify_finds_a_damaged_chunk(tmp_path):
    write_session(tmp_path / "s", frames(3))
    chunk = tmp_path / "s" / "frames" / "c" / "1" / "0" / "0"
    chunk.write_bytes(b"\x00" * chunk.stat().st_size)
    assert open_session(tmp_path / "s").verify().corrupt == [1]


def test_chunks_and_metadata_are_written_through_a_temporary_file_and_a_rename(tmp_path,
                                                                            monkeypatch):
    renames: list[tuple[str, str]] = []
    original = pathlib.Path.replace

    def spy(self, target):
        renames.append((self.name, str(target)))
        return original(self, target)

    monkeypatch.setattr(pathlib.Path, "replace", spy)
    write_session(tmp_path / "s", frames(2), steps_between=False)
    targets = {pathlib.Path(target).relative_to(tmp_path / "s").as_posix(): name
               for name, target in renames}
    for key in ("zarr.json", "frames/zarr.json", "frames/c/0/0/0", "frames/c/1/0/0"):
        assert key in targets, f"{key} was not renamed into place"
        assert targets[key].endswith(".partial")


def test_frame_crc32_is_of_little_endian_bytes():
    image = np.arange(12, dtype=">u2").reshape(3, 4)
    assert frame_crc32(image) == zlib.crc32(image.astype("<u2").tobytes())


# --- refusing what is not a session --------------------------------------------------------------

def test_missing_and_foreign_folders_are_refused(tmp_path):
    with pytest.raises(SessionError, match="no such session folder"):
        open_session(tmp_path / "nothing")
    with pytest.raises(SessionError, match="zarr.json: missing"):
        open_session(tmp_path)
    (tmp_path / "v2").mkdir()
    (tmp_path / "v2" / ".zgroup").write_text('{"zarr_format": 2}')
    with pytest.raises(SessionError, match="Zarr v2"):
        open_session(tmp_path / "v2")


def _edit_group_attributes(path, **changes):
    meta_path = path / "zarr.json"
    meta = json.loads(meta_path.read_text())
    meta["attributes"].update(changes)
    meta_path.write_text(json.dumps(meta))


def test_another_programs_zarr_group_is_refused(tmp_path):
    import zarr

    zarr.open_group(tmp_path / "g", mode="w", zarr_format=3, attributes={"title": "x"})
    with pytest.raises(SessionError, match="attribute 'software'"):
        open_session(tmp_path / "g")


def test_a_wrong_format_version_is_refused(tmp_path):
    write_session(tmp_path / "s", frames(1))
    _edit_group_attributes(tmp_path / "s", session_format=99)
    with pytest.raises(SessionError, match=r"zarr.json: attribute 'session_format' is 99"):
        open_session(tmp_path / "s")


def test_a_missing_attribute_is_named(tmp_path):
    write_session(tmp_path / "s", frames(1))
    _edit_group_attributes(tmp_path / "s", plan="sweep")
    with pytest.raises(SessionError, match="attribute 'plan' must be a dict"):
        open_session(tmp_path / "s")


@pytest.mark.parametrize(("line", "message"), [
    (b"not json", "line 2: not valid JSON"),
    (b'{"step": 5, "kind": "wait"}', "line 2: field 'step' is 5; expected 1"),
    (b'{"step": 1}', "line 2: field 'kind' must be str"),
    (b'{"step": 1, "kind": "capture", "frame": 3, "crc32": 1, "metadata": {}}',
     "line 2: field 'frame' is 3; expected 1"),
    (b'{"step": 1, "kind": "capture", "frame": 1, "metadata": {}}', "field 'crc32' must be int"),
])
def test_a_bad_log_line_is_named(tmp_path, line, message):
    write_session(tmp_path / "s", frames(1), finish=False, steps_between=False)
    log_path = tmp_path / "s" / LOG_NAME
    with open(log_path, "ab") as handle:
        handle.write(line + b"\n" + b'{"step": 9, "kind": "wait"}\n')
    with pytest.raises(SessionError, match=message) as caught:
        read_step_log(log_path)
    assert str(log_path) in str(caught.value)


def test_a_line_after_the_end_is_refused(tmp_path):
    write_session(tmp_path / "s", frames(1))
    with open(tmp_path / "s" / LOG_NAME, "ab") as handle:
        handle.write(b'{"step": 2, "kind": "wait"}\n')
    with pytest.raises(SessionError, match="follows the final 'end' line"):
        open_session(tmp_path / "s")


def test_a_log_claiming_more_frames_than_the_array_holds_is_refused(tmp_path):
    write_session(tmp_path / "s", frames(2), steps_between=False)
    lines = (tmp_path / "s" / LOG_NAME).read_bytes().splitlines(keepends=True)
    extra = b'{"step":2,"kind":"capture","frame":2,"crc32":0,"metadata":{}}\n'
    (tmp_path / "s" / LOG_NAME).write_bytes(b"".join(lines[:-1]) + extra)
    with pytest.raises(SessionError, match="array holds 2 frames but the log records 3"):
        open_session(tmp_path / "s")


def test_writer_threads_are_joined(tmp_path):
    before = {t for t in threading.enumerate() if t.name.startswith("session-writer")}
    write_session(tmp_path / "s", frames(2))
    after = {t for t in threading.enumerate() if t.name.startswith("session-writer")}
    assert after == before
