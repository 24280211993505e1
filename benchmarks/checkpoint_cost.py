"""What checkpoints cost: the write time of one checkpoint against the steps it protects, on the flume.

For the shipped gravel flume (native/native, from its settled bed) at 0.02 m and 0.01 m cells: a
short run gives the mean wall time and length of a coupled step, hence the steps per output interval
of the shipped case;
then a checkpoint (the whole state of the loop, the fluid, the DEM and the coupling, pickled,
fsynced and renamed) is written five times and timed. The overhead at the default interval
(``CHECKPOINT_FRAMES`` output intervals) is

    t_checkpoint / (CHECKPOINT_FRAMES * steps per output interval * t_step).

Printed: cells, checkpoint size, write time, step time, the overhead per resolution; the last line is
``RESULT checkpoint_overhead=<overhead at 0.01 m>`` (goal <= 0.02). The load average is printed.

Then LIGGGHTS on 1 against 2 MPI ranks (``coupling.dem_ranks``, issue 12): a 10k-clump pour
(``cases/bed_pour.toml`` scaled to 10 000 grains in a box ten times larger) stepped ``DEM_STEPS``
steps on each, side by side in one run (insertion not timed), printed as steps/s and the speed-up.
``--liggghts`` runs only that part (no RESULT line).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coupler.case import CHECKPOINT_FRAMES, load_case  # noqa: E402
from coupler.simulation import Simulation  # noqa: E402

CASE = Path(__file__).resolve().parents[1] / "cases" / "gravel_flume.toml"
POUR = Path(__file__).resolve().parents[1] / "cases" / "bed_pour.toml"
#: The 10k-clump pour: bed_pour.toml's grains in a box ten times its volume.
POUR_10K = ["grains.count=10000", "domain.upper=[2.0, 1.25, 4.8]",
            "grains.region={ lower = [0.0, 0.0, 0.05], upper = [2.0, 1.25, 4.8] }"]
DEM_STEPS = 500


def measure(cell: float, end: float, interval: float, work: Path) -> dict[str, float]:
    case = load_case(CASE, [f"domain.cell_size={cell}", f"time.end={end}", f"output.interval={interval}",
                            "output.vtk=false"])
    sim = Simulation(case, work / f"run_{cell}", progress=False, checkpoint_interval=float("inf"))
    started = time.perf_counter()
    summary = sim.run()
    wall = time.perf_counter() - started
    steps = summary["steps"]
    step_s = summary["loop_wall_s"] / max(steps, 1)
    # the participants are finalized by run(); rebuild a simulation at the end state to time the writes
    sim2 = Simulation(case, work / f"ckpt_{cell}", progress=False, checkpoint_interval=float("inf"))
    sim2._start()
    sim2._open_output()
    times, size = [], 0
    for _ in range(5):
        t0 = time.perf_counter()
        path = sim2.write_checkpoint()
        times.append(time.perf_counter() - t0)
        size = path.stat().st_size
    sim2._close()
    shipped = load_case(CASE).output_interval  # the interval the shipped case writes frames at
    per_interval = shipped / (end / max(steps, 1))
    ckpt = sorted(times)[len(times) // 2]
    overhead = ckpt / (CHECKPOINT_FRAMES * per_interval * step_s)
    return {"cells": sim.fluid.cell_lattice().size, "size_mb": size / 1e6, "checkpoint_s": ckpt, "step_s": step_s,
            "steps_per_interval": per_interval, "overhead": overhead, "wall_s": wall}


def liggghts_ranks(n_steps: int = DEM_STEPS) -> dict[int, dict[str, float]]:
    """LIGGGHTS steps/s of the 10k-clump pour on 1 and on 2 ranks, printed side by side."""
    from coupler.liggghts.run import run_liggghts_steps

    rows = {}
    for ranks in (1, 2):
        case = load_case(POUR, [*POUR_10K, f"coupling.dem_ranks={ranks}"])
        rows[ranks] = run_liggghts_steps(case, n_steps)
    print(f"LIGGGHTS 10k-clump pour ({int(rows[1]['n_bodies'])} clumps, {int(rows[1]['n_spheres'])} spheres, "
          f"{n_steps} steps), load {os.getloadavg()}")
    print(f"{'ranks':>5} {'steps/s':>9} {'sphere-steps/s':>15} {'speed-up':>9}")
    for ranks, r in rows.items():
        print(f"{ranks:5d} {r['steps_per_s']:9.1f} {r['sphere_steps_per_s']:15.3e} "
              f"{r['steps_per_s'] / rows[1]['steps_per_s']:9.2f}")
    return rows


def main() -> int:
    if "--liggghts" in sys.argv[1:]:
        liggghts_ranks()
        return 0
    print(f"checkpoint_cost: load {os.getloadavg()}")
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        rows[0.02] = measure(0.02, 0.1, 0.05, work)
        rows[0.01] = measure(0.01, 0.02, 0.01, work)
    print(f"{'cell (m)':>8} {'cells':>8} {'ckpt MB':>8} {'write s':>8} {'step s':>8} {'steps/frame':>11} "
          f"{'overhead':>9}")
    for cell, r in rows.items():
        print(f"{cell:8.3f} {r['cells']:8d} {r['size_mb']:8.2f} {r['checkpoint_s']:8.3f} {r['step_s']:8.3f} "
              f"{r['steps_per_interval']:11.1f} {r['overhead']:9.2e}")
    print(f"default interval: {CHECKPOINT_FRAMES} output intervals; load after {os.getloadavg()}")
    liggghts_ranks()
    print(f"RESULT checkpoint_overhead={rows[0.01]['overhead']:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
