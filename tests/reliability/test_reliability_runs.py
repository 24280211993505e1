"""Run folders, locks, signals and failures of real (tiny) native runs through the CLI.

Each run here is the two-sphere collision or a small dam break for a few milliseconds of
simulated time (the numba kernels are cached), so the file takes seconds.
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from reliability_helpers import REPO, listing, run_cli

from coupler.results import ResultsReader, ResultsWriter
from coupler.rundir import MARKER, RunLock, holder_pid

PAIR = "cases/collision_pair.toml"
DAM = "cases/dam_break.toml"
TINY = ["--set", "time.end=0.002", "--set", "output.vtk=false"]
LONG = ["--set", "time.end=50.0", "--set", "output.interval=0.01", "--set", "output.vtk=false"]


def test_force_replaces_only_coupler_run_folders(work: Path, capsys) -> None:
    assert run_cli(["run", PAIR, "--out", "runs/a", *TINY], capsys).code == 0
    assert (work / "runs/a" / MARKER).is_file()
    (work / "runs/a" / "results.h5").rename(work / "runs/a" / "earlier.h5")
    again = run_cli(["run", PAIR, "--out", "runs/a", *TINY], capsys)
    assert again.code == 2 and "pass --force" in again.err
    assert (work / "runs/a" / "earlier.h5").exists()
    assert run_cli(["run", PAIR, "--out", "runs/a", "--force", *TINY], capsys).code == 0
    assert not (work / "runs/a" / "earlier.h5").exists() and (work / "runs/a" / "results.h5").is_file()
    assert holder_pid(work / "runs/a") is None, "the lock must go with the run"
    # The marker is what --force trusts: without it the same folder is refused and kept.
    (work / "runs/a" / MARKER).unlink()
    refused = run_cli(["run", PAIR, "--out", "runs/a", "--force", *TINY], capsys)
    assert refused.code == 2 and "not a coupler run folder" in refused.err
    assert (work / "runs/a" / "results.h5").is_file()


def test_runtime_refusal_leaves_nothing_so_the_retry_needs_no_force(work: Path, capsys) -> None:
    overlap = ["--set", "grains.bodies[1].position=[0.16, 0.1, 0.1]"]
    refused = run_cli(["run", PAIR, "--out", "runs/b", *TINY, *overlap], capsys)
    assert refused.code == 2 and "overlap" in refused.err
    assert not (work / "runs").exists()
    assert run_cli(["run", PAIR, "--out", "runs/b", *TINY], capsys).code == 0


def test_locked_folder_is_refused_with_the_holders_pid(work: Path, capsys) -> None:
    assert run_cli(["run", PAIR, "--out", "runs/c", *TINY], capsys).code == 0
    before = listing(work)
    with RunLock(work / "runs/c"):
        refused = run_cli(["run", PAIR, "--out", "runs/c", "--force", *TINY], capsys)
        repair = run_cli(["repair", "runs/c"], capsys)
    assert refused.code == 2 and f"in use by a running coupler (pid {os.getpid()})" in refused.err
    assert repair.code == 2 and f"pid {os.getpid()}" in repair.err
    assert {k: v for k, v in listing(work).items() if not k.endswith(MARKER)} == {
        k: v for k, v in before.items() if not k.endswith(MARKER)
    }


def _start(work: Path, out: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", "coupler", "run", PAIR, "--out", out, *LONG], cwd=work, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_frames(path: Path, proc: subprocess.Popen[str], frames: int = 5, timeout: float = 60.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if path.is_file():
            try:
                with ResultsReader(path) as reader:
                    if reader.n_frames >= frames:
                        return reader.n_frames
            except (OSError, KeyError):
                pass
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"no {frames} frames in {timeout} s")


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGHUP, 129)])
def test_signal_closes_results_so_plain_h5py_opens_it(work: Path, sig: int, code: int) -> None:
    proc = _start(work, "runs/sig")
    _wait_frames(work / "runs/sig/results.h5", proc)
    second = subprocess.run([sys.executable, "-m", "coupler", "run", PAIR, "--out", "runs/sig", "--force", *TINY],
                            cwd=work, env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert second.returncode == 2 and f"pid {proc.pid}" in second.stderr, second.stderr
    assert proc.returncode == code, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    with h5py.File(work / "runs/sig/results.h5", "r") as f:  # plain h5py, no SWMR, no repair
        times = f["time"][...]
        assert len(times) >= 5 and np.all(np.diff(times) > 0)
        assert f["bodies/position"].shape[0] >= len(times)
    assert "run stopped by" in (work / "runs/sig/run.log").read_text()
    assert (work / "runs/sig/case.toml").is_file(), "a stopped run keeps its case"


@pytest.mark.parametrize("in_place", [True, False], ids=["flags-cleared", "h5py-copy"])
def test_sigkill_then_repair_opens_with_plain_h5py(work: Path, capsys, monkeypatch, in_place: bool) -> None:
    if not in_place:  # the fallback: copy every object through an SWMR reader into a new file

        def refuse(path):  # noqa: ANN001, ANN202
            raise ValueError("not a version 2/3 superblock")

        monkeypatch.setattr("coupler.results.clear_open_flags", refuse)
    proc = _start(work, "runs/kill")
    _wait_frames(work / "runs/kill/results.h5", proc)
    proc.kill()
    proc.communicate(timeout=60)
    path = work / "runs/kill/results.h5"
    with pytest.raises(OSError, match="already open for write"):
        h5py.File(path, "r")
    with ResultsReader(path) as reader:
        frames = reader.n_frames
        positions = reader.bodies("position")
    fixed = run_cli(["repair", "runs/kill"], capsys)
    assert fixed.code == 0 and f"repaired; {frames} frames" in fixed.out
    with h5py.File(path, "r") as f:
        assert f["time"].shape == (frames,)
        np.testing.assert_array_equal(f["bodies/position"][...], positions)
        assert "case_toml" in f.attrs
    again = run_cli(["repair", "runs/kill"], capsys)
    assert again.code == 0 and "already closed cleanly" in again.out


def test_unexpected_error_is_exit_1_with_the_traceback_in_run_log(work: Path, capsys, monkeypatch) -> None:
    from coupler import runner

    def broken(case, out):  # noqa: ANN001, ANN202
        return {"ratio": 1 / 0}

    monkeypatch.setattr(runner, "engine_for", lambda case: broken)
    result = run_cli(["run", PAIR, "--out", "runs/e", *TINY], capsys)
    assert result.code == 1 and len(result.lines) == 1
    line = result.lines[0]
    assert "unexpected ZeroDivisionError" in line and "runs/e/run.log" in line
    assert "Traceback" not in result.err
    assert "ZeroDivisionError" in (work / "runs/e/run.log").read_text()
    debug = run_cli(["run", PAIR, "--out", "runs/e2", "--debug", *TINY], capsys)
    assert debug.code == 1 and "Traceback" in debug.err and debug.lines[-1].startswith("coupler: error: ")


def test_unexpected_error_outside_a_run_names_a_traceback_file(work: Path, capsys, monkeypatch) -> None:
    from coupler import cli

    def broken(args):  # noqa: ANN001, ANN202
        raise RuntimeError("boom")

    monkeypatch.setitem(cli.VERBS, "grains", broken)
    result = run_cli(["grains"], capsys)
    assert result.code == 1 and len(result.lines) == 1 and "unexpected RuntimeError: boom" in result.err
    where = Path(result.err.split("full traceback in ", 1)[1].split()[0])
    try:
        assert "RuntimeError: boom" in where.read_text()
    finally:
        where.unlink()


@pytest.mark.parametrize("kind", ["numba", "memory"])
def test_numba_and_memory_errors_are_one_line(work: Path, capsys, monkeypatch, kind: str) -> None:
    from numba.core.errors import TypingError

    from coupler import runner

    def failing(case, out):  # noqa: ANN001, ANN202
        if kind == "numba":
            raise TypingError("Failed in nopython mode\nargument 0: Int value is too large: 10**150\nmore text")
        raise MemoryError

    monkeypatch.setattr(runner, "engine_for", lambda case: failing)
    stiff = ["--set", "contact.tangential_stiffness=1e200"] if kind == "numba" else []
    result = run_cli(["run", PAIR, "--out", "runs/m", *TINY, *stiff], capsys)
    assert result.code == 2 and len(result.lines) == 1 and "Traceback" not in result.err
    line = result.lines[0]
    assert f"run {PAIR} --out runs/m" in line
    if kind == "numba":
        assert "native kernels" in line and "Int value is too large" in line
        assert "likely contact.tangential_stiffness = 1e+200" in line
    else:
        assert "out of memory (estimated" in line and "16000 cells and 2 spheres" in line


def test_full_disk_is_one_line_and_keeps_the_frames(work: Path, capsys, monkeypatch) -> None:
    original = ResultsWriter.write_frame

    def write_frame(self, time, **kwargs):  # noqa: ANN001, ANN202
        if self.frames >= 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.path))
        return original(self, time, **kwargs)

    monkeypatch.setattr(ResultsWriter, "write_frame", write_frame)
    result = run_cli(["run", PAIR, "--out", "runs/full", *TINY], capsys)
    assert result.code == 2 and len(result.lines) == 1, result.err
    assert "runs/full/results.h5" in result.err and "No space left on device" in result.err
    with h5py.File(work / "runs/full/results.h5", "r") as f:
        assert f["time"].shape == (3,)


def test_nan_in_dem_state_ends_the_run_naming_quantity_time_and_step(work: Path, capsys, monkeypatch) -> None:
    from coupler.native.dem.model import DemModel

    velocity = DemModel.velocity

    def poisoned(self):  # noqa: ANN001, ANN202
        v = velocity.fget(self)
        return np.full_like(v, np.nan) if self.time > 1.01e-3 else v

    monkeypatch.setattr(DemModel, "velocity", property(poisoned))
    result = run_cli(["run", PAIR, "--out", "runs/nan", *TINY], capsys)
    assert result.code == 2 and len(result.lines) == 1, result.err
    line = result.lines[0]
    # The quantity, the time and the step (coupler.checks.check_finite, or the loop's own check).
    assert "non-finite grain velocity at t = 0.00105 s (step 42)" in line
    with h5py.File(work / "runs/nan/results.h5", "r") as f:
        assert f["time"].shape == (21,)
        assert np.isfinite(f["bodies/velocity"][...]).all()
    assert not (work / "runs/nan/summary.json").exists(), "a blown-up run never ends ok"


def test_nan_in_fluid_state_ends_the_run(work: Path, capsys, monkeypatch) -> None:
    from coupler.native.fluid import FluidModel

    step = FluidModel.step

    def poisoned(self, dt):  # noqa: ANN001, ANN202
        step(self, dt)
        if self.time > 2.0e-3:
            self.p_ccc[0, 0, 0] = np.inf

    monkeypatch.setattr(FluidModel, "step", poisoned)
    sets = ["--set", "time.end=0.004", "--set", "output.interval=0.001", "--set", "output.vtk=false"]
    result = run_cli(["run", DAM, "--out", "runs/fnan", *sets], capsys)
    assert result.code == 2 and len(result.lines) == 1, result.err
    line = result.lines[0]
    assert "non-finite fluid pressure at t = 0.003 s (step" in line
    with h5py.File(work / "runs/fnan/results.h5", "r") as f:
        assert f["fluid/time"].shape == (3,)
    assert not (work / "runs/fnan/summary.json").exists()


def _mount_namespace() -> list[str]:
    """``unshare`` arguments for a private mount namespace (root, or an unprivileged user namespace)."""
    unshare = shutil.which("unshare")
    if unshare is not None:
        for flags in (["--mount"], ["--map-root-user", "--mount"]):
            probe = subprocess.run([unshare, *flags, "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"],
                                   capture_output=True, timeout=30, check=False)
            if probe.returncode == 0:
                return [unshare, *flags]
    # a developer machine without one skips; under CI=true (root) it is a failure
    from tests.conftest import require

    require(False, "a private mount namespace (unshare --mount, as root or in a user namespace)")


def _outside(work: Path, made: tuple[str, ...]) -> dict[str, tuple[int, int, int]]:
    return {k: v for k, v in listing(work).items() if k.split("/")[0] not in made}


def _in_small_tmpfs(work: Path, options: str, script: str) -> subprocess.CompletedProcess[str]:
    """Run ``script`` (sh) in ``work`` with a tmpfs of ``options`` mounted on ``work/disk``, in a mount
    namespace of its own (nothing outside it sees the mount, which goes with the script)."""
    (work / "disk").mkdir()
    mount = f"mount -t tmpfs -o {options} tmpfs disk"
    return subprocess.run([*_mount_namespace(), "sh", "-c", f"{mount} && {script}"], cwd=work,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True, timeout=240)


def test_a_really_full_disk_is_one_line_and_repair_keeps_the_frames(work: Path) -> None:
    """A 400 kB tmpfs fills during a coarse native dam break (150 kB of fluid fields a frame): one
    line naming the file and ENOSPC, exit 2, no HDF5 noise or crash at exit, every frame flushed
    before kept; plain h5py opens the file after ``coupler repair``."""
    before = listing(work)
    (work / "logs").mkdir()
    run = (f"{sys.executable} -m coupler run {DAM} --out disk/run --set domain.cell_size=0.005 --set time.end=0.02 "
           "--set output.interval=0.001 --set output.vtk=false 2> logs/err.txt; echo $? > logs/code.txt; "
           f"{sys.executable} -m coupler repair disk/run > logs/repair.txt 2>&1; cp -a disk/run kept")
    done = _in_small_tmpfs(work, "size=400k", run)
    assert done.returncode == 0, done.stderr
    err = (work / "logs/err.txt").read_text()
    assert (work / "logs/code.txt").read_text().strip() == "2", err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "disk/run/results.h5: No space left on device" in err and "coupler repair disk/run" in err
    frames = int(err.split("(the ", 1)[1].split()[0])
    assert frames >= 1 and f"repaired; {frames} frames" in (work / "logs/repair.txt").read_text()
    with h5py.File(work / "kept/results.h5", "r") as f:  # plain h5py
        times = f["fluid/time"][...]
        assert len(times) == frames and np.all(np.diff(times) > 0)
        assert np.isfinite(f["fluid/pressure"][...]).all()
    assert _outside(work, ("disk", "kept", "logs")) == before


def test_a_read_only_out_folder_is_one_line(work: Path) -> None:
    """--out on a read-only file system (a mount, so that root, who ignores permissions, meets it too)."""
    before = listing(work)
    (work / "logs").mkdir()
    command = f"{sys.executable} -m coupler run {PAIR} --out disk/run"
    run = f"{command} {' '.join(TINY)} 2> logs/err.txt; echo $? > logs/code.txt"
    done = _in_small_tmpfs(work, "ro,size=64k", run)
    assert done.returncode == 0, done.stderr
    err = (work / "logs/err.txt").read_text()
    assert (work / "logs/code.txt").read_text().strip() == "2", err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "disk/run" in err and "Read-only file system" in err
    assert _outside(work, ("disk", "logs")) == before
