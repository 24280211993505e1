"""Python end of the per-time-step exchange with OpenFOAM (the ``couplerExchange`` plugin).

OpenFOAM, running a stock solver with ``libcouplerFoam.so`` loaded, connects to this end
(one connection per MPI rank), sends its cell centres and volumes once, then after every time
step sends the fluid state (``p``, ``U``, ``rho`` and the force density
``f = -grad p + div(2 mu_eff S)``, the integrand of the fluid force on a grain, Eq. (A.3.43))
and blocks until this end answers with the solid volume fraction ``alpha.solid`` and the
rigid solid velocity ``Us`` of every cell (the fields of the mass-weighted reset, Eq. (A.3.70)),
or with a stop command (OpenFOAM then writes and ends).

Transports
----------
``unix``  a Unix stream socket ``<folder>/coupler.sock`` (fastest);
``tcp``   TCP on 127.0.0.1 only, an ephemeral port chosen here;
``file``  message files in ``<folder>/exchange`` (header and meta only when the arrays go
          through shared memory, the default): written as ``*.tmp`` then renamed; each
          side sleeps on an inotify watch of the folder and is woken by the peer's rename
          (re-checked every 2 ms for file systems that send no events, such as NFS; plain
          polling, 20 us then 1 ms, where inotify is missing). Polling alone cost about
          0.5 ms per message once a wait passed 10 ms (measured at 20k cells: exchange
          2.4 ms against 1.3 ms over the Unix socket).

Wire format (little endian): a 24-byte header ``uint32 magic 0x52504C43, uint32 type,
uint64 payload bytes, uint64 meta bytes``, the meta text (``key value`` words) and raw arrays.
OpenFOAM sends HELLO (with the run's token: a connection without it is dropped), STATE, END,
WRITTEN and FIELDS_DATA; this end sends SOLID (meta ``deltaT``: the next step, which OpenFOAM
applies with ``Time::setDeltaT``), STOP, WRITE (:meth:`FoamExchange.request_write`, a
checkpoint) and FIELDS (:meth:`FoamExchange.request_fields`, the cell fields of output times).
Every wait is bounded by ``timeout``: a dead or silent OpenFOAM raises
:class:`coupler.errors.ExternalCodeError` here, and a dead or silent Python end makes
OpenFOAM stop with a FatalError (non-zero exit status).

Typical use (the coupled loop drives it)::

    with FoamExchange("unix", run_dir, n_ranks=1, timeout=30) as ex:
        entries = ex.function_object(plugin)   # -> controlDict "functions" entry
        ...write the case, start the solver as `proc`...
        ex.attach(proc, log_path)
        geometry = ex.accept()
        ex.send_solid(alpha, us)               # solid for step 1
        while (state := ex.receive()) is not None:
            ...use state.fields["forceDensity"]...
            ex.send_solid(alpha, us)           # or ex.stop()
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import math
import mmap
import os
import re
import secrets
import select
import selectors
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.errors import CouplerError, ExternalCodeError
from coupler.foam.dictionary import Quoted, quote

__all__ = [
    "DEFAULT_FIELDS",
    "TRANSPORTS",
    "FoamExchange",
    "FoamGeometry",
    "FoamState",
    "foam_exit_error",
]

TRANSPORTS: tuple[str, ...] = ("unix", "tcp", "file")
DEFAULT_FIELDS: tuple[str, ...] = ("p", "U", "rho", "forceDensity")

_MAGIC = 0x52504C43
_HEADER = struct.Struct("<IIQQ")
HELLO, STATE, END, WRITTEN, FIELDS_DATA = 1, 2, 3, 4, 5
SOLID, STOP, WRITE, FIELDS = 10, 11, 12, 13
_FATAL = re.compile(r"--> FOAM FATAL (?:IO )?ERROR:?\s*(.*)")


@dataclass(frozen=True)
class FoamGeometry:
    """Cells of the OpenFOAM mesh, assembled over ranks in global cell order.

    Attributes
    ----------
    centres : ndarray (N, 3)
        Cell centres [m].
    volumes : ndarray (N,)
        Cell volumes [m3].
    n_ranks : int
        MPI ranks of the solver (connections).
    field_widths : dict
        Field name -> components (1 or 3), in the order OpenFOAM sends them.
    pids : tuple of int
        Process id of each rank.
    start_time : float
        OpenFOAM's time when it connected [s] (the start time, or a restart's time folder).
    """

    centres: npt.NDArray[np.float64]
    volumes: npt.NDArray[np.float64]
    n_ranks: int
    field_widths: dict[str, int]
    pids: tuple[int, ...]
    start_time: float = 0.0

    @property
    def n_cells(self) -> int:
        return int(self.volumes.shape[0])


@dataclass(frozen=True)
class FoamState:
    """Fluid state after one OpenFOAM time step (global cell order).

    Attributes
    ----------
    time : float
        Simulated time at the end of the step [s].
    delta_t : float
        Step just taken [s].
    time_index : int
        OpenFOAM's time index.
    fields : dict
        Name -> array (N,) or (N, 3): ``p`` [Pa, or m2/s2 for pimpleFoam's kinematic p],
        ``U`` [m/s], ``rho`` [kg/m3], ``forceDensity`` [N/m3] (Eq. (A.3.43) integrand,
        computed only where alpha.solid > 0 in the step just taken, zero elsewhere).
    step_seconds : float
        Wall time of the solver step (slowest rank) [s].
    exchange_seconds : float
        Wall time OpenFOAM spent in the previous exchange (slowest rank) [s].
    wait_seconds : float
        Part of it spent waiting for this end's reply (its work and the wake-ups) [s].
    send_seconds : float
        Part of it spent sending the state (blocks while this end is not scheduled to read) [s].
    nut_max : float
        Largest LES eddy viscosity of the mesh [m2/s] (0 without a ``nut`` field).
    """

    time: float
    delta_t: float
    time_index: int
    fields: dict[str, npt.NDArray[np.float64]]
    step_seconds: float
    exchange_seconds: float
    wait_seconds: float = 0.0
    send_seconds: float = 0.0
    nut_max: float = 0.0


@dataclass
class _Rank:
    rank: int
    n_cells: int
    cells: npt.NDArray[np.int64]
    pid: int
    sock: socket.socket | None = None
    send_seq: int = 0
    recv_seq: int = 0
    buffers: dict[str, Any] = field(default_factory=dict)


def _parse_meta(text: str) -> dict[str, str]:
    words = text.split()
    out: dict[str, str] = {}
    i = 0
    while i < len(words):
        key = words[i]
        if key == "fields":
            out["fields"] = " ".join(words[i + 1:])
            break
        out[key] = words[i + 1] if i + 1 < len(words) else ""
        i += 2
    return out


def foam_exit_error(process: subprocess.Popen[Any], log_path: Path | None) -> ExternalCodeError:
    """One-line error for an OpenFOAM process that ended: status and its FatalError text.

    Parameters
    ----------
    process : subprocess.Popen
        The ended solver process.
    log_path : pathlib.Path or None
        Its log (stdout + stderr); the first FOAM FATAL ERROR paragraph is quoted.

    Returns
    -------
    ExternalCodeError
        To be raised by the caller.
    """
    status = process.poll()
    detail = ""
    if log_path is not None and Path(log_path).is_file():
        lines = Path(log_path).read_text(errors="replace").splitlines()
        for i, line in enumerate(lines):
            if _FATAL.search(line):
                chunk = [ln.strip() for ln in lines[i + 1:i + 6]
                         if ln.strip() and not ln.strip().startswith(("From ", "in file "))]
                detail = " ".join(chunk[:2])
                break
        if not detail:
            tail = [ln.strip() for ln in lines[-3:] if ln.strip()]
            detail = " | ".join(tail)
    where = f" (log {log_path})" if log_path else ""
    if status is not None and status < 0:
        with contextlib.suppress(ValueError):
            where = f" (killed by {signal.Signals(-status).name}){where}"
    return ExternalCodeError(f"OpenFOAM exited with status {status}{where}: {detail or 'no error text'}")


class FoamExchange:
    """Listening end of the OpenFOAM exchange for one run.

    Parameters
    ----------
    transport : {"unix", "tcp", "file"}
        How messages travel (see the module notes).
    folder : str or pathlib.Path
        Run folder: holds the socket (``coupler.sock``) or the message folder (``exchange``).
    n_ranks : int
        MPI ranks of the solver; one connection each.
    timeout : float
        Longest wait for OpenFOAM [s]; also written into the function object, so that a dead
        Python end stops OpenFOAM after the same time.
    fields : sequence of str
        What OpenFOAM sends each step (``p`` or ``p_rgh``, ``U``, ``rho``, ``forceDensity``,
        or any volScalarField / volVectorField of the solver).
    shared_memory : bool
        The state's arrays travel through a mapped file in ``/dev/shm`` and the socket or the
        message file carries the header and meta alone, so this end wakes once per step
        (measured: OpenFOAM's send of 0.8 MB otherwise blocks for 3-10 ms whenever this process
        waits for a CPU; the file transport otherwise writes, reads and deletes that much per
        step). Needs every OpenFOAM rank on this machine: turn it off for a file transport
        through a folder that ranks on other hosts share.
    """

    def __init__(
        self,
        transport: str,
        folder: str | os.PathLike[str],
        n_ranks: int = 1,
        timeout: float = 30.0,
        fields: Sequence[str] = DEFAULT_FIELDS,
        shared_memory: bool = True,
        output_fields: Sequence[str] = (),
        token: str | None = None,
    ) -> None:
        if transport not in TRANSPORTS:
            raise CouplerError(f"coupling.transport: unknown transport {transport!r}; valid: {', '.join(TRANSPORTS)}")
        if n_ranks < 1:
            raise CouplerError(f"coupling.ranks: must be >= 1, got {n_ranks}")
        if not timeout > 0:
            raise CouplerError(f"exchange timeout: must be > 0 s, got {timeout}")
        self.transport = transport
        self.folder = Path(folder).resolve()
        self.n_ranks = int(n_ranks)
        self.timeout = float(timeout)
        self.fields = tuple(fields)
        self.output_fields = tuple(output_fields)
        # an OpenFOAM word: a letter first (a leading digit would read as a number)
        self.token = "k" + secrets.token_hex(16) if token is None else str(token)
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", self.token):
            raise CouplerError("exchange token: a letter, then letters, digits and _ only")
        self.rejected = 0
        self._process: subprocess.Popen[Any] | None = None
        self._log: Path | None = None
        self._log_watch = False
        self._log_size = -1
        self._log_grew_at = 0.0
        self._ranks: list[_Rank] = []
        self._geometry: FoamGeometry | None = None
        self._sparse: set[str] = set()
        self._listener: socket.socket | None = None
        self._watch: _FolderWatch | None = None
        self.port = 0
        self.folder.mkdir(parents=True, exist_ok=True)
        self.shared_memory_prefix: str | None = None
        if shared_memory:
            shm_root = Path("/dev/shm") if Path("/dev/shm").is_dir() else self.folder
            self.shared_memory_prefix = str(shm_root / f"coupler_{os.getpid()}_{id(self):x}")
        if transport == "unix":
            self.address = str(self.folder / "coupler.sock")
            if len(self.address) > 100:
                raise CouplerError(f"{self.address}: socket path longer than 100 characters; use a shorter run folder")
            if os.path.exists(self.address):
                os.unlink(self.address)
            self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self._listener.bind(self.address)
            self._listener.listen(self.n_ranks)
        elif transport == "tcp":
            self.address = "127.0.0.1"
            self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._listener.bind(("127.0.0.1", 0))
            self._listener.listen(self.n_ranks)
            self.port = int(self._listener.getsockname()[1])
        else:
            exchange_dir = self.folder / "exchange"
            exchange_dir.mkdir(exist_ok=True)
            for stale in exchange_dir.glob("*.msg*"):
                stale.unlink()
            self.address = str(exchange_dir)
            self._watch = _FolderWatch(exchange_dir)

    # -- set-up ------------------------------------------------------------------------------

    def function_object(self, plugin: str | os.PathLike[str], peer_pid: int | None = None) -> dict[str, Any]:
        """The ``couplerExchange`` entry for ``controlDict``'s ``functions`` dictionary.

        Parameters
        ----------
        plugin : path
            Absolute path of ``libcouplerFoam.so``.
        peer_pid : int, optional
            Process OpenFOAM watches in file mode (default: this process).

        Returns
        -------
        dict
            Keyword -> value, in the form :mod:`coupler.foam.dictionary` writes
            (paths as :class:`~coupler.foam.dictionary.Quoted`).
        """
        return {
            "type": "couplerExchange",
            "libs": [Quoted(str(Path(plugin).resolve()))],
            "transport": self.transport,
            "address": Quoted(self.address),
            "port": self.port,
            "timeout": self.timeout,
            "peerPid": os.getpid() if peer_pid is None else int(peer_pid),
            "fields": list(self.fields),
            **({"outputFields": list(self.output_fields)} if self.output_fields else {}),
            "token": self.token,
            **({"sharedMemory": Quoted(self.shared_memory_prefix)} if self.shared_memory_prefix else {}),
        }

    def function_object_text(self, plugin: str | os.PathLike[str], peer_pid: int | None = None,
                             name: str = "coupler") -> str:
        """The same entry as OpenFOAM dictionary text (for hand-written controlDicts)."""
        def text(value: Any) -> str:
            if isinstance(value, list):
                return "(" + " ".join(text(v) for v in value) + ")"
            return quote(value) if isinstance(value, Quoted) else str(value)

        body = [f"        {key} {text(value)};" for key, value in self.function_object(plugin, peer_pid).items()]
        return f"    {name}\n    {{\n" + "\n".join(body) + "\n    }\n"

    def attach(self, process: subprocess.Popen[Any] | None, log_path: str | os.PathLike[str] | None = None) -> None:
        """Watch the solver process: its end is reported while this end waits."""
        self._process = process
        self._log = Path(log_path) if log_path is not None else None

    def watch_log(self, on: bool) -> None:
        """While on, a solver log that grew within the timeout keeps a wait alive.

        For waits that span many OpenFOAM steps (``send_solid(..., until=t)``): the solver
        writes its log every step, so a log silent for ``timeout`` seconds means a dead, hung
        or stopped solver (SIGSTOP), reported as silence.
        """
        self._log_watch = bool(on) and self._log is not None
        self._log_size = -1
        self._log_grew_at = time.monotonic()

    def _deadline_passed(self, deadline: float) -> bool:
        """The wait's deadline passed, and (when the log is watched) the log did not grow within the timeout."""
        now = time.monotonic()
        if self._log_watch and self._log is not None:
            try:
                size = self._log.stat().st_size
            except OSError:
                size = -1
            if size != self._log_size:
                self._log_size, self._log_grew_at = size, now
            return now - self._log_grew_at > self.timeout
        return now > deadline

    # -- waiting ------------------------------------------------------------------------------

    def _check_process(self) -> None:
        if self._process is not None and self._process.poll() is not None:
            raise foam_exit_error(self._process, self._log)
        for rank in self._ranks:
            if rank.pid > 0 and self._process is None and not _pid_alive(rank.pid):
                raise ExternalCodeError(f"OpenFOAM rank {rank.rank} (pid {rank.pid}) is gone")

    def _silent(self, what: str) -> ExternalCodeError:
        return ExternalCodeError(f"OpenFOAM silent for {self.timeout:g} s while coupler waited for {what} "
                                 f"(exchange timeout)")

    def _recv_exact(self, sock: socket.socket, n: int, what: str) -> memoryview:
        buf = bytearray(n)
        view = memoryview(buf)
        got = 0
        deadline = time.monotonic() + self.timeout
        sock.settimeout(0.2)
        while got < n:
            try:
                k = sock.recv_into(view[got:], n - got)
            except TimeoutError:
                self._check_process()
                if self._deadline_passed(deadline):
                    raise self._silent(what) from None
                continue
            except ConnectionResetError:
                k = 0
            if k == 0:
                self._check_process()
                if self._process is not None:
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        self._process.wait(timeout=min(5.0, self.timeout))
                    self._check_process()
                raise ExternalCodeError(f"OpenFOAM closed the exchange connection while coupler waited for {what}")
            got += k
            deadline = time.monotonic() + self.timeout
        return view

    def _receive_message(self, rank: _Rank, what: str) -> tuple[int, dict[str, str], memoryview]:
        if self.transport == "file":
            name = Path(self.address) / f"to_py.{rank.rank}.{rank.recv_seq}.msg"
            start = time.monotonic()
            spins = 0
            while True:
                try:
                    data = memoryview(name.read_bytes())
                    break
                except FileNotFoundError:
                    waited = time.monotonic() - start
                    spins += 1
                    if spins % 64 == 0:
                        self._check_process()
                    if waited > self.timeout and self._deadline_passed(start + self.timeout):
                        self._check_process()
                        raise self._silent(what) from None
                    if self._watch is not None and self._watch.active:
                        self._watch.wait(2e-3)
                    else:
                        time.sleep(2e-5 if waited < 0.01 else 1e-3)
            name.unlink()
            header = data[:_HEADER.size]
            body = data[_HEADER.size:]
        else:
            assert rank.sock is not None
            header = self._recv_exact(rank.sock, _HEADER.size, what)
            body = None
        magic, mtype, payload, meta_len = _HEADER.unpack(header)
        if magic != _MAGIC or meta_len + 8 > payload:
            raise ExternalCodeError(f"OpenFOAM rank {rank.rank}: malformed exchange message (protocol mismatch)")
        if body is None:
            assert rank.sock is not None
            body = self._recv_exact(rank.sock, payload - 8, what)
        elif len(body) != payload - 8:
            raise ExternalCodeError(f"OpenFOAM rank {rank.rank}: truncated exchange message")
        rank.recv_seq += 1
        try:
            meta = _parse_meta(bytes(body[:meta_len]).decode())
        except UnicodeDecodeError:
            raise ExternalCodeError(f"OpenFOAM rank {rank.rank}: malformed exchange message (meta is not "
                                    "text)") from None
        return mtype, meta, body[meta_len:]

    def _send_message(self, rank: _Rank, mtype: int, parts: Sequence[bytes | memoryview], meta: str = "") -> None:
        meta_bytes = meta.encode()
        parts = [meta_bytes, *parts] if meta_bytes else list(parts)
        payload = 8 + sum(memoryview(p).nbytes for p in parts)
        header = _HEADER.pack(_MAGIC, mtype, payload, len(meta_bytes))
        if self.transport == "file":
            final = Path(self.address) / f"to_of.{rank.rank}.{rank.send_seq}.msg"
            tmp = final.with_name(final.name + ".tmp")
            with open(tmp, "wb") as handle:
                handle.write(header)
                for part in parts:
                    handle.write(part)
            os.replace(tmp, final)
        else:
            assert rank.sock is not None
            try:
                self._send_gathered(rank.sock, [memoryview(header), *(memoryview(p).cast("B") for p in parts)])
            except (BrokenPipeError, ConnectionResetError):
                self._check_process()
                raise ExternalCodeError("OpenFOAM closed the exchange connection while coupler sent to it") from None
        rank.send_seq += 1

    @staticmethod
    def _send_gathered(sock: socket.socket, views: list[memoryview]) -> None:
        """Send all parts with as few system calls as possible (the peer wakes once)."""
        views = [v for v in views if v.nbytes]
        while views:
            sent = sock.sendmsg(views)
            while views and sent >= views[0].nbytes:
                sent -= views[0].nbytes
                views.pop(0)
            if views and sent:
                views[0] = views[0][sent:]

    # -- protocol ------------------------------------------------------------------------------

    def accept(self) -> FoamGeometry:
        """Wait for every rank's HELLO; return the assembled mesh geometry.

        Raises
        ------
        ExternalCodeError
            If OpenFOAM ends or stays silent for ``timeout`` seconds first.
        """
        hellos: dict[int, tuple[_Rank, dict[str, str], memoryview]] = {}
        if self.transport == "file":
            for r in range(self.n_ranks):
                rank = _Rank(rank=r, n_cells=0, cells=np.zeros(0, np.int64), pid=0)
                mtype, meta, data = self._receive_message(rank, "its first message (HELLO)")
                hellos[r] = (rank, meta, data) if mtype == HELLO else self._protocol(mtype, HELLO)
                if not secrets.compare_digest(meta.get("token", ""), self.token):
                    raise ExternalCodeError(f"{self.address}: HELLO of rank {r} without this run's token "
                                            "(another process writes into the exchange folder)")
        else:
            assert self._listener is not None
            selector = selectors.DefaultSelector()
            selector.register(self._listener, selectors.EVENT_READ)
            deadline = time.monotonic() + self.timeout
            while len(hellos) < self.n_ranks:
                if not selector.select(timeout=0.2):
                    self._check_process()
                    if time.monotonic() > deadline:
                        raise self._silent(f"{self.n_ranks - len(hellos)} rank(s) to connect")
                    continue
                conn, _ = self._listener.accept()
                for option in (socket.SO_SNDBUF, socket.SO_RCVBUF):
                    conn.setsockopt(socket.SOL_SOCKET, option, 32 << 20)  # capped by the system limit
                if self.transport == "tcp":
                    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                rank = _Rank(rank=-1, n_cells=0, cells=np.zeros(0, np.int64), pid=0, sock=conn)
                why = ""
                try:
                    mtype, meta, data = self._receive_message(rank, "HELLO")
                    r = int(meta.get("rank", "-1"))
                    if mtype != HELLO:
                        why = f"its first message is not a HELLO (type {mtype})"
                    elif not secrets.compare_digest(meta.get("token", ""), self.token):
                        why = "its HELLO does not carry this run's token"
                    elif not 0 <= r < self.n_ranks or r in hellos:
                        why = f"its HELLO names rank {r}, not an expected one"
                except (ExternalCodeError, ValueError, UnicodeDecodeError):
                    self._check_process()
                    why = "its message is garbled or truncated"
                if why:
                    # not OpenFOAM: one line, drop it, wait on for the real ranks
                    conn.close()
                    self.rejected += 1
                    print(f"coupler: warning: dropped a connection to the exchange {self.address}: {why}",
                          file=sys.stderr)
                    continue
                rank.rank = r
                hellos[rank.rank] = (rank, meta, data)
            selector.close()
        n_global = int(next(iter(hellos.values()))[1]["nGlobalCells"])
        centres = np.full((n_global, 3), np.nan)
        volumes = np.full(n_global, np.nan)
        widths: dict[str, int] = {}
        pids = []
        self._ranks = []
        for r in range(self.n_ranks):
            if r not in hellos:
                raise ExternalCodeError(f"OpenFOAM rank {r} did not connect")
            rank, meta, data = hellos[r]
            if int(meta.get("nProcs", -1)) != self.n_ranks:
                raise ExternalCodeError(f"OpenFOAM runs on {meta.get('nProcs')} ranks, coupler expected {self.n_ranks}")
            n = int(meta["nCells"])
            arr = np.frombuffer(data, dtype=np.uint8)
            c = arr[:24 * n].view(np.float64).reshape(n, 3)
            v = arr[24 * n:32 * n].view(np.float64)
            cells = arr[32 * n:40 * n].view(np.int64).copy()
            centres[cells] = c
            volumes[cells] = v
            rank.n_cells, rank.cells, rank.pid = n, cells, int(meta.get("pid", 0))
            if "shm" in meta:
                with open(meta["shm"], "rb") as handle:
                    rank.buffers["shm"] = mmap.mmap(handle.fileno(), int(meta["shmBytes"]), access=mmap.ACCESS_READ)
                os.unlink(meta["shm"])  # both ends hold their mapping; nothing is left behind
            widths = {w.split(":")[0]: w.split(":")[1] for w in meta.get("fields", "").split()}
            pids.append(rank.pid)
            self._ranks.append(rank)
        if np.isnan(volumes).any():
            raise ExternalCodeError("OpenFOAM ranks did not cover every cell (cellProcAddressing mismatch)")
        self._sparse = {name for name, w in widths.items() if w.endswith("s")}
        self._geometry = FoamGeometry(centres=centres, volumes=volumes, n_ranks=self.n_ranks,
                                      field_widths={name: int(w.rstrip("s")) for name, w in widths.items()},
                                      pids=tuple(pids),
                                      start_time=float(hellos[0][1].get("time", "0") or 0.0))
        return self._geometry

    @staticmethod
    def _protocol(got: int, expected: int) -> Any:
        raise ExternalCodeError(f"OpenFOAM sent message type {got}, coupler expected {expected}")

    def send_solid(self, alpha: npt.ArrayLike, solid_velocity: npt.ArrayLike,
                   solid_density: npt.ArrayLike | None = None, solid_limit: npt.ArrayLike | None = None,
                   delta_t: float | None = None, until: float | None = None) -> None:
        """Send the solid of the next step to every rank.

        Parameters
        ----------
        alpha : array (N,)
            Solid volume fraction of each cell [-], in [0, 1].
        solid_velocity : array (N, 3)
            Rigid solid velocity in each cell [m/s] (u_s = v_G + omega x (x - x_G), Eq. (A.3.61)).
        solid_density : array (N,), optional
            Density of the grain in each solid cell [kg/m3] (grains of several densities): the
            reset (Eq. (A.3.70)) weights with it instead of the fvOption's ``rhoSolid``. Read
            only where alpha > 0, where it must be > 0.
        solid_limit : array (N,), optional
            1 where the reset is the limit ``U = Us``, 0 where it is the blend of Eq. (A.3.70)
            (read where alpha > 0; the fvOption must run with ``reset field``).
        delta_t : float, optional
            Size of the next step [s]: OpenFOAM applies it with ``Time::setDeltaT`` before the
            step (the case must run with ``adjustTimeStep no``). None keeps OpenFOAM's step.
            With ``until``: the fixed step of the stepping to ``until``.
        until : float, optional
            Let OpenFOAM step on its own to this time [s] without exchanging (its adaptive
            Courant step, or ``delta_t`` when given; the last step shortened to land on it),
            then send its state (a fluid-only run: one exchange per output interval). While it
            steps, a log that keeps growing counts as a live peer (:meth:`watch_log`).

        Notes
        -----
        Only the cells with alpha > 0 travel (count, local indices, values): at 100k cells
        this cut the round trip by about a third against sending every cell.
        """
        geo = self._require_geometry()
        a = np.ascontiguousarray(alpha, dtype=np.float64)
        us = np.ascontiguousarray(solid_velocity, dtype=np.float64)
        if a.shape != (geo.n_cells,) or us.shape != (geo.n_cells, 3):
            raise CouplerError(f"send_solid: alpha {a.shape} and Us {us.shape} must be ({geo.n_cells},) and "
                               f"({geo.n_cells}, 3)")
        if not (np.all(a >= 0) and np.all(a <= 1)):
            raise CouplerError("send_solid: alpha.solid must lie in [0, 1]")
        rho_s = None
        if solid_density is not None:
            rho_s = np.broadcast_to(np.asarray(solid_density, dtype=np.float64), a.shape)
            if not np.all(rho_s[a > 0] > 0):
                raise CouplerError("send_solid: solid_density must be > 0 kg/m3 in every cell with alpha > 0")
        limit = None
        if solid_limit is not None:
            limit = np.broadcast_to(np.asarray(solid_limit, dtype=np.float64), a.shape)
        meta = []
        if delta_t is not None:
            if not (math.isfinite(delta_t) and delta_t > 0):
                raise CouplerError(f"send_solid: delta_t must be a finite number > 0 s, got {delta_t}")
            meta.append(f"deltaT {float(delta_t)!r}")
        if until is not None:
            if not math.isfinite(until):
                raise CouplerError(f"send_solid: until must be a finite time, got {until}")
            meta.append(f"until {float(until)!r}")
        meta.append(f"density {int(rho_s is not None)} limit {int(limit is not None)}")
        # Sparse: count, local cell indices, alpha, Us of the cells with alpha > 0 (the others are fluid).
        for rank in self._ranks:
            local = np.flatnonzero(a[rank.cells] > 0) if self.n_ranks > 1 else np.flatnonzero(a > 0)
            cells = rank.cells[local] if self.n_ranks > 1 else local
            parts: list[bytes | memoryview] = [np.int64(local.size).tobytes(), local.astype(np.int64).tobytes(),
                                               a[cells].tobytes(), us[cells].tobytes()]
            if rho_s is not None:
                parts.append(np.ascontiguousarray(rho_s[cells]).tobytes())
            if limit is not None:
                parts.append(np.ascontiguousarray(limit[cells]).tobytes())
            self._send_message(rank, SOLID, parts, " ".join(meta))

    def stop(self) -> None:
        """Ask OpenFOAM to write its fields and end (instead of the next :meth:`send_solid`)."""
        self._require_geometry()
        for rank in self._ranks:
            self._send_message(rank, STOP, [])

    def request_write(self) -> tuple[float, str]:
        """Ask OpenFOAM to write its time folder now (a checkpoint); wait until it has.

        Call it where OpenFOAM waits for the next solid (after :meth:`accept` or :meth:`receive`).

        Returns
        -------
        (float, str)
            The time written [s] and the name of its folder (``processor*/<name>`` in parallel).
        """
        self._require_geometry()
        for rank in self._ranks:
            self._send_message(rank, WRITE, [])
        written: tuple[float, str] | None = None
        for rank in self._ranks:
            mtype, meta, _ = self._receive_message(rank, "the written time folder (WRITTEN)")
            if mtype != WRITTEN:
                self._protocol(mtype, WRITTEN)
            try:
                written = (float(meta["time"]), meta["timeName"])
            except (KeyError, ValueError):
                raise ExternalCodeError(f"OpenFOAM rank {rank.rank}: malformed WRITTEN message") from None
        assert written is not None
        return written

    def request_fields(self) -> dict[str, npt.NDArray[np.float64]]:
        """The ``output_fields`` of every cell now (global cell order); a field the solver lacks is absent.

        Call it where OpenFOAM waits for the next solid; it costs one round trip.
        """
        geo = self._require_geometry()
        for rank in self._ranks:
            self._send_message(rank, FIELDS, [])
        out: dict[str, npt.NDArray[np.float64]] = {}
        for rank in self._ranks:
            mtype, meta, data = self._receive_message(rank, "the output fields (FIELDS_DATA)")
            if mtype != FIELDS_DATA:
                self._protocol(mtype, FIELDS_DATA)
            raw = np.frombuffer(data, dtype=np.uint8)
            offset = 0
            try:
                for item in meta.get("fields", "").split():
                    name, width = item.split(":")[0], int(item.split(":")[1])
                    k = rank.n_cells * width
                    values = raw[offset:offset + 8 * k].view(np.float64).reshape((rank.n_cells,) + ((width,) if
                                                                                                    width > 1 else ()))
                    if name not in out:
                        out[name] = np.zeros((geo.n_cells,) + values.shape[1:])
                    out[name][rank.cells] = values
                    offset += 8 * k
            except (ValueError, IndexError):
                raise ExternalCodeError(f"OpenFOAM rank {rank.rank}: malformed FIELDS_DATA message") from None
            if offset != raw.size:
                raise ExternalCodeError(f"OpenFOAM rank {rank.rank}: fields of {raw.size} bytes, expected {offset}")
        return out

    def receive(self) -> FoamState | None:
        """Wait for the state after the next step; ``None`` when OpenFOAM reached its end time.

        Raises
        ------
        ExternalCodeError
            If OpenFOAM ends with an error or stays silent for ``timeout`` seconds.
        """
        geo = self._require_geometry()
        fields = {name: (np.zeros if name in self._sparse else np.empty)((geo.n_cells,) if w == 1 else
                                                                           (geo.n_cells, w))
                  for name, w in geo.field_widths.items()}
        meta0: dict[str, str] = {}
        step = exchange = wait = send = 0.0
        ended = 0
        for rank in self._ranks:
            mtype, meta, data = self._receive_message(rank, "the state after a time step")
            if mtype == END:
                ended += 1
                continue
            if mtype != STATE:
                self._protocol(mtype, STATE)
            meta0 = meta0 or meta
            if "shmData" in meta:
                # The arrays are in the shared mapping; copy them out before OpenFOAM's next step.
                data = memoryview(bytearray(memoryview(rank.buffers["shm"])[:int(meta["shmData"])]))
            step = max(step, float(meta.get("stepSeconds", 0.0)))
            exchange = max(exchange, float(meta.get("exchangeSeconds", 0.0)))
            wait = max(wait, float(meta.get("waitSeconds", 0.0)))
            send = max(send, float(meta.get("sendSeconds", 0.0)))
            try:
                offset, raw = self._unpack_state(rank, data, fields)
            except (ValueError, IndexError, TypeError):
                raise ExternalCodeError(f"OpenFOAM rank {rank.rank}: malformed state message (array sizes)") from None
            if offset != raw.size:
                raise ExternalCodeError(f"OpenFOAM rank {rank.rank}: state of {raw.size} bytes, expected {offset}")
        if ended:
            if ended != self.n_ranks:
                raise ExternalCodeError(f"{ended} of {self.n_ranks} OpenFOAM ranks ended, the others did not")
            return None
        try:
            return FoamState(time=float(meta0["time"]), delta_t=float(meta0["deltaT"]),
                             time_index=int(meta0["timeIndex"]), fields=fields, step_seconds=step,
                             exchange_seconds=exchange, wait_seconds=wait, send_seconds=send,
                             nut_max=float(meta0.get("nutMax", 0.0)))
        except (KeyError, ValueError):
            raise ExternalCodeError("OpenFOAM sent a malformed state message (meta without time/deltaT)") from None

    def _unpack_state(self, rank: _Rank, data: memoryview,
                      fields: dict[str, npt.NDArray[np.float64]]) -> tuple[int, npt.NDArray[np.uint8]]:
        """Copy one rank's state arrays into ``fields``; returns (bytes used, the raw bytes)."""
        geo = self._require_geometry()
        raw = np.frombuffer(data, dtype=np.uint8)
        offset = 0
        for name, w in geo.field_widths.items():
            if name in self._sparse:
                # count, local cell indices, values: only the cells with alpha.solid > 0
                m = int(raw[offset:offset + 8].view(np.int64)[0])
                local = raw[offset + 8:offset + 8 + 8 * m].view(np.int64)
                offset += 8 + 8 * m
                vals = raw[offset:offset + 8 * m * w].view(np.float64).reshape((m,) + fields[name].shape[1:])
                fields[name][rank.cells[local]] = vals
                offset += 8 * m * w
                continue
            k = rank.n_cells * w
            chunk = raw[offset:offset + 8 * k].view(np.float64)
            if self.n_ranks == 1:
                fields[name] = chunk.reshape(fields[name].shape)
            else:
                fields[name][rank.cells] = chunk.reshape((rank.n_cells,) + fields[name].shape[1:])
            offset += 8 * k
        return offset, raw

    def _require_geometry(self) -> FoamGeometry:
        if self._geometry is None:
            raise CouplerError("exchange: accept() must come first (no OpenFOAM connected yet)")
        return self._geometry

    def close(self) -> None:
        """Close the connections and remove the socket file."""
        for rank in self._ranks:
            if rank.sock is not None:
                rank.sock.close()
                rank.sock = None
            if "shm" in rank.buffers:
                rank.buffers.pop("shm").close()
        if self._watch is not None:
            self._watch.close()
            self._watch = None
        if self._listener is not None:
            self._listener.close()
            self._listener = None
            if self.transport == "unix" and os.path.exists(self.address):
                os.unlink(self.address)

    def __enter__(self) -> FoamExchange:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _FolderWatch:
    """An inotify watch for files renamed into one folder (Linux); inactive elsewhere.

    The watch exists before the first wait, so a rename between the caller's existence check
    and :meth:`wait` is already queued and the wait returns at once.
    """

    _IN_MOVED_TO = 0x00000080

    def __init__(self, folder: Path) -> None:
        self.fd = -1
        name = ctypes.util.find_library("c")
        try:
            libc = ctypes.CDLL(name, use_errno=True) if name else None
            init = getattr(libc, "inotify_init1", None)
            add = getattr(libc, "inotify_add_watch", None)
        except OSError:
            init = add = None
        if init is None or add is None:
            return
        fd = int(init(os.O_NONBLOCK | os.O_CLOEXEC))
        if fd < 0:
            return
        if int(add(fd, os.fsencode(str(folder)), self._IN_MOVED_TO)) < 0:
            os.close(fd)
            return
        self.fd = fd
        self._poll = select.poll()
        self._poll.register(fd, select.POLLIN)

    @property
    def active(self) -> bool:
        """Whether waits sleep on the watch (else the caller polls)."""
        return self.fd >= 0

    def wait(self, timeout: float) -> None:
        """Sleep until something is renamed into the folder or ``timeout`` seconds pass."""
        if self._poll.poll(max(1, int(timeout * 1e3))):
            with contextlib.suppress(BlockingIOError):
                while os.read(self.fd, 4096):
                    pass

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A zombie still answers kill(0); its /proc state says it has ended.
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1][0] != "Z"
    except (OSError, IndexError):
        return True
