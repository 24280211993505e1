"""Checkpoint and resume: kill -9 a native coupled run, ``coupler run --resume`` it, and get the
uninterrupted run's trajectories bit for bit (one thread), every frame once, at most one
checkpoint interval of work lost.

The scene is a coarse window of the gravel flume (tests/flume_window.py: grains in contact, the
fixed rough bed, the free
surface, inflow and outflow), so that every part of the state a step depends on (contact
histories and neighbour lists, the pressure solver's warm start, the water fraction, the held
fluid loads, the previous body velocities of the exchange force) must be in the checkpoint.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.flume_window import WINDOW, write_window_case

REPO = Path(__file__).resolve().parents[2]
SETTINGS = (
    *WINDOW,
    "time.end=0.6",
    "output.interval=0.05",
    "output.checkpoint_interval=0.1",
    "output.vtk=false",
)


def _coupler(*args: str, wait: bool = True) -> subprocess.Popen | subprocess.CompletedProcess:
    env = dict(os.environ, NUMBA_NUM_THREADS="1", PYTHONPATH=str(REPO))
    cmd = [sys.executable, "-m", "coupler", *args]
    if wait:
        return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL)
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL)


def _sets(extra: tuple[str, ...] = ()) -> list[str]:
    out = []
    for item in (*SETTINGS, *extra):
        out += ["--set", item]
    return out


def _frames(path: Path) -> int:
    try:
        with h5py.File(path, "r", libver="latest", swmr=True) as f:
            return int(f["time"].shape[0])
    except (OSError, KeyError):
        return 0


def _read(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        out = {"time": f["time"][...], "exit_time": f["bodies/exit_time"][...]}
        for name in ("position", "quaternion", "velocity", "omega", "fluid_force", "contact_force"):
            out[name] = f["bodies"][name][...]
        for name in ("velocity", "pressure", "alpha_water"):
            if name in f["fluid"]:
                out[f"fluid/{name}"] = f["fluid"][name][...]
        out["contacts"] = f["contacts/frame_offset"][...]
    return out


@pytest.mark.slow
def test_killed_native_coupled_run_resumes_bit_for_bit(tmp_path):
    case = write_window_case(tmp_path)
    whole = tmp_path / "whole"
    done = _coupler("run", str(case), "--out", str(whole), *_sets())
    assert done.returncode == 0, done.stderr
    reference = _read(whole / "results.h5")
    assert len(reference["time"]) == 13

    killed = tmp_path / "killed"
    proc = _coupler("run", str(case), "--out", str(killed), *_sets(), wait=False)
    rng = random.Random()
    wanted = rng.randint(4, 10)  # a random moment: after 4 to 10 of the 13 frames
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None and _frames(killed / "results.h5") < wanted:
        time.sleep(0.02)
    time.sleep(rng.uniform(0.0, 0.3))
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    written = _frames(killed / "results.h5")
    ckpts = sorted((killed / "checkpoints").glob("checkpoint_*.pkl"))
    assert 1 <= len(ckpts) <= 2  # the newest two are kept
    last = int(ckpts[-1].stem.split("_")[1])  # frames written when the checkpoint was taken
    # at most one checkpoint interval (two frames) of work is lost
    assert written - last <= 2 + 1, (written, last)

    resumed = _coupler("run", "--resume", str(killed))
    assert resumed.returncode == 0, resumed.stderr
    got = _read(killed / "results.h5")
    np.testing.assert_array_equal(got["time"], reference["time"])  # every frame once, none missing
    for name, value in reference.items():
        np.testing.assert_array_equal(got[name], value, err_msg=name)


def test_resume_refuses_a_changed_physical_key_and_allows_a_later_end(tmp_path):
    case = write_window_case(tmp_path)
    run = tmp_path / "run"
    short = ("time.end=0.2", "output.interval=0.05", "output.checkpoint_interval=0.1")
    done = _coupler("run", str(case), "--out", str(run), *_sets(short))
    assert done.returncode == 0, done.stderr
    refused = _coupler("run", "--resume", str(run), "--set", "contact.friction=0.3")
    assert refused.returncode == 2
    assert refused.stderr.count("\n") == 1 and "contact.friction: changed since the checkpoint" in refused.stderr
    longer = _coupler("run", "--resume", str(run), "--set", "time.end=0.3")
    assert longer.returncode == 0, longer.stderr
    with h5py.File(run / "results.h5", "r") as f:
        np.testing.assert_allclose(f["time"][...], np.arange(7) * 0.05, rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def uninterrupted_external(tmp_path_factory) -> dict[str, np.ndarray]:
    """The settling sphere's external run of the resume tests, uninterrupted, LIGGGHTS on one rank."""
    from tests.conftest import require_liggghts, require_openfoam

    require_openfoam()
    require_liggghts()
    whole = tmp_path_factory.mktemp("external") / "whole"
    done = _coupler("run", str(REPO / "cases" / "settling_sphere.toml"), "--out", str(whole), *EXTERNAL_SETS)
    assert done.returncode == 0, done.stderr
    return _read(whole / "results.h5")


EXTERNAL_SETS = ("--set", 'coupling.backend="external"', "--set", "time.end=0.06", "--set", "output.interval=0.005",
                 "--set", "output.checkpoint_interval=0.01", "--set", "output.vtk=false")


@pytest.mark.slow
@pytest.mark.parametrize("dem_ranks", [1, 2])
def test_killed_external_coupled_run_resumes_where_it_stopped(tmp_path, uninterrupted_external, dem_ranks):
    """kill -9 an openfoam + liggghts run of the settling sphere and resume it, LIGGGHTS on one MPI rank
    and on two (then the killed and resumed run is also the 2-rank path against the 1-rank one).

    What a resumed external run cannot carry over: LIGGGHTS's contact histories (not in play here:
    the sphere touches nothing) and LIGGGHTS's integrator state: restarted with the saved pose and
    velocities, its first half-kick uses the loads of the checkpoint, so the first DEM step after the
    resume differs by the change of the fluid force over that step. OpenFOAM restarts from the time
    folder its checkpoint carries (bit for bit, tests/integration/test_foam_participant.py).
    Measured: 0 m on one rank, 3.0e-9 m on two, after the remaining 0.05 s (1.9e-7 m before LIGGGHTS
    took the shortened step at once). Bound: 1e-3 of a cell (2.5e-6 m), far below what
    the coupling resolves (the solid fraction is sampled at a quarter cell). On two ranks the
    uninterrupted path is the same as on one (tests/integration/test_liggghts_mpi.py: 1 and 2 ranks
    identical for one body), so the same bound holds.
    """
    case = str(REPO / "cases" / "settling_sphere.toml")
    sets = (*EXTERNAL_SETS, "--set", f"coupling.dem_ranks={dem_ranks}")
    reference = uninterrupted_external
    killed = tmp_path / "killed"
    proc = _coupler("run", case, "--out", str(killed), *sets, wait=False)
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None and _frames(killed / "results.h5") < 7:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    resumed = _coupler("run", "--resume", str(killed))
    assert resumed.returncode == 0, resumed.stderr
    got = _read(killed / "results.h5")
    np.testing.assert_allclose(got["time"], reference["time"], rtol=0, atol=1e-12)
    gap = float(np.abs(got["position"] - reference["position"]).max())
    print(f"\nexternal resume, LIGGGHTS on {dem_ranks} rank(s): largest position difference from the "
          f"uninterrupted 1-rank run {gap:.3e} m")
    assert gap <= 1e-3 * 0.0025
