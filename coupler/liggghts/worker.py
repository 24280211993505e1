"""The LIGGGHTS worker process: isolates the library from the orchestrator.

LIGGGHTS calls ``MPI_Abort`` on any error, which ends the process that loaded it. The
orchestrator therefore never loads ``libliggghts.so`` itself: :class:`LiggghtsWorker`
starts a child process (``multiprocessing``, spawn) that builds the engine (by default
:class:`coupler.liggghts.session.LiggghtsSession`) and serves method calls over a
pipe. When the child dies, the parent raises :class:`coupler.errors.ExternalCodeError`
with LIGGGHTS's own error line from its screen/log file, and stays alive; everything it
wrote before (results, logs) is kept.

Protocol (pickled tuples over a ``multiprocessing.Pipe``):
``("call", method, args, kwargs)`` -> ``("ok", result)`` or ``("raise", type_name, message)``;
``("close",)`` -> ``("ok", None)`` and the child exits.
"""

from __future__ import annotations

import importlib
import multiprocessing
import multiprocessing.connection
import traceback
from pathlib import Path
from typing import Any

from coupler.errors import CouplerError, ExternalCodeError
from coupler.liggghts.library import last_error

__all__ = ["LiggghtsWorker", "serve"]

_ENGINE = "coupler.liggghts.session:LiggghtsSession"


def _load(path: str) -> Any:
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def serve(conn: multiprocessing.connection.Connection, engine: str, args: tuple, kwargs: dict) -> None:
    """Child main loop: build the engine, then answer calls until ``close`` or EOF."""
    try:
        obj = _load(engine)(*args, **kwargs)
    except Exception as exc:  # reported to the parent, which raises it
        conn.send(("raise", type(exc).__name__, str(exc) or traceback.format_exc(limit=2)))
        conn.close()
        return
    conn.send(("ok", None))
    while True:
        try:
            message = conn.recv()
        except EOFError:
            break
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

    Examples
    --------
    >>> with LiggghtsWorker(script, log_path=log, screen_path=screen, ...) as dem:  # doctest: +SKIP
    ...     dem.call("advance", 100)
    """

    def __init__(
        self,
        *args: Any,
        engine: str = _ENGINE,
        error_files: tuple[str | Path, ...] | None = None,
        startup_timeout: float = 600.0,
        **kwargs: Any,
    ) -> None:
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        if error_files is None:
            error_files = tuple(kwargs[k] for k in ("screen_path", "log_path") if k in kwargs)
        self._error_files = tuple(error_files)
        self._process = context.Process(target=serve, args=(child, engine, args, kwargs), daemon=True)
        self._process.start()
        child.close()
        self._closed = False
        if not self._conn.poll(startup_timeout):
            self._kill()
            raise ExternalCodeError(f"LIGGGHTS worker did not start within {startup_timeout:g} s")
        self._answer()

    @property
    def alive(self) -> bool:
        """True while the child process runs."""
        return self._process.is_alive()

    @property
    def exitcode(self) -> int | None:
        return self._process.exitcode

    def _kill(self) -> None:
        if self._process.is_alive():
            self._process.kill()
        self._process.join(5.0)

    def _died(self) -> ExternalCodeError:
        self._process.join(10.0)
        self._closed = True
        message = last_error(*self._error_files)
        code = self._process.exitcode
        where = f" (log: {self._error_files[-1]})" if self._error_files else ""
        if message is None:
            message = f"worker process ended with exit code {code} without an ERROR line"
        return ExternalCodeError(f"LIGGGHTS: {message}{where}")

    def _answer(self) -> Any:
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

    def call(self, method: str, *args: Any, **kwargs: Any) -> Any:
        """Call ``method`` of the engine in the child and return its result."""
        if self._closed:
            raise ExternalCodeError("LIGGGHTS worker is closed")
        try:
            self._conn.send(("call", method, args, kwargs))
        except (BrokenPipeError, OSError):
            raise self._died() from None
        return self._answer()

    def close(self) -> None:
        """Close the engine and end the child (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._conn.send(("close",))
            if self._conn.poll(30.0):
                self._conn.recv()
        except (BrokenPipeError, EOFError, OSError):
            pass
        self._process.join(30.0)
        self._kill()
        self._conn.close()

    def __enter__(self) -> LiggghtsWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
