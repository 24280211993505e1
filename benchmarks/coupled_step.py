"""Coupled step, side by side: native/native against openfoam/liggghts on one flume window.

Scene: a window of the gravel flume (0.64 x 0.32 x 0.4 m, 8 mm cells: 128,000 cells; water 0.3 m
deep at 1 m/s over the rough fixed base; about 50 thesis clumps of 40-70 mm dropped into the water)
run for the same fixed fluid step on both pairings:

* native/native on 2 numba threads;
* openfoam/liggghts with OpenFOAM on 1 and on 2 MPI ranks (LIGGGHTS serial).

Printed per pairing, per coupled step (ms): the fluid participant's advance (for OpenFOAM its own
solve, as timed by the plugin, and the exchange round trip beside it), the force reduction, the DEM
(for LIGGGHTS its own ``run``, as timed by the worker, beside the driving overhead), the solid-
fraction mapping and handing the solid to the fluid; then the difference of the external grain
trajectories and fluid forces from the native ones at equal resolution (RMS and largest, relative to
the native's range).

The last two lines are::

    RESULT external_coupling_overhead=<share of the external step outside OpenFOAM's and LIGGGHTS's solves>
    RESULT native_over_external_coupled=<native step rate / external step rate, 2 cores each>

Usage: ``python benchmarks/coupled_step.py [--steps N] [--cell 0.008]`` (load average printed).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coupler.case import loads_case  # noqa: E402
from coupler.simulation import Simulation  # noqa: E402

CASE = """
name = "coupled_step_window"
[domain]
upper = [0.64, 0.32, 0.4]
cell_size = {cell}
[fluid]
free_surface = true
water_depth = 0.3
initial_velocity = [1.0, 0.0, 0.0]
[turbulence]
model = "smagorinsky"
[boundaries]
x_min = {{ type = "periodic" }}
x_max = {{ type = "periodic" }}
y_min = {{ type = "no_slip" }}
y_max = {{ type = "no_slip" }}
z_max = {{ type = "atmosphere" }}
[bed]
type = "grains"
grain_diameter = 0.03
layers = 1
arrangement = "hexagonal"
[grains]
density = 2650.0
count = 50
seed = 5
placement = "random"
region = {{ lower = [0.0, 0.0, 0.04], upper = [0.64, 0.32, 0.30] }}
[[grains.classes]]
name = "D40"
diameter = 0.040
[[grains.classes]]
name = "D50"
diameter = 0.050
[[grains.classes]]
name = "D70"
diameter = 0.070
[contact]
model = "hooke"
normal_stiffness = 1.0e5
restitution = 0.3
friction = 0.6
[time]
end = {end}
dt = {dt}
[output]
interval = {end}
vtk = false
contacts = false
fields = ["velocity"]
[coupling]
fluid = "{fluid}"
dem = "{dem}"
ranks = {ranks}
timeout = 300.0
"""


class Recorder:
    """Callback: per-step wall times of the loop and the engines' own timings."""

    def __init__(self) -> None:
        self.steps: list[dict[str, float]] = []
        self.last = time.perf_counter()
        self.phase_before: dict[str, float] = {}

    def __call__(self, sim: Simulation) -> None:
        now = time.perf_counter()
        step = sim.coupling
        row = {k: v - self.phase_before.get(k, 0.0) for k, v in step.timings.items()}
        self.phase_before = dict(step.timings)
        row["total"] = now - self.last
        fluid = sim.fluid.diagnostics()
        row["fluid_own"] = float(fluid.get("step_seconds", np.nan))
        row["exchange"] = float(fluid.get("exchange_seconds", np.nan))
        dem = sim.dem.diagnostics()
        row["dem_own"] = float(dem.get("last_run_seconds", np.nan))
        row["position"] = sim.coupling.position.copy()
        row["fluid_force"] = sim.coupling.fluid_force.copy()  # "force" is the reduction's time
        self.steps.append(row)
        self.last = time.perf_counter()


def run(fluid: str, dem: str, ranks: int, steps: int, cell: float, dt: float, workdir: Path) -> Recorder:
    case = loads_case(CASE.format(cell=cell, end=steps * dt, dt=dt, fluid=fluid, dem=dem, ranks=ranks),
                      source="coupled_step")
    rec = Recorder()
    out = workdir / f"{fluid}-{dem}-{ranks}"
    sim = Simulation(case, out, progress=False, callbacks=[rec], checkpoint_interval=float("inf"))
    sim.run()
    return rec


def split(rec: Recorder, skip: int) -> dict[str, float]:
    rows = rec.steps[skip:]
    keys = ("total", "fluid", "fluid_own", "exchange", "force", "dem", "dem_own", "bodies", "solid_map", "solid_write")
    out = {}
    for k in keys:
        values = np.array([r[k] for r in rows], dtype=np.float64)
        out[k] = 1e3 * float(values[np.isfinite(values)].mean()) if np.isfinite(values).any() else float("nan")
    return out


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--cell", type=float, default=0.008)
    parser.add_argument("--dt", type=float, default=1e-3)
    args = parser.parse_args()
    print(f"coupled_step: {args.steps} steps of {args.dt:g} s, cell {args.cell} m; load {os.getloadavg()}")
    skip = 2  # the first steps carry start-up (JIT, OpenFOAM's first solves)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        results = {}
        os.environ["NUMBA_NUM_THREADS"] = os.environ.get("NUMBA_NUM_THREADS", "2")
        results["native/native"] = run("native", "native", 1, args.steps, args.cell, args.dt, work)
        for ranks in (1, 2):
            results[f"openfoam/liggghts {ranks} rank(s)"] = run("openfoam", "liggghts", ranks, args.steps, args.cell,
                                                               args.dt, work)
    print("\nper coupled step (ms)   total    fluid [own  exch]   force     dem [own]   bodies  solid_map  solid_write")
    splits = {}
    for name, rec in results.items():
        s = split(rec, skip)
        splits[name] = s
        print(f"{name:24s} {s['total']:7.1f} {s['fluid']:8.1f} [{s['fluid_own']:6.1f} {s['exchange']:5.1f}] "
              f"{s['force']:7.2f} {s['dem']:8.2f} [{s['dem_own']:5.2f}] {s['bodies']:7.2f} {s['solid_map']:9.2f} "
              f"{s['solid_write']:10.2f}")
    native = results["native/native"].steps
    print("\ndifference from native/native (relative to the native range over the run)")
    for name, rec in results.items():
        if name == "native/native":
            continue
        pos = np.array([r["position"] for r in rec.steps]) - np.array([r["position"] for r in native])
        force = np.array([r["fluid_force"] for r in rec.steps]) - np.array([r["fluid_force"] for r in native])
        scale_x = np.ptp(np.array([r["position"] for r in native]), axis=0).max() or 1.0
        scale_f = np.abs(np.array([r["fluid_force"] for r in native])).max() or 1.0
        print(f"{name:24s} position RMS {np.sqrt(np.mean(pos**2)):.3e} m (max {np.abs(pos).max():.3e} m, "
              f"range {scale_x:.3e} m); fluid force RMS {np.sqrt(np.mean(force**2)) / scale_f:.3e} "
              f"(max {np.abs(force).max() / scale_f:.3e}) of the largest native force")
    ext = splits["openfoam/liggghts 2 rank(s)"]
    own = ext["fluid_own"] + (ext["dem_own"] if np.isfinite(ext["dem_own"]) else ext["dem"])
    overhead = max(0.0, (ext["total"] - own) / ext["total"])
    ratio = ext["total"] / splits["native/native"]["total"]
    print(f"load after: {os.getloadavg()}")
    print(f"RESULT external_coupling_overhead={overhead:.3f}")
    print(f"RESULT native_over_external_coupled={ratio:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
