"""OpenFOAM's processes in a real coupled run through the CLI: no port outside loopback, none left
behind when coupler is killed.

- With ``coupling.ranks = 2``, ``ss`` shows no listening TCP or UDP socket of coupler, ``mpirun``
  or an ``interFoam`` rank on an address other than loopback (Open MPI's ``oob`` listener binds
  the wildcard address, so ``mpirun`` runs in a network namespace that holds only ``lo``:
  :func:`coupler.foam.runner.mpirun_prefix`).
- SIGKILL of coupler (no handler runs) ends ``interFoam`` (1 rank) and ``mpirun`` with its ranks
  (2 ranks) within seconds, checked pid by pid: a coupled solver notices its peer is gone (the
  plugin's peer watch), an OpenFOAM-only one (no exchange) gets SIGTERM from the kernel
  (:func:`coupler.foam.runner.end_with_parent`).

A run takes about 10 s to its first frame on this machine (mesh, decomposition, solver start).
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
from conftest import REPO, require, require_liggghts, require_openfoam

pytestmark = pytest.mark.openfoam

FLUID = """
name = "tiny_coupled"
[domain]
upper = [0.08, 0.04, 0.08]
cell_size = 0.01
[fluid]
free_surface = true
water_region = { lower = [0.0, 0.0, 0.0], upper = [0.08, 0.04, 0.04] }
[boundaries]
z_max = { type = "atmosphere" }
[time]
end = 100.0
[output]
interval = 0.01
vtk = false
"""
#: One grain in the tank: the run is coupled (native DEM, OpenFOAM through the exchange).
GRAINS = """
[grains]
placement = "explicit"
[[grains.classes]]
name = "D10"
diameter = 0.01
[[grains.bodies]]
class = "D10"
position = [0.04, 0.02, 0.06]
"""


def _parents() -> dict[int, int]:
    found = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            found[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    return found


def _descendants(pid: int) -> set[int]:
    parents = _parents()
    tree, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - tree
        tree |= frontier
    return tree


def _name(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


def _running(pid: int) -> bool:
    """Alive and not a zombie (a zombie has ended; only its exit status waits for a parent)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _listeners(pids: set[int]) -> list[tuple[str, int, str]]:
    """(local address, pid, ss line) of every listening TCP socket and bound UDP socket of ``pids``."""
    out = subprocess.run(["ss", "-Hltunp"], capture_output=True, text=True, timeout=30, check=True).stdout
    found = []
    for line in out.splitlines():
        fields = line.split()
        local = fields[4] if len(fields) > 4 else ""
        for pid in map(int, re.findall(r"pid=(\d+)", line)):
            if pid in pids:
                found.append((local.rsplit(":", 1)[0].strip("[]"), pid, line))
    return found


def _loopback(address: str) -> bool:
    try:
        return ipaddress.ip_address(address.split("%")[0]).is_loopback
    except ValueError:  # "*" or "0.0.0.0": every interface
        return False


def _started(out: Path, coupled: bool) -> bool:
    """The coupled run has written its first frame (after every rank's HELLO); OpenFOAM alone
    (one exchange per output interval) has logged its first step."""
    if coupled:
        # the file exists from the writer's open on; the first frame lands a moment later
        try:
            with h5py.File(out / "results.h5", "r", libver="latest", swmr=True) as f:
                return "time" in f and f["time"].shape[0] >= 1
        except (OSError, KeyError):
            return False
    log = out / "foam" / "log.interFoam"
    return log.is_file() and "\nTime = " in log.read_text(errors="replace")


@pytest.mark.parametrize("coupled", [True, False], ids=["coupled", "openfoam-only"])
@pytest.mark.parametrize("ranks", [1, 2])
def test_openfoam_is_loopback_only_and_ends_with_a_killed_coupler(tmp_path: Path, ranks: int, coupled: bool) -> None:
    require_openfoam()
    require(shutil.which("ss") is not None, "ss (Debian package iproute2)")
    (tmp_path / "case.toml").write_text(FLUID + GRAINS if coupled else FLUID)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "coupler", "run", "case.toml", "--out", str(out), "--set",
           'coupling.fluid="openfoam"', "--set", f"coupling.ranks={ranks}"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(REPO)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    tree: set[int] = set()
    try:
        deadline = time.monotonic() + 180.0
        while time.monotonic() < deadline and proc.poll() is None:
            tree = _descendants(proc.pid)
            if _started(out, coupled) and [_name(p) for p in tree].count("interFoam") == ranks:
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
        assert _started(out, coupled), "the run did not get going"
        tree = _descendants(proc.pid)
        names = sorted(_name(p) for p in tree)
        print(f"\n{ranks} rank(s): coupler {proc.pid}, children {names}")
        assert names.count("interFoam") == ranks and names.count("mpirun") == (ranks > 1)
        listening = _listeners(tree | {proc.pid})
        for _address, pid, line in listening:
            print(f"  listener of {_name(pid)} ({pid}): {line}")
        assert all(_loopback(address) for address, _, _ in listening), listening
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        gone_by = time.monotonic() + 15.0
        while time.monotonic() < gone_by and any(_running(p) for p in tree):
            time.sleep(0.1)
        left = {p: _name(p) for p in tree if _running(p)}
        assert not left, f"OpenFOAM processes outlived a SIGKILLed coupler: {left}"
    finally:
        if proc.poll() is None:
            tree |= _descendants(proc.pid)
            proc.kill()
            proc.communicate(timeout=30)
        for p in tree:
            if _running(p) and _name(p) in ("interFoam", "mpirun", "sh", "unshare"):
                os.kill(p, signal.SIGKILL)


def _worker_pids(tree: set[int]) -> set[int]:
    """The LIGGGHTS worker: the Python child of coupler that has libliggghts mapped."""
    found = set()
    for pid in tree:
        try:
            if "libliggghts" in Path(f"/proc/{pid}/maps").read_text():
                found.add(pid)
        except OSError:
            continue
    return found


@pytest.mark.parametrize("stopped", ["interFoam", "liggghts-worker"])
def test_a_stopped_engine_is_reported_within_the_timeout(tmp_path: Path, stopped: str) -> None:
    """SIGSTOP of interFoam, or of the LIGGGHTS worker, mid-run through the CLI: coupler ends within
    ``coupling.timeout`` (plus the time to notice) with exit 3 and one line, not a hang."""
    require_openfoam()
    if stopped == "liggghts-worker":
        require_liggghts()
    timeout = 8.0
    (tmp_path / "case.toml").write_text(FLUID + GRAINS)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "coupler", "run", "case.toml", "--out", str(out), "--set",
           'coupling.fluid="openfoam"', "--set", f"coupling.timeout={timeout}"]
    if stopped == "liggghts-worker":
        cmd += ["--set", 'coupling.dem="liggghts"']
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(REPO)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    victims: set[int] = set()
    tree: set[int] = set()
    try:
        deadline = time.monotonic() + 180.0
        while time.monotonic() < deadline and proc.poll() is None:
            tree = _descendants(proc.pid)
            victims = ({p for p in tree if _name(p) == "interFoam"} if stopped == "interFoam" else _worker_pids(tree))
            if _started(out, True) and victims:
                break
            time.sleep(0.2)
        assert proc.poll() is None and victims, proc.communicate()
        for p in victims:
            os.kill(p, signal.SIGSTOP)
        stopped_at = time.monotonic()
        _, err = proc.communicate(timeout=timeout + 60.0)
        waited = time.monotonic() - stopped_at
        lines = [line for line in err.splitlines() if line.strip()]
        print(f"\n{stopped} stopped: exit {proc.returncode} after {waited:.1f} s: {lines}")
        assert proc.returncode == 3, err
        assert len(lines) == 1 and "Traceback" not in err, err
        assert waited <= timeout + 30.0, waited
        with h5py.File(out / "results.h5", "r") as f:  # the frames before the stop are kept
            assert f["time"].shape[0] >= 1
    finally:
        for p in victims:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p, signal.SIGCONT)
        if proc.poll() is None:
            tree |= _descendants(proc.pid)
            proc.kill()
            proc.communicate(timeout=30)
        for p in tree | victims:
            if _running(p):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p, signal.SIGKILL)
