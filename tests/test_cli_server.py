"""The tests' fork server (`tests.cli_server`): a forked ``ltstudio`` answers exactly as a fresh
``python -m app`` does, with the caller's streams, working directory, environment and signals."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from processing.io.session import SessionWriter
from tests.cli_runs import cli as ltstudio
from tests.cli_server import ServerProcess, fork, popen, run


@pytest.mark.parametrize("args", [["--version"], ["session", "info", "no-such-session"],
                                  ["simulate", "nonsense"], ["--tab", "9", "--screenshot", "x"]])
def test_a_forked_command_answers_as_a_fresh_interpreter(tmp_path, args):
    forked = run(ltstudio(*args), cwd=tmp_path, capture_output=True, text=True, timeout=120,
                 start=fork)
    fresh = subprocess.run(ltstudio(*args), cwd=tmp_path, capture_output=True, text=True,
                           timeout=120)
    assert (forked.returncode, forked.stdout, forked.stderr) \
        == (fresh.returncode, fresh.stdout, fresh.stderr)


def test_the_child_has_the_callers_directory_environment_and_streams(tmp_path):
    writer = SessionWriter.create(tmp_path / "s", profile={"profile": {"name": "t"}},
                                  plan={"name": "count", "params": {}}, capacity=1)
    writer.append_frame(np.zeros((4, 6), np.uint16), step_index=0, metadata={})
    writer.finish(1)
    writer.close()
    process = fork(ltstudio("session", "info", "s", "--json"), cwd=tmp_path,
                   stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                   env=dict(os.environ, LTSTUDIO_PROBE="seen"))
    out, err = process.communicate(timeout=120)
    assert process.returncode == 0, err
    assert json.loads(out)["frames"] == 1                # relative to the cwd given
    with open(tmp_path / "err.txt", "wb") as stderr:              # a file as the child's stderr
        done = run(ltstudio("session", "info", "missing"), cwd=tmp_path,
                   stdout=subprocess.DEVNULL, stderr=stderr, timeout=120, start=fork)
    assert done.returncode == 2 and done.stdout is None
    assert (tmp_path / "err.txt").read_text().startswith("ltstudio: error: missing")


def test_signals_reach_the_child_and_its_status_is_reported(tmp_path):
    process = fork(ltstudio("simulate", "scan", "--resolution", "160x120", "--frames", "2000",
                            "--out", tmp_path / "scan"), stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    assert process.pid != os.getpid()
    assert process.poll() is None
    with pytest.raises(subprocess.TimeoutExpired):
        process.wait(timeout=0.2)
    process.kill()
    assert process.wait(timeout=60) == -signal.SIGKILL
    with pytest.raises(ProcessLookupError):                       # gone, and reaped
        os.kill(process.pid, 0)


def test_a_child_whose_caller_goes_away_is_killed(tmp_path):
    process = fork(ltstudio("simulate", "scan", "--resolution", "160x120", "--frames", "2000",
                            "--out", tmp_path / "scan"), stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    process._conn.close()                                        # as if the caller died
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(process.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail("the child of a vanished caller is still running")


def test_an_environment_read_at_import_gets_a_fresh_interpreter(tmp_path, monkeypatch):
    monkeypatch.delenv("LTSTUDIO_TEST_FORK", raising=False)     # routing on: the env decides
    probe = popen(ltstudio("--version"), stdout=subprocess.DEVNULL)
    assert isinstance(probe, ServerProcess) and probe.wait(timeout=120) == 0
    process = popen(ltstudio("--version"), stdout=subprocess.PIPE, text=True,
                    env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path)))
    assert type(process) is subprocess.Popen
    assert process.communicate(timeout=120)[0].startswith("ltstudio ")
