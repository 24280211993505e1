"""Run OpenFOAM programs as subprocesses with Debian's OpenFOAM environment.

The environment is that of ``. /usr/share/openfoam/etc/bashrc`` (captured once per
process). Each program writes ``log.<program>`` in the case folder; a non-zero exit status
or a ``FOAM FATAL ERROR`` in the log becomes one :class:`coupler.errors.ExternalCodeError`
line that carries OpenFOAM's own message and the log's path. Parallel runs decompose the
case (``decomposePar``) and start ``mpirun -np N <solver> -parallel`` (with
``--allow-run-as-root`` as root, ``--oversubscribe`` when N exceeds the cores).
"""

from __future__ import annotations

import ctypes
import os
import re
import shlex
import shutil
import signal
import subprocess
from collections.abc import Callable, Sequence
from functools import lru_cache
from pathlib import Path

from coupler.errors import CouplerError, ExternalCodeError

__all__ = [
    "FOAM_BASHRC",
    "fatal_error_message",
    "foam_environment",
    "have_openfoam",
    "end_with_parent",
    "mpirun_prefix",
    "run_foam_program",
    "run_solver",
    "set_decomposition",
]

#: Debian's OpenFOAM environment script.
FOAM_BASHRC = Path(os.environ.get("COUPLER_FOAM_BASHRC", "/usr/share/openfoam/etc/bashrc"))

_FATAL = re.compile(r"--> FOAM FATAL (IO )?ERROR[^\n]*\n(?P<body>.*?)(?:\n(\[\d+\])?\s*\n|\Z)", re.DOTALL)


def have_openfoam() -> bool:
    """True if Debian's OpenFOAM (bashrc and the solvers) is installed."""
    return FOAM_BASHRC.is_file() and shutil.which("interFoam") is not None


@lru_cache(maxsize=1)
def foam_environment() -> dict[str, str]:
    """Environment variables after sourcing OpenFOAM's bashrc (cached).

    Raises
    ------
    CouplerError
        If OpenFOAM is not installed (names the missing file and how to install it).
    """
    if not FOAM_BASHRC.is_file():
        raise CouplerError(f"{FOAM_BASHRC}: OpenFOAM environment not found; install it with "
                           "'apt-get install openfoam' or run 'coupler setup'")
    # the Debian bashrc prints harmless complaints about missing helper scripts: drop stderr
    out = subprocess.run(
        ["bash", "-c", f'. "{FOAM_BASHRC}" >/dev/null 2>&1; env -0'],
        capture_output=True, check=False, timeout=60,
    )
    if out.returncode != 0:
        raise CouplerError(f"{FOAM_BASHRC}: sourcing the OpenFOAM environment failed (status {out.returncode})")
    env = {}
    for item in out.stdout.split(b"\0"):
        if b"=" in item:
            k, v = item.split(b"=", 1)
            env[k.decode()] = v.decode(errors="replace")
    env.pop("BASH_FUNC_", None)
    return env


def fatal_error_message(log_text: str) -> str | None:
    """OpenFOAM's fatal error message from a log, joined to one line (None if there is none)."""
    m = _FATAL.search(log_text)
    if not m:
        return None
    lines = []
    for raw in m.group("body").splitlines():
        ln = re.sub(r"^\[\d+\]\s?", "", raw.strip()).strip()  # MPI rank prefix
        if "FOAM exiting" in ln or "FOAM parallel run exiting" in ln or ln.startswith("---"):
            break
        if ln and not ln.startswith(("From ", "in file")):
            lines.append(ln)
    text = " ".join(lines)
    return re.sub(r"\s+", " ", text).strip() or "FOAM FATAL ERROR (no message)"


#: prctl option that asks the kernel for a signal when the parent process ends (Linux).
_PR_SET_PDEATHSIG = 1


def end_with_parent(sig: int = signal.SIGTERM) -> Callable[[], None] | None:
    """A ``preexec_fn`` that makes an OpenFOAM child end when coupler ends, however it ends.

    The child (``interFoam``, or ``mpirun``, which passes SIGTERM on to its ranks) gets ``sig``
    from the kernel when coupler dies, SIGKILL included (``prctl(PR_SET_PDEATHSIG)``); a coupler
    that died between the fork and the ``prctl`` is noticed by the parent pid. Survives the
    ``unshare``/``sh`` ``exec`` of the network namespace. None where there is no ``prctl``.
    The kernel sends the signal when the *thread* that started the child ends: start a
    long-lived child (the solver) from a thread that lives as long as the run (coupler uses
    the main thread).
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):  # not Linux: the exchange's peer watch and the finalizer remain
        return None
    parent = os.getpid()

    def arm() -> None:
        prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:
            os.kill(os.getpid(), sig)

    return arm


@lru_cache(maxsize=1)
def _network_namespace() -> tuple[tuple[str, ...], bool]:
    """(command prefix, maps to root) that starts a program in a network namespace of its own with
    only the loopback interface up, or ((), False) where this machine does not allow one.

    ``unshare --net`` (root) or ``unshare --map-root-user --net`` (an unprivileged user namespace),
    probed once by bringing ``lo`` up in a throw-away namespace.
    """
    if os.environ.get("COUPLER_MPI_NETNS", "1") == "0":
        return (), False
    unshare = shutil.which("unshare")
    ip = shutil.which("ip") or shutil.which("ip", path="/usr/sbin:/sbin")
    if unshare is None or ip is None:
        return (), False
    root = hasattr(os, "geteuid") and os.geteuid() == 0
    for flags in ((["--net"], False),) * root + ((["--map-root-user", "--net"], True),):
        try:
            probe = subprocess.run([unshare, *flags[0], ip, "link", "set", "lo", "up"], capture_output=True,
                                   timeout=10, check=False)
        except (OSError, subprocess.SubprocessError):
            continue
        if probe.returncode == 0:
            # sh brings lo up, then execs the program (its pid stays the one Popen knows)
            script = f"{shlex.quote(ip)} link set lo up && exec \"$0\" \"$@\""
            return (unshare, *flags[0], "sh", "-c", script), flags[1]
    return (), False


def mpirun_prefix(ranks: int, env: dict[str, str] | None = None, isolate: bool = True) -> list[str]:
    """``mpirun -np N`` and its options for OpenFOAM's ranks on this host.

    The ranks talk over shared memory (``btl self,vader``) and MPI's own wiring (``oob``) uses
    the loopback interface. Open MPI's ``oob`` listener binds the wildcard address whatever
    ``oob_tcp_if_include`` says (``0.0.0.0`` and ``[::]``), so a single-host run starts
    ``mpirun`` in a network namespace of its own that holds only ``lo`` (``unshare --net``, or
    ``--map-root-user --net`` for a user without the privilege): no port of OpenFOAM's or MPI's
    is open in the machine's namespace at all (``ss`` shows none). The exchange's unix socket and
    folder are paths and cross the namespace; its ``tcp`` transport does not (``isolate=False``).
    ``COUPLER_MPI_NETNS=0`` turns the namespace off; where the machine allows none, the wildcard
    listeners remain (loopback is still the only interface MPI talks over).

    For ranks on several hosts set ``COUPLER_MPI_INTERFACE`` to the interface the hosts share
    (e.g. ``eth0``: TCP joins the byte transfer layers, both layers use it, no namespace) and
    ``COUPLER_MPI_HOSTFILE`` to an Open MPI hostfile; the exchange then needs a transport every
    rank reaches (``file`` through a shared folder, without shared memory).
    No core binding (the ranks may share cores with other work) and ranks yield while waiting.

    Raises
    ------
    CouplerError
        Without ``mpirun`` on the OpenFOAM PATH.
    """
    env = foam_environment() if env is None else env
    mpirun = shutil.which("mpirun", path=env.get("PATH"))
    if mpirun is None:
        raise CouplerError("mpirun: not found; install openmpi-bin (a dependency of Debian's openfoam)")
    interface = os.environ.get("COUPLER_MPI_INTERFACE", "lo")
    btl = "self,vader" if interface == "lo" else "self,vader,tcp"
    mpi = [mpirun, "-np", str(ranks), "--bind-to", "none", "--mca", "mpi_yield_when_idle", "1",
           "--mca", "btl", btl, "--mca", "oob_tcp_if_include", interface]
    if interface != "lo":
        mpi += ["--mca", "btl_tcp_if_include", interface]
    hostfile = os.environ.get("COUPLER_MPI_HOSTFILE")
    if hostfile:
        mpi += ["--hostfile", hostfile]
    namespace, mapped_root = (), False
    if isolate and interface == "lo" and not hostfile:
        namespace, mapped_root = _network_namespace()
    if mapped_root or (hasattr(os, "geteuid") and os.geteuid() == 0):
        mpi.append("--allow-run-as-root")
    if ranks > (os.cpu_count() or 1):
        mpi.append("--oversubscribe")
    return [*namespace, *mpi]


def run_foam_program(
    program: str,
    case_dir: str | Path,
    args: Sequence[str] = (),
    *,
    log_name: str | None = None,
    timeout: float | None = None,
    mpi_ranks: int = 1,
) -> Path:
    """Run one OpenFOAM program in a case folder; returns the path of its log.

    Parameters
    ----------
    program
        Program name, e.g. ``blockMesh``, ``checkMesh``, ``interFoam``.
    case_dir
        Case folder (passed as ``-case``).
    args
        Further arguments (never through a shell).
    log_name
        Log file name in the case folder (default ``log.<program>``).
    timeout
        Wall-clock limit (s); None for none.
    mpi_ranks
        More than 1 runs ``mpirun -np N <program> -parallel``.

    Raises
    ------
    ExternalCodeError
        On a non-zero exit, a FOAM FATAL ERROR in the log, or the timeout: one line with
        OpenFOAM's message and the log path.
    """
    case = Path(case_dir).resolve()
    env = dict(foam_environment(), PWD=str(case))  # OpenFOAM warns when PWD is not the cwd
    exe = shutil.which(program, path=env.get("PATH"))
    if exe is None:
        raise CouplerError(f"{program}: OpenFOAM program not found on the OpenFOAM PATH; run 'coupler setup'")
    cmd = [exe, "-case", str(case), *args]
    if mpi_ranks > 1:
        cmd = [*mpirun_prefix(mpi_ranks, env), *cmd, "-parallel"]
    log = case / (log_name or f"log.{program}")
    with open(log, "wb") as fh:
        try:
            proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=case,
                                  timeout=timeout, check=False, preexec_fn=end_with_parent())
        except subprocess.TimeoutExpired:
            raise ExternalCodeError(f"{program}: no end after {timeout:g} s in {case} (log: {log})") from None
    text = log.read_text(errors="replace")
    message = fatal_error_message(text)
    if message is not None:
        raise ExternalCodeError(f"{program}: {message} (log: {log})")
    if proc.returncode != 0:
        tail = " | ".join(ln.strip() for ln in text.strip().splitlines()[-3:])
        raise ExternalCodeError(f"{program}: exit status {proc.returncode} in {case}: {tail} (log: {log})")
    return log


def set_decomposition(case_dir: str | Path, ranks: int) -> None:
    """Make ``system/decomposeParDict`` split the block mesh into ``ranks`` parts (simple method).

    The parts follow the block's cell counts (from ``system/blockMeshDict``), the largest
    factor of ``ranks`` going to the axis with the most cells per part.
    """
    from coupler.foam.dictionary import read_foam_file, write_foam_file

    system = Path(case_dir) / "system"
    mesh = read_foam_file(system / "blockMeshDict").body
    try:
        shape = [int(v) for v in mesh["blocks"][2]]  # type: ignore[index, call-overload]  # hex (..) (nx ny nz)
    except (KeyError, IndexError, TypeError, ValueError):
        raise CouplerError(f"{system / 'blockMeshDict'}: blocks: expected one hex block with cell counts") from None
    n = [1, 1, 1]
    remaining, factor, factors = ranks, 2, []
    while remaining > 1:
        while remaining % factor == 0:
            factors.append(factor)
            remaining //= factor
        factor += 1
    for f in sorted(factors, reverse=True):
        axis = max(range(3), key=lambda a: shape[a] / n[a])
        n[axis] *= f
    if any(shape[a] < n[a] for a in range(3)):
        raise CouplerError(f"ranks: {ranks} MPI ranks cannot split a grid of {shape} cells")
    path = system / "decomposeParDict"
    foam = read_foam_file(path)
    body = foam.body
    assert isinstance(body, dict)
    body["numberOfSubdomains"] = ranks
    body["method"] = "simple"
    body.setdefault("coeffs", {})["n"] = n
    write_foam_file(path, foam)


def run_solver(
    case_dir: str | Path,
    solver: str,
    ranks: int = 1,
    *,
    timeout: float | None = None,
    reconstruct: bool = True,
) -> Path:
    """Run a solver serially or on ``ranks`` MPI ranks; returns the solver's log.

    In parallel the case is decomposed first (``decomposePar -force``, using the case's
    ``system/decomposeParDict``) and, if ``reconstruct``, the written times are put back
    together with ``reconstructPar`` so that the serial time folders can be read.
    """
    if ranks < 1:
        raise CouplerError(f"ranks must be >= 1, got {ranks}")
    if ranks == 1:
        return run_foam_program(solver, case_dir, timeout=timeout)
    set_decomposition(case_dir, ranks)
    run_foam_program("decomposePar", case_dir, ["-force"], timeout=timeout)
    log = run_foam_program(solver, case_dir, timeout=timeout, mpi_ranks=ranks)
    if reconstruct:
        run_foam_program("reconstructPar", case_dir, timeout=timeout)
    return log
