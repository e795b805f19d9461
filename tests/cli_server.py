"""``ltstudio`` child processes forked from an interpreter that has already imported the studio.

A fresh ``python -m app`` spends 1.5–3 s of CPU importing numpy, scipy, numba, zarr, pyvista and
the studio and loading its compiled kernels from numba's cache before it does anything; the
suite starts a hundred and more of them, on a 2-core machine where every test competes for the
CPU. `ServerProcess` instead asks a server process (one per test process, started on first use:
``python -m tests.cli_server SOCKET``) that has imported all that once to ``fork()``: the child
is a real process with its own pid, exit status and signals, its standard streams are the
caller's pipes or files (passed over a Unix socket), and it runs ``app/__main__.py`` exactly as
``python -m app ARGS…`` would, with the caller's working directory, environment and arguments.

What a forked child cannot have is a fresh interpreter: environment variables that take effect
when a module is imported (numba's ``NUMBA_*``, Python's ``PYTHON*``) are the server's, so a
command whose environment differs there runs as a fresh interpreter (`popen` decides); tests of
start-up itself (import time, which modules a command loads) start their own interpreters.
``LTSTUDIO_TEST_FORK=0`` runs every command as a fresh interpreter.

Protocol (``AF_UNIX``/``SOCK_SEQPACKET``, one connection per child): the client sends its
request as JSON (``args``, ``cwd``, ``env``) with the child's stdin, stdout and stderr file
descriptors attached; the server answers ``{"pid": …}`` once forked and ``{"returncode": …}``
(`subprocess` convention: −N for signal N) once the child has exited. A client that goes away
takes its child with it (SIGKILL), and the server exits with the test process that started it
(end of file on its standard input).
"""
from __future__ import annotations

import atexit
import io
import json
import os
import selectors
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
APP_MAIN = REPO / "app" / "__main__.py"
MAX_MESSAGE = 1 << 20
#: Environment variables read when a module is imported: a child must see the server's.
IMPORT_TIME_PREFIXES = ("NUMBA_", "PYTHON")


# --- the server -------------------------------------------------------------------------------

#: What the commands import, loaded once by the server (a child imports anything else itself).
PRELOAD = ("numpy", "pyvista", "scipy.interpolate", "scipy.ndimage", "scipy.optimize",
           "scipy.sparse.linalg", "scipy.spatial", "zarr", "app.cli", "app.commands.acquire",
           "app.commands.simulate", "app.commands.reconstruct", "app.commands.calibrate",
           "app.commands.session", "app.commands.bench", "devices.sim.camera",
           "processing.io.session", "processing.rig.render", "processing.spacetime.detection",
           "processing.calibration.session_fit", "processing.volume.pipeline")


def _preload() -> None:
    """Import `PRELOAD` and load the compiled kernels (never start a thread: the children are
    forked)."""
    import importlib

    from app.kernels import warm_up

    for module in PRELOAD:
        importlib.import_module(module)
    warm_up()


def _run_child(request: dict, fds: list[int], inherited: list) -> None:
    """In the forked child: become ``python -m app ARGS…`` and exit as the interpreter would
    (non-daemon threads joined, exit functions run, streams flushed)."""
    code = 1
    try:
        for thing in inherited:                  # the server's sockets and descriptors
            try:
                thing.close() if hasattr(thing, "close") else os.close(thing)
            except OSError:
                pass
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
        for fd in set(fds):
            if fd > 2:
                os.close(fd)
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        sys.argv = [str(APP_MAIN), *request["args"]]
        sys.stdin = io.TextIOWrapper(io.BufferedReader(io.FileIO(0, "r", closefd=False)),
                                     encoding="utf-8")
        sys.stdout = io.TextIOWrapper(io.BufferedWriter(io.FileIO(1, "w", closefd=False)),
                                      encoding="utf-8")
        sys.stderr = io.TextIOWrapper(io.BufferedWriter(io.FileIO(2, "w", closefd=False)),
                                      encoding="utf-8", errors="backslashreplace",
                                      line_buffering=True)
        code = _exec_main()
        threading._shutdown()                     # as at interpreter exit: join the threads
        atexit._run_exitfuncs()
    except BaseException:  # noqa: BLE001 - the child must never return into the server
        import traceback

        traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001 - a closed pipe: nothing more to say
                pass
        os._exit(code)


def _exec_main() -> int:
    """Run ``app.__main__`` as ``python -m app`` does (``__main__`` with the module's spec,
    so that multiprocessing's spawned workers — dask's — do not run it again); its exit status
    as the interpreter gives it."""
    import runpy
    import traceback

    try:
        runpy.run_module("app", run_name="__main__", alter_sys=True)
        return 0
    except SystemExit as exc:
        if exc.code is None:
            return 0
        if isinstance(exc.code, int):
            return exc.code
        print(exc.code, file=sys.stderr)
        return 1
    except BaseException:  # noqa: BLE001 - as the interpreter would: traceback, status 1
        traceback.print_exc()
        return 1


def serve(path: str) -> None:
    """Preload, then fork one child per connection on the socket ``path`` until stdin ends."""
    _preload()
    if threading.active_count() != 1:
        raise RuntimeError(f"cli_server: threads alive after preloading "
                           f"{[t.name for t in threading.enumerate()]}; forking is unsafe")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    listener.bind(path)
    listener.listen(64)
    selector = selectors.DefaultSelector()
    selector.register(listener, selectors.EVENT_READ, "accept")
    selector.register(sys.stdin.fileno(), selectors.EVENT_READ, "parent")
    children: dict[int, tuple[int, socket.socket]] = {}      # pidfd → (pid, connection)
    print("ready", flush=True)
    try:
        while True:
            for key, _ in selector.select():
                if key.data == "parent":
                    if not os.read(key.fd, 4096):
                        return                                    # the test process is gone
                elif key.data == "accept":
                    _fork_for(listener.accept()[0], selector, children)
                elif key.data[0] == "exited":
                    _reap(key.fd, selector, children)
                else:                                             # the client went away
                    conn = key.fileobj
                    if not conn.recv(16):
                        selector.unregister(conn)
                        os.kill(key.data[1], signal.SIGKILL)
    finally:
        for pid, conn in children.values():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _fork_for(conn: socket.socket, selector, children) -> None:
    message, fds, _, _ = socket.recv_fds(conn, MAX_MESSAGE, 3)
    request = json.loads(message)
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:                                                   # never returns
        _run_child(request, fds, [selector, *_watched(selector),
                                   *(c for _, c in children.values())])
    for fd in fds:
        os.close(fd)
    pidfd = os.pidfd_open(pid)
    children[pidfd] = (pid, conn)
    selector.register(pidfd, selectors.EVENT_READ, ("exited", pid))
    selector.register(conn, selectors.EVENT_READ, ("client", pid))
    conn.send(json.dumps({"pid": pid}).encode())


def _watched(selector) -> list:
    """Everything ``selector`` watches (sockets, descriptors) except standard input."""
    return [key.fileobj for key in selector.get_map().values() if key.fd != sys.stdin.fileno()]


def _reap(pidfd: int, selector, children) -> None:
    pid, conn = children.pop(pidfd)
    selector.unregister(pidfd)
    os.close(pidfd)
    _, status = os.waitpid(pid, 0)
    try:
        selector.unregister(conn)
    except KeyError:
        pass
    try:
        conn.send(json.dumps({"returncode": os.waitstatus_to_exitcode(status)}).encode())
    except OSError:
        pass                                                      # the client went away
    conn.close()


# --- the client -------------------------------------------------------------------------------

class _Server:
    """This test process's server, started on first use and stopped at exit."""

    _lock = threading.Lock()
    _instance: _Server | None = None

    def __init__(self):
        self.folder = tempfile.mkdtemp(prefix="ltstudio-cli-")
        self.path = os.path.join(self.folder, "socket")
        self.env = dict(os.environ)
        self.process = subprocess.Popen([sys.executable, "-m", "tests.cli_server", self.path],
                                        cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        text=True)
        line = self.process.stdout.readline()
        if line.strip() != "ready":
            self.process.kill()
            raise RuntimeError(f"the CLI fork server did not start (exit {self.process.wait()})")
        atexit.register(self.stop)

    @classmethod
    def get(cls) -> _Server:
        with cls._lock:
            if cls._instance is None or cls._instance.process.poll() is not None:
                cls._instance = cls()
            return cls._instance

    def serves(self, env: dict) -> bool:
        """Whether a child with environment ``env`` behaves as a fresh interpreter would."""
        def imported(e):
            return {k: v for k, v in e.items() if k.startswith(IMPORT_TIME_PREFIXES)}
        return imported(env) == imported(self.env)

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.stdin.close()                 # end of file: the server kills and exits
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
        try:
            os.unlink(self.path)
            os.rmdir(self.folder)
        except OSError:
            pass


def _stream_fd(spec, default: int, opened: list[int]) -> tuple[int, int | None]:
    """(fd for the child, read end for the caller or None) of a Popen-style stream argument."""
    if spec is None:
        return default, None
    if spec == subprocess.PIPE:
        read, write = os.pipe()
        opened.append(write)
        return write, read
    if spec == subprocess.DEVNULL:
        fd = os.open(os.devnull, os.O_RDWR)
        opened.append(fd)
        return fd, None
    return (spec if isinstance(spec, int) else spec.fileno()), None


class ServerProcess:
    """A `subprocess.Popen` look-alike for ``[sys.executable, "-m", "app", ARGS…]``, forked by
    the server: ``pid``, ``returncode``, ``stdout``/``stderr`` (PIPE), ``poll``, ``wait``,
    ``communicate``, ``send_signal``, ``terminate``, ``kill``."""

    def __init__(self, args, *, stdin=None, stdout=None, stderr=None, text=False, cwd=None,
                 env=None, server: _Server):
        self.args = list(args)
        self.returncode: int | None = None
        opened: list[int] = []
        try:
            in_fd, _ = _stream_fd(stdin if stdin is not None else subprocess.DEVNULL, 0, opened)
            out_fd, out_read = _stream_fd(stdout, 1, opened)
            if stderr == subprocess.STDOUT:
                err_fd, err_read = out_fd, None
            else:
                err_fd, err_read = _stream_fd(stderr, 2, opened)
            request = {"args": [str(a) for a in self.args[3:]],
                       "cwd": str(cwd) if cwd is not None else os.getcwd(),
                       "env": dict(env) if env is not None else dict(os.environ)}
            self._conn = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            self._conn.connect(server.path)
            socket.send_fds(self._conn, [json.dumps(request).encode()],
                            [in_fd, out_fd, err_fd])
            self.pid = json.loads(self._conn.recv(MAX_MESSAGE))["pid"]
        finally:
            for fd in opened:
                os.close(fd)
        self.stdin = None
        self.stdout = self._reader(out_read, text)
        self.stderr = self._reader(err_read, text)

    @staticmethod
    def _reader(fd, text):
        if fd is None:
            return None
        return open(fd, "r" if text else "rb", **({"encoding": "utf-8", "errors": "replace"}
                                                   if text else {}))

    def poll(self) -> int | None:
        if self.returncode is None:
            self._conn.setblocking(False)
            try:
                self._status(self._conn.recv(MAX_MESSAGE))
            except BlockingIOError:
                pass
            finally:
                if self.returncode is None:
                    self._conn.setblocking(True)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            self._conn.settimeout(timeout)
            try:
                self._status(self._conn.recv(MAX_MESSAGE))
            except TimeoutError:
                raise subprocess.TimeoutExpired(self.args, timeout) from None
            finally:
                if self.returncode is None:
                    self._conn.settimeout(None)
        return self.returncode

    def _status(self, message: bytes) -> None:
        if not message:
            raise RuntimeError("the CLI fork server closed the connection (it died?)")
        self.returncode = json.loads(message)["returncode"]
        self._conn.close()

    def communicate(self, input=None, timeout: float | None = None):
        if input is not None:
            raise ValueError("ServerProcess has no stdin pipe")
        deadline = None if timeout is None else time.monotonic() + timeout
        streams = [s for s in (self.stdout, self.stderr) if s is not None]
        chunks = {id(s): [] for s in streams}
        with selectors.DefaultSelector() as selector:
            for stream in streams:
                selector.register(stream, selectors.EVENT_READ)
            while selector.get_map():
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise subprocess.TimeoutExpired(self.args, timeout)
                for key, _ in selector.select(left):
                    data = os.read(key.fd, 1 << 16)
                    if data:
                        chunks[id(key.fileobj)].append(data)
                    else:
                        selector.unregister(key.fileobj)
        out = [None, None]
        for i, stream in enumerate((self.stdout, self.stderr)):
            if stream is not None:
                data = b"".join(chunks[id(stream)])
                out[i] = data.decode("utf-8", "replace") if "b" not in stream.mode else data
                stream.close()
        self.wait(None if deadline is None else max(0.0, deadline - time.monotonic()))
        return tuple(out)

    def send_signal(self, signum: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, signum)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for stream in (self.stdout, self.stderr):
            if stream is not None:
                stream.close()
        self.wait()


def _is_cli(args) -> bool:
    args = [str(a) for a in args]
    return len(args) >= 3 and args[0] == sys.executable and args[1:3] == ["-m", "app"]


def fork(args, **kwargs) -> ServerProcess:
    """``args`` (the CLI in this interpreter) forked by this process's server, whatever the
    environment says (the server's own tests)."""
    if not _is_cli(args):
        raise ValueError(f"not a command line of python -m app: {args[:3]}")
    return ServerProcess(args, server=_Server.get(), **kwargs)


def popen(args, **kwargs):
    """`subprocess.Popen` of ``args``, forked by the server when ``args`` is the CLI in this
    interpreter and the environment allows it (see the module docstring)."""
    if _is_cli(args) and os.environ.get("LTSTUDIO_TEST_FORK", "1") != "0":
        server = _Server.get()
        if server.serves(kwargs.get("env") or os.environ):
            return ServerProcess(args, server=server, **kwargs)
    return subprocess.Popen(args, **kwargs)


def run(args, *, capture_output=False, timeout=None, check=False, start=popen, **kwargs):
    """`subprocess.run` through `popen` (or ``start``: `fork`)."""
    if capture_output:
        kwargs["stdout"] = kwargs["stderr"] = subprocess.PIPE
    process = start(args, **kwargs)
    try:
        out, err = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        raise
    except BaseException:
        process.kill()
        raise
    if check and process.returncode:
        raise subprocess.CalledProcessError(process.returncode, args, out, err)
    return subprocess.CompletedProcess(args, process.returncode, out, err)


if __name__ == "__main__":
    serve(sys.argv[1])
