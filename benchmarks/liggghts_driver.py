"""Per-step cost of driving LIGGGHTS from Python for 1000 clumps (cases/bed_pour.toml).

Measures, through the worker process (what the orchestrator pays), the DEM step alone
(``run N pre no post no``), one DEM step per call, reading the per-body state and
writing per-body fluid forces and torques, and prints them side by side with ratios.
The last line is ``RESULT liggghts_driver_ms_per_step=<ms>``: the overhead per coupling
step of reading the state and writing the loads (ms).

Usage: ``python benchmarks/liggghts_driver.py [--repeats 50]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from coupler.case import load_case
from coupler.liggghts.run import open_session

REPO = Path(__file__).resolve().parents[1]


def _time(call, repeats: int) -> float:
    start = time.perf_counter()
    for _ in range(repeats):
        call()
    return 1e3 * (time.perf_counter() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    case = load_case(REPO / "cases" / "bed_pour.toml")
    with tempfile.TemporaryDirectory(prefix="liggghts_driver_") as tmp:
        started = time.perf_counter()
        dem, inp = open_session(case, tmp, thermo_every=100000)
        setup_s = time.perf_counter() - started
        try:
            n = inp.bodies.count
            n_spheres = sum(inp.bodies.templates[int(c)].n_spheres for c in inp.bodies.class_index)
            rng = np.random.default_rng(1)
            force = rng.normal(scale=1e-3, size=(n, 3))
            torque = rng.normal(scale=1e-6, size=(n, 3))
            dem.call("advance", 10)
            many = 10 * args.repeats
            start = time.perf_counter()
            dem.call("advance", many)
            step_batch = 1e3 * (time.perf_counter() - start) / many
            step_single = _time(lambda: dem.call("advance", 1), args.repeats)
            read_state = _time(lambda: dem.call("state"), args.repeats)
            read_motion = _time(lambda: dem.call("motion"), args.repeats)
            write_loads = _time(lambda: dem.call("set_fluid_loads", force, torque), args.repeats)
            coupled = _time(lambda: (dem.call("state"), dem.call("set_fluid_loads", force, torque),
                                     dem.call("advance", 1)), args.repeats)
        finally:
            dem.close()
    overhead = read_state + write_loads
    print(f"LIGGGHTS driver, {n} clumps ({n_spheres} spheres), setup {setup_s:.1f} s, {args.repeats} repeats")
    print(f"{'operation':<44} {'ms':>9} {'x DEM step':>11}")
    rows = [
        ("DEM step (batch of run N pre no post no)", step_batch),
        ("DEM step, one call per step", step_single),
        ("read state (pose, velocities, mass, inertia)", read_state),
        ("read motion only (xcm, vcm, angmom)", read_motion),
        ("write fluid force + torque", write_loads),
        ("read + write (coupling overhead)", overhead),
        ("full coupling step (read, write, 1 step)", coupled),
    ]
    for name, value in rows:
        print(f"{name:<44} {value:9.3f} {value / step_batch:11.2f}")
    print(f"RESULT liggghts_driver_ms_per_step={overhead:.3f}")


if __name__ == "__main__":
    main()
