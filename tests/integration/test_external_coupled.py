"""External coupled runs through the one loop: OpenFOAM + LIGGGHTS (and each beside a native engine).

* a 2 : 1 : 1 clump held at 45 degrees in a uniform flow: the fluid torque about its centre of
  mass on OpenFOAM against the native fluid, averaged over four sub-cell placements (same sign;
  magnitude 1.002 of native, within 5 %);
* the coarse gravel flume on openfoam/liggghts: at t = 0 its solid fraction equals the native one
  to 1e-12 (the fixed bed included), and the grains moved, the grains exited and the largest speed of
  both paths are printed;
* a killed LIGGGHTS worker or OpenFOAM solver mid-run: one line within the timeout, exit 3, and
  ``results.h5`` keeps the frames written before.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from coupler.case import load_case, loads_case
from coupler.coupling.step import CoupledStep
from coupler.native.participants import NativeDem, NativeFluid
from coupler.native.simulation import RigidBodies
from coupler.results import ResultsReader
from coupler.runner import run_case
from tests.conftest import CASES, REPO, require_liggghts, require_openfoam


def _require_external() -> None:
    require_openfoam()
    require_liggghts()
    from tests.integration.foam_box_case import require_openfoam as require_plugin

    require_plugin()


# --------------------------------------------------------------------------- torque on a held clump

D, U0, NU = 0.04, 0.05, 4.0e-5
ANGLE = math.radians(45.0)
Q = (math.cos(-ANGLE / 2), 0.0, math.sin(-ANGLE / 2), 0.0)
TORQUE_CASE = f"""
name = "clump_torque"
[domain]
upper = [{6 * D}, {3 * D}, {3 * D}]
cell_size = {D / 8}
[fluids.water]
density = 1000.0
viscosity = {NU}
[fluid]
initial_velocity = [{U0}, 0.0, 0.0]
[boundaries]
x_min = {{ type = "periodic" }}
x_max = {{ type = "periodic" }}
y_min = {{ type = "free_slip" }}
y_max = {{ type = "free_slip" }}
z_min = {{ type = "free_slip" }}
z_max = {{ type = "free_slip" }}
[grains]
density = 2650.0
placement = "explicit"
[[grains.classes]]
name = "rod"
diameter = {D}
shape = "axes"
axes = [2.0, 1.0, 1.0]
[[grains.bodies]]
class = "rod"
position = [{2 * D}, {1.5 * D}, {1.5 * D}]
quaternion = [{Q[0]}, {Q[1]}, {Q[2]}, {Q[3]}]
[time]
end = 1.0
cfl = 0.5
[coupling]
timeout = 120.0
"""


#: Sub-cell placements of the clump's centre (in cells): the even half-cell phases, each axis at both
#: phases of the lattice equally often. A staggered (native) and a collocated (OpenFOAM) lattice cut
#: the clump into different staircases; over the eight half-cell phases the native torque itself
#: spans 18.9 to 21.7e-6 N m (+-7 %), so one placement compares staircases, not engines.
PHASES = ((0.0, 0.0, 0.0), (0.5, 0.5, 0.0), (0.5, 0.0, 0.5), (0.0, 0.5, 0.5))


def _held_torque(case, fluid) -> np.ndarray:
    """Mean fluid torque on the held clump over the second half of 2 d / U0 of flow (fixed dt)."""
    dem = NativeDem(RigidBodies.from_case(case, motion="fixed"))
    dem.initialize(case)
    fluid.initialize(case)
    try:
        step = CoupledStep(case, fluid, dem)
        dt = 0.5 * (D / 8) / U0 * 0.25
        torques = []
        while step.time < 2.0 * D / U0 - 1e-12:
            step.step(dt)
            torques.append(step.fluid_torque[0].copy())
    finally:
        fluid.finalize()
    return np.mean(torques[len(torques) // 2:], axis=0)


@pytest.mark.slow
@pytest.mark.heavy
def test_held_clump_torque_on_openfoam_matches_native(tmp_path):
    _require_external()
    from coupler.foam.participant import FoamParticipant

    native, external = [], []
    for k, phase in enumerate(PHASES):
        centre = np.array([2 * D, 1.5 * D, 1.5 * D]) + np.array(phase) * D / 8
        case = loads_case(TORQUE_CASE, overrides=(f"grains.bodies[0].position={centre.tolist()}",))
        native.append(_held_torque(case, NativeFluid()))
        external.append(_held_torque(case, FoamParticipant(tmp_path / f"foam{k}")))
        print(f"\nphase {phase}: native {native[-1]}, OpenFOAM {external[-1]} N m, "
              f"|ext| / |native| = {np.linalg.norm(external[-1]) / np.linalg.norm(native[-1]):.4f}")
    native_mean, external_mean = np.mean(native, axis=0), np.mean(external, axis=0)
    ratio = np.linalg.norm(external_mean) / np.linalg.norm(native_mean)
    scale = 0.5 * 1000.0 * U0**2 * D**3
    print(f"mean over the phases: native {native_mean}, OpenFOAM {external_mean}, |ext| / |native| = {ratio:.4f}")
    # the torque turns the clump about y; its magnitude matters, the other components are noise
    assert abs(native_mean[1]) > 0.05 * scale
    assert all(np.sign(e[1]) == np.sign(n[1]) for e, n in zip(external, native, strict=True))
    # Issue 11: within 5 %. Measured 1.002 over these phases (one placement 0.977 to 1.022) with the
    # incremental limit rows; 0.970 (0.946 to 0.986) with the plain ones, 0.827 with the old reset
    # after the correctors (foam_plugin/couplerSolidReset.H).
    assert abs(ratio - 1.0) <= 0.05


# --------------------------------------------------------------------------- the coarse flume

FLUME = ("domain.cell_size=0.02", "time.end=0.1", "output.interval=0.02", "output.vtk=false",
         "coupling.timeout=120.0")


@pytest.mark.slow
def test_coarse_flume_on_the_external_pairing_starts_from_the_native_solid(tmp_path):
    _require_external()
    runs = {}
    for name, keys in (("native", ('coupling.backend="native"',)), ("external", ('coupling.backend="external"',))):
        case = load_case(CASES / "gravel_flume.toml", (*FLUME, *keys))
        summary = run_case(case, tmp_path / name)
        with ResultsReader(tmp_path / name / "results.h5") as r:
            runs[name] = {
                "alpha0": r.fluid("solid_fraction", 0).astype(np.float64),
                "backend": r.attrs["backend"],
                "position": r.bodies("position"),
                "velocity": r.bodies("velocity"),
                "exit_time": r.bodies("exit_time"),
                "summary": summary,
            }
    a, b = runs["native"]["alpha0"], runs["external"]["alpha0"]
    assert runs["external"]["backend"] == "openfoam+liggghts" and runs["native"]["backend"] == "native+native"
    # the snapshot is stored in float32: the comparison is of the arrays the two paths computed
    assert a.sum() > 0.0 and np.abs(a - b).max() <= 1e-12
    for name, run in runs.items():
        moved = int(np.sum(np.linalg.norm(run["position"][-1] - run["position"][0], axis=1) > 0.005))
        exited = int(np.sum(np.isfinite(run["exit_time"])))
        speed = float(np.linalg.norm(run["velocity"], axis=2).max())
        print(f"\n{name}: grains moved > 5 mm {moved}, exited {exited}, largest speed {speed:.3f} m/s, "
              f"wall {run['summary']['wall_s']:.1f} s")
        assert np.all(np.isfinite(run["position"]))


# --------------------------------------------------------------------------- killed engines

def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    kids = [int(p) for p in out]
    return kids + [g for k in kids for g in _children(k)]


def _command(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


@pytest.mark.slow
@pytest.mark.parametrize("victim", ["liggghts", "openfoam"])
def test_a_killed_engine_is_one_line_and_the_frames_stay(tmp_path, victim):
    _require_external()
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "coupler", "run", str(CASES / "gravel_flume.toml"), "--out", str(out)]
    for item in (*FLUME, 'coupling.backend="external"', "coupling.timeout=20.0", "time.end=2.0",
                 "output.interval=0.01"):
        cmd += ["--set", item]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(REPO)), stdin=subprocess.DEVNULL)
    deadline = time.time() + 300
    frames = 0
    while time.time() < deadline and proc.poll() is None:
        try:
            with h5py.File(out / "results.h5", "r", libver="latest", swmr=True) as f:
                frames = int(f["time"].shape[0])
        except (OSError, KeyError):
            frames = 0
        if frames >= 3:
            break
        time.sleep(0.1)
    assert proc.poll() is None and frames >= 3, "the run did not get going"
    marker = "interFoam" if victim == "openfoam" else "coupler.liggghts"
    targets = [p for p in _children(proc.pid) if marker in _command(p)]
    assert targets, f"no {victim} process among the children of coupler"
    killed_at = time.time()
    for p in targets:
        os.kill(p, signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    elapsed = time.time() - killed_at
    lines = [line for line in err.splitlines() if line.strip()]
    print(f"\n{victim} killed: exit {proc.returncode} after {elapsed:.2f} s: {lines[-1] if lines else ''}")
    assert proc.returncode == 3
    assert len(lines) == 1 and "Traceback" not in err
    assert elapsed <= 20.0 + 10.0  # within the exchange timeout (plus shutting down)
    with ResultsReader(out / "results.h5") as r:
        assert r.n_frames >= frames
        assert np.all(np.isfinite(r.bodies("position")))
