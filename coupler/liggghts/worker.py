"""The LIGGGHTS worker process: isolates the library from the orchestrator.

LIGGGHTS calls ``MPI_Abort`` on any error, which ends the process that loaded it. The
orchestrator therefore never loads ``libliggghts.so`` itself: :class:`LiggghtsWorker`
starts a child Python process that builds the engine (by default
:class:`coupler.liggghts.session.LiggghtsSession`) and serves method calls over a
socket pair. When the child dies, the parent raises :class:`coupler.errors.ExternalCodeError`
with LIGGGHTS's own error line from its screen/log file, and stays alive; everything it
wrote before (results, logs) is kept.

Start. The child is a fresh interpreter (``python -c``, not ``multiprocessing``): it never
imports the user's ``__main__``, so a driver script needs no ``if __name__ == "__main__"``
guard. It gets the parent's ``sys.path`` and the socket's file descriptor.

Life time. The child asks the kernel to kill it when its parent dies
(``prctl(PR_SET_PDEATHSIG, SIGKILL)``, Linux), and checks that the parent it was started by
is still its parent right after (the parent could have died before the ``prctl``). So a
SIGTERM, SIGINT or SIGKILL of the orchestrator leaves no LIGGGHTS behind. The child ignores
SIGINT: a Ctrl-C in the terminal (which reaches the whole process group) interrupts the
orchestrator, which then closes the worker.

Timeouts. Every wait for an answer has a limit (``timeout`` s per call); a child that
gives no answer in time, dead or alive-but-stopped (SIGSTOP), is killed and reported in
one line. Without an explicit limit it is sized from the measured time per DEM step:
:func:`call_timeout`.

MPI ranks (``ranks`` > 1). The child is ``mpirun -np N python -c ...`` in its own session,
killed with its parent; each rank is killed with mpirun. Rank 0 connects back over a Unix
socket and relays every call to the other ranks (:func:`serve_ranks`, through
:mod:`coupler.liggghts.mpi`); all ranks run it, and an error on any rank is the answer.

Protocol (pickled tuples over a ``multiprocessing.connection.Connection``): the first
message is ``(engine, args, kwargs, cwd)``; then ``("call", method, args, kwargs)`` ->
``("ok", result)`` or ``("raise", type_name, message)``; ``("spin", seconds)`` -> ``("ok", None)`` sets the child's
busy poll after each answer; ``("close",)`` -> ``("ok", None)``
and the child exits.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import json
import math
import multiprocessing.connection
import os
import pickle
import signal
import socket
import subprocess
import sys
import tempfile
import time
import traceback
import weakref
from pathlib import Path
from typing import Any

from coupler.errors import CouplerError, ExternalCodeError
from coupler.liggghts.library import last_error

__all__ = [
    "SPIN_SECONDS",
    "STARTUP_FLOOR",
    "TIMEOUT_FLOOR",
    "TIMEOUT_MARGIN",
    "LiggghtsWorker",
    "call_timeout",
    "serve",
    "serve_ranks",
]

_ENGINE = "coupler.liggghts.session:LiggghtsSession"

#: Shortest automatic wait for one answer of the worker (s).
TIMEOUT_FLOOR = 30.0
#: Automatic wait = this many times the expected duration of the call.
TIMEOUT_MARGIN = 50.0

#: Busy poll before a blocking wait on the socket (s), on both sides: a coupling step's
#: message then costs no scheduler wake-up when the answer comes within it. Off by default:
#: it pays only with a free core per process; on the shared 2-core machine at load 3 it made
#: the coupling step 3x slower (benchmarks/liggghts_driver.py, README).
SPIN_SECONDS = 0.0

#: Shortest wait for the start (interpreter, LIGGGHTS's setup and the insertion), also under an
#: explicit shorter ``timeout`` (s).
STARTUP_FLOOR = 60.0

_PR_SET_PDEATHSIG = 1

_CHILD_RANKS = (
    "import sys, json; sys.path[:0] = json.loads(sys.argv[1]); "
    "from coupler.liggghts.worker import _child_ranks_main; _child_ranks_main(sys.argv[2])"
)

_CHILD = (
    "import sys, json; sys.path[:0] = json.loads(sys.argv[1]); "
    "from coupler.liggghts.worker import _child_main; _child_main(int(sys.argv[2]), int(sys.argv[3]))"
)


def call_timeout(n_steps: int, seconds_per_step: float, floor: float = TIMEOUT_FLOOR,
                 margin: float = TIMEOUT_MARGIN) -> float:
    """Automatic wait (s) for a call that runs ``n_steps`` DEM steps.

    Parameters
    ----------
    n_steps : int
        DEM steps the call runs (0 for a call that only reads or writes).
    seconds_per_step : float
        The longest time per DEM step measured so far (s).
    floor, margin : float
        The wait is ``max(floor, margin * n_steps * seconds_per_step)``.
    """
    return max(floor, margin * max(0, int(n_steps)) * max(0.0, seconds_per_step))


def _load(path: str) -> Any:
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def _die_with_parent(parent_pid: int) -> None:
    """Be killed when the parent dies (Linux); exit now if it is already gone."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the parent's close and finalizer remain
        pass
    if os.getppid() != parent_pid:
        os._exit(3)


def _ready(conn: multiprocessing.connection.Connection, limit: float, spin: float) -> bool:
    """``conn.poll(limit)``, polling without sleeping for the first ``spin`` seconds.

    A blocked process needs a wake-up by the scheduler when the message comes (tenths of a
    millisecond on a busy machine, as long as a few exchanges of arrays); a short busy
    poll first catches a prompt answer on a warm core, then the wait sleeps.
    """
    if spin > 0.0:
        end = time.perf_counter() + min(spin, limit)
        while time.perf_counter() < end:
            if conn.poll(0):
                return True
        limit = max(0.0, limit - spin)
    return conn.poll(None if math.isinf(limit) else limit)


def serve(conn: multiprocessing.connection.Connection, engine: str, args: tuple, kwargs: dict,
          spin: float = 0.0) -> None:
    """Child main loop: build the engine, then answer calls until ``close`` or EOF.

    ``spin`` (s): after each answer, poll that long without sleeping for the next call."""
    try:
        obj = _load(engine)(*args, **kwargs)
    except Exception as exc:  # reported to the parent, which raises it
        conn.send(("raise", type(exc).__name__, str(exc) or traceback.format_exc(limit=2)))
        conn.close()
        return
    conn.send(("ok", None))
    while True:
        try:
            _ready(conn, math.inf, spin)
            message = conn.recv()
        except EOFError:
            break
        if message[0] == "spin":
            spin = max(0.0, float(message[1]))
            conn.send(("ok", None))
            continue
        if message[0] == "close":
            try:
                if hasattr(obj, "close"):
                    obj.close()
            finally:
                conn.send(("ok", None))
            break
        _, method, margs, mkwargs = message
        try:
            result = getattr(obj, method)(*margs, **mkwargs)
        except Exception as exc:
            conn.send(("raise", type(exc).__name__, str(exc)))
            continue
        conn.send(("ok", result))
    conn.close()


def _pdeathsig() -> None:
    """In a child before ``exec``: be killed when the parent dies (Linux)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)


def _child_ranks_main(address: str) -> None:
    """Entry of each rank under ``mpirun``: rank 0 connects to the orchestrator, all serve."""
    from coupler.liggghts.mpi import Mpi

    # killed with mpirun (which is killed with the orchestrator)
    _die_with_parent(os.getppid())
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    mpi = Mpi()
    conn = None
    if mpi.rank == 0:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.connect(address)
        conn = multiprocessing.connection.Connection(sock.detach())
    try:
        serve_ranks(conn, mpi)
    finally:
        mpi.finalize()


def _outcome(mpi: Any, run: Any) -> tuple:
    """Run ``run()`` on every rank; rank 0 gets its own result or the first rank's exception."""
    try:
        result: tuple = ("ok", run())
    except Exception as exc:
        result = ("raise", type(exc).__name__, str(exc) or traceback.format_exc(limit=2))
    mine = b"" if result[0] == "ok" else pickle.dumps(result)
    parts = mpi.gather_bytes(mine)
    if parts is None:
        return result
    for rank, part in enumerate(parts):
        if part:
            failed = pickle.loads(part)
            return failed if rank == 0 else ("raise", failed[1], f"rank {rank}: {failed[2]}")
    return result


def serve_ranks(conn: multiprocessing.connection.Connection | None, mpi: Any) -> None:
    """Main loop of the ranks of an MPI worker (:class:`coupler.liggghts.mpi.Mpi` ``mpi``).

    Rank 0 (``conn`` given) receives each message of the orchestrator and broadcasts it; every
    rank then runs the same engine method (LIGGGHTS's library calls are collective), and rank 0
    answers with its own result, or with the error of the first rank that raised. An end of the
    connection closes all ranks.
    """
    root = mpi.rank == 0

    def receive() -> tuple:
        message: tuple | None = None
        if root:
            assert conn is not None
            try:
                message = conn.recv()
            except (EOFError, OSError):
                message = ("eof",)
        return pickle.loads(mpi.bcast_bytes(pickle.dumps(message) if root else None, wait=True))

    engine, args, kwargs, cwd, _spin = receive()
    if cwd is not None:
        os.chdir(cwd)
    holder: list[Any] = []
    reply = _outcome(mpi, lambda: holder.append(_load(engine)(*args, **kwargs)))
    if root:
        conn.send(reply)
    while True:
        message = receive()
        if message[0] in ("close", "eof"):
            reply = _outcome(mpi, lambda: holder[0].close() if holder and hasattr(holder[0], "close") else None)
            if root and message[0] == "close":
                conn.send(("ok", None))
            break
        if message[0] == "spin":  # the ranks do not poll: answered, ignored
            if root:
                conn.send(("ok", None))
            continue
        _, method, margs, mkwargs = message
        if not holder:
            reply = ("raise", "ExternalCodeError", "LIGGGHTS: the engine was not built")
        else:
            reply = _outcome(mpi, lambda m=method, a=margs, k=mkwargs: getattr(holder[0], m)(*a, **k))
        if root:
            conn.send(reply)
    if root:
        conn.close()


def _child_main(fd: int, parent_pid: int) -> None:
    """Entry of the child interpreter (see the module docstring)."""
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    conn = multiprocessing.connection.Connection(fd)
    engine, args, kwargs, cwd, spin = conn.recv()
    if cwd is not None:
        os.chdir(cwd)
    serve(conn, engine, args, kwargs, spin)


def _process_state(pid: int) -> str:
    """One-letter state of a process from /proc (``T`` stopped, ``Z`` zombie), ``?`` if unknown."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return "?"
    return text.rsplit(")", 1)[-1].split()[0]


def _end(process: subprocess.Popen) -> None:
    """Kill a child (a stopped one too) and reap it."""
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            process.kill()
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(5.0)


class LiggghtsWorker:
    """A LIGGGHTS engine in a child process, called like a local object.

    Parameters
    ----------
    *args, **kwargs
        Passed to the engine's constructor (for the default engine, those of
        :class:`coupler.liggghts.session.LiggghtsSession`: ``script, log_path,
        screen_path, ...``).
    engine : str
        ``"module:Class"`` of the engine built in the child (tests pass a fake).
    error_files : sequence of path
        Files searched for LIGGGHTS's error line when the child dies (default: the
        ``log_path`` and ``screen_path`` keyword arguments).
    startup_timeout : float
        Seconds to wait for the engine to be built.
    timeout : float or None
        Seconds to wait for the answer to each call; None: :func:`call_timeout` of the
        call's ``steps`` (see :meth:`call`). The start waits at least :data:`STARTUP_FLOOR`.
    cwd : str or Path, optional
        Working folder of the child (relative file names in the input resolve there).
    spin : float
        Seconds each side polls without sleeping before it blocks on the socket (this side
        while the child steps, the child after an answer), 0: block at once. See
        :data:`SPIN_SECONDS`.
    ranks : int
        MPI ranks of LIGGGHTS (``coupling.dem_ranks``). Above 1 the child is ``mpirun -np N``
        (loopback-only, :func:`coupler.foam.runner.mpirun_prefix`) and every rank builds the
        engine; rank 0 talks to this side (:func:`serve_ranks`).

    Examples
    --------
    >>> with LiggghtsWorker(script, log_path=log, screen_path=screen, ...) as dem:  # doctest: +SKIP
    ...     dem.call("advance", 100, steps=100)
    """

    def __init__(
        self,
        *args: Any,
        engine: str = _ENGINE,
        error_files: tuple[str | Path, ...] | None = None,
        startup_timeout: float = 600.0,
        timeout: float | None = None,
        cwd: str | Path | None = None,
        spin: float = SPIN_SECONDS,
        ranks: int = 1,
        **kwargs: Any,
    ) -> None:
        if error_files is None:
            error_files = tuple(kwargs[k] for k in ("screen_path", "log_path") if k in kwargs)
        self._error_files = tuple(error_files)
        self.timeout = timeout
        #: Longest measured wall time per DEM step (s), from the start and the calls with steps.
        self.seconds_per_step = 0.0
        self.ranks = int(ranks)
        paths = [p for p in sys.path if p]
        self._closed = False
        started = time.perf_counter()
        if self.ranks > 1:
            self._start_ranks(paths, startup_timeout if timeout is None else max(timeout, STARTUP_FLOOR),
                              None if cwd is None else str(cwd))
        else:
            self._start_serial(paths)
        self.spin = float(spin)
        self._send((engine, args, kwargs, None if cwd is None else str(cwd), self.spin))
        self._answer(startup_timeout if timeout is None else max(timeout, STARTUP_FLOOR), "starting")
        # the start ran LIGGGHTS's first (setup) step: an upper bound of a step's time
        self.seconds_per_step = time.perf_counter() - started

    def _start_serial(self, paths: list[str]) -> None:
        parent, child = socket.socketpair()
        command = [sys.executable, "-c", _CHILD, json.dumps(paths), str(child.fileno()), str(os.getpid())]
        try:
            self._process = subprocess.Popen(command, pass_fds=(child.fileno(),), stdin=subprocess.DEVNULL,
                                             close_fds=True)
        except OSError as exc:
            parent.close()
            raise ExternalCodeError(f"LIGGGHTS worker: cannot start {sys.executable} ({exc.strerror})") from None
        finally:
            child.close()
        self._conn = multiprocessing.connection.Connection(parent.detach())
        # a forgotten worker is killed when this object goes or the interpreter exits
        self._finalizer = weakref.finalize(self, _end, self._process)

    def _start_ranks(self, paths: list[str], limit: float, cwd: str | None) -> None:
        """``mpirun -np N python -c ...``: rank 0 connects back over a Unix socket (Open MPI does not
        pass other file descriptors to its ranks). mpirun's output goes to ``cwd/mpirun.log``."""
        from coupler.foam.runner import mpirun_prefix

        folder = tempfile.mkdtemp(prefix="coupler-liggghts-")
        address = os.path.join(folder, "worker.sock")
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            listener.bind(address)
            listener.listen(1)
            command = [*mpirun_prefix(self.ranks, dict(os.environ)), sys.executable, "-c", _CHILD_RANKS,
                       json.dumps(paths), address]
            # mpirun's own messages (an aborted job's banner) go to a file, not the user's terminal
            output = open(os.path.join(cwd, "mpirun.log") if cwd is not None else os.devnull, "wb")  # noqa: SIM115
            try:
                # its own session (a Ctrl-C reaches the orchestrator only); killed with its parent
                self._process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=output, stderr=output,
                                                 close_fds=True, start_new_session=True, preexec_fn=_pdeathsig)
            except OSError as exc:
                raise ExternalCodeError(f"LIGGGHTS worker: cannot start mpirun ({exc.strerror})") from None
            finally:
                output.close()
            self._finalizer = weakref.finalize(self, _end, self._process)
            end = time.perf_counter() + limit
            listener.settimeout(0.2)
            while True:
                try:
                    accepted, _ = listener.accept()
                    break
                except TimeoutError:
                    if self._process.poll() is not None:
                        self._conn = None
                        raise self._died() from None
                    if time.perf_counter() > end:
                        self._kill()
                        raise ExternalCodeError(f"LIGGGHTS worker: mpirun's rank 0 did not connect within "
                                                f"{limit:g} s{self._where()}") from None
            accepted.setblocking(True)
            self._conn = multiprocessing.connection.Connection(accepted.detach())
        finally:
            listener.close()
            with contextlib.suppress(OSError):
                os.unlink(address)
            with contextlib.suppress(OSError):
                os.rmdir(folder)

    @property
    def pid(self) -> int:
        """Process id of the child."""
        return self._process.pid

    @property
    def alive(self) -> bool:
        """True while the child process runs."""
        return self._process.poll() is None

    @property
    def exitcode(self) -> int | None:
        return self._process.poll()

    def _kill(self) -> None:
        _end(self._process)

    def _where(self) -> str:
        return f" (log: {self._error_files[-1]})" if self._error_files else ""

    def _died(self) -> ExternalCodeError:
        try:
            self._process.wait(10.0)
        except subprocess.TimeoutExpired:
            self._kill()
        self._closed = True
        message = last_error(*self._error_files)
        code = self._process.returncode
        if message is None:
            message = f"worker process ended with exit code {code} without an ERROR line"
        return ExternalCodeError(f"LIGGGHTS: {message}{self._where()}")

    def _silent(self, limit: float, doing: str) -> ExternalCodeError:
        state = _process_state(self._process.pid)
        how = "is stopped (SIGSTOP)" if state in ("T", "t") else "did not answer"
        pid = self._process.pid
        self._kill()
        self._closed = True
        self._conn.close()
        return ExternalCodeError(
            f"LIGGGHTS worker (pid {pid}) {how} within {limit:g} s while {doing}; it was killed "
            f"(coupling.timeout){self._where()}"
        )

    def _send(self, message: tuple) -> None:
        try:
            self._conn.send(message)
        except (BrokenPipeError, ConnectionResetError, OSError):
            raise self._died() from None

    def _answer(self, limit: float, doing: str, spin: float = 0.0) -> Any:
        try:
            ready = _ready(self._conn, limit, spin)
        except (EOFError, OSError):
            raise self._died() from None
        if not ready:
            raise self._silent(limit, doing)
        try:
            reply = self._conn.recv()
        except (EOFError, ConnectionResetError, OSError):
            raise self._died() from None
        if reply[0] == "ok":
            return reply[1]
        _, kind, message = reply
        if kind in ("ExternalCodeError", "CaseError", "CouplerError"):
            raise ExternalCodeError(message) if kind == "ExternalCodeError" else CouplerError(message)
        raise CouplerError(f"LIGGGHTS worker: {kind}: {message}")

    def set_child_spin(self, seconds: float) -> None:
        """Let the child poll ``seconds`` without sleeping after each answer (this side unchanged).

        A coupling step's next call then finds the child awake when it comes within that time;
        the child burns the rest of the spin on its core when it does not."""
        if self._closed:
            raise ExternalCodeError("LIGGGHTS worker is closed")
        self._send(("spin", float(seconds)))
        self._answer(TIMEOUT_FLOOR, "setting its spin")

    def call(self, method: str, *args: Any, steps: int = 0, **kwargs: Any) -> Any:
        """Call ``method`` of the engine in the child and return its result.

        Parameters
        ----------
        method : str
            Engine method.
        *args, **kwargs
            Its arguments.
        steps : int
            DEM steps the call runs: sizes the automatic timeout and the measured time per step.
        """
        if self._closed:
            raise ExternalCodeError("LIGGGHTS worker is closed")
        limit = self.timeout if self.timeout is not None else call_timeout(steps, self.seconds_per_step)
        started = time.perf_counter()
        self._send(("call", method, args, kwargs))
        # while LIGGGHTS steps, poll a little longer than one step before sleeping
        spin = self.spin if steps <= 0 else min(4.0 * self.spin + 2.0 * steps * self.seconds_per_step, 0.005)
        try:
            result = self._answer(limit, f"running '{method}'", spin if self.spin > 0.0 else 0.0)
        except KeyboardInterrupt:
            # Ctrl-C while LIGGGHTS works: end it now, not at interpreter exit
            self._kill()
            self._closed = True
            raise
        if steps > 0:
            elapsed = time.perf_counter() - started
            per_step = elapsed / steps
            if math.isfinite(per_step):
                self.seconds_per_step = max(self.seconds_per_step, per_step) if self._calls_timed else per_step
                self._calls_timed = True
        return result

    _calls_timed = False

    def close(self) -> None:
        """Close the engine and end the child (idempotent)."""
        if self._closed:
            self._finalizer()
            return
        self._closed = True
        try:
            self._conn.send(("close",))
            if self._conn.poll(30.0):
                self._conn.recv()
        except (BrokenPipeError, EOFError, OSError):
            pass
        with contextlib.suppress(subprocess.TimeoutExpired):
            self._process.wait(30.0)
        self._finalizer()
        self._conn.close()

    def __enter__(self) -> LiggghtsWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
