"""Per-coupling-step cost of driving LIGGGHTS from Python for 1000 clumps (cases/bed_pour.toml).

What the orchestrator pays per coupling step of one DEM step, through the worker process:

* ``LiggghtsParticipant`` (shared memory, one message per step): write ``fluid_force`` and
  ``fluid_torque``, ``advance`` one DEM step, read ``position``, ``quaternion``,
  ``velocity`` and ``omega``; and the same split into its parts;
* the pickled worker calls it replaces (``state``, ``set_fluid_loads``, ``advance``), for
  comparison;
* the DEM step alone (a batch of ``run N pre no post no``);
* the participant's coupling step with the direct views of LIGGGHTS's per-body arrays off
  (every read and write through the coupling interface's copies, as before the views), and
  with the worker polling 0.2 ms after each answer before it sleeps, for comparison: the
  three in turn over five rounds, medians reported.

The last line is ``RESULT liggghts_driver_ms_per_step=<ms>``: the driving overhead of one
coupling step, i.e. the participant's full coupling step minus the DEM step (batch), both
measured in this run. Print ``uptime`` beside the figures: the machine is shared.

Usage: ``python benchmarks/liggghts_driver.py [--repeats 200]``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from coupler.case import load_case  # noqa: E402
from coupler.liggghts.participant import LiggghtsParticipant  # noqa: E402
from coupler.liggghts.run import open_session  # noqa: E402

#: The worker's busy poll after each answer tried in the last row (s).
CHILD_SPIN = 2.0e-4
#: Rounds of the views-on / views-off / spin comparison (medians are reported).
ROUNDS = 5


def _time(call, repeats: int) -> float:
    """Mean wall time of ``call`` (ms), after one call not timed."""
    call()
    start = time.perf_counter()
    for _ in range(repeats):
        call()
    return 1e3 * (time.perf_counter() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    repeats = args.repeats
    case = load_case(REPO / "cases" / "bed_pour.toml")
    rng = np.random.default_rng(1)
    with tempfile.TemporaryDirectory(prefix="liggghts_driver_") as tmp:
        started = time.perf_counter()
        dem = LiggghtsParticipant(Path(tmp) / "participant")
        dem.initialize(case)
        setup_s = time.perf_counter() - started
        try:
            n = dem.n_bodies
            n_spheres = len(dem.read("sphere_radius"))
            dt = dem.substep_dt()
            forces = [rng.normal(scale=1e-3, size=(n, 3)) for _ in range(2)]
            torques = [rng.normal(scale=1e-6, size=(n, 3)) for _ in range(2)]
            dem.advance(10 * dt)
            many = 10 * repeats
            t0 = time.perf_counter()
            dem.advance(many * dt)
            step_batch = 1e3 * (time.perf_counter() - t0) / many
            flip = [0]

            def write() -> None:
                k = flip[0] = 1 - flip[0]
                dem.write("fluid_force", forces[k])
                dem.write("fluid_torque", torques[k])

            def read() -> None:
                for name in ("position", "quaternion", "velocity", "omega"):
                    dem.read(name)

            def coupling_step() -> None:
                write()
                dem.advance(dt)
                read()

            worker = dem._worker

            def inside(label: str) -> None:
                load_s, run_s, read_s, count = worker.call("exchange_timings")
                split[label] = tuple(1e3 * v / max(count, 1) for v in (load_s, run_s, read_s))

            split: dict[str, tuple[float, ...]] = {}
            worker.call("exchange_timings")
            advance_same = _time(lambda: dem.advance(dt), repeats)
            inside("same")
            advance_new = _time(lambda: (write(), dem.advance(dt)), repeats)
            inside("new")
            write_only = _time(write, repeats)

            def read_fresh() -> None:
                dem._derived = {}  # as after a step: quaternion and omega recomputed
                read()

            read_motion = _time(read_fresh, repeats)
            if not worker.call("direct_access"):
                print("note: the direct views of LIGGGHTS's per-body arrays are not in use")
            # views on, views off and the child's spin in turn, ROUNDS times: the medians (the
            # worker's `run 1` swings by tenths of a millisecond from one batch to the next)
            per_round = max(repeats // ROUNDS, 1)
            times: dict[str, list[float]] = {"coupled": [], "copies": [], "spin": []}
            sums = {"coupled": [0.0, 0.0, 0.0, 0], "copies": [0.0, 0.0, 0.0, 0]}
            for _ in range(ROUNDS):
                for label, views, spin in (("coupled", True, 0.0), ("copies", False, 0.0), ("spin", True, CHILD_SPIN)):
                    worker.call("direct_access", views)
                    worker.set_child_spin(spin)
                    worker.call("exchange_timings")
                    times[label].append(_time(coupling_step, per_round))
                    if label in sums:
                        got = worker.call("exchange_timings")
                        sums[label] = [a + b for a, b in zip(sums[label], got, strict=True)]
            worker.set_child_spin(0.0)
            worker.call("direct_access", True)
            for label, (load_s, run_s, read_s, count) in sums.items():
                split[label] = tuple(1e3 * v / max(count, 1) for v in (load_s, run_s, read_s))
            coupled, copies, child_spin = (float(np.median(times[k])) for k in ("coupled", "copies", "spin"))
            contact_force = _time(lambda: (dem._derived.pop("contact_force", None), dem.read("contact_force")),
                                  repeats)
        finally:
            dem.finalize()
        # the pickled calls of the earlier driver, on the same scene
        old, _ = open_session(case, Path(tmp) / "calls", thermo_every=100000, check_overlaps=False)
        try:
            old.call("advance", 10, steps=10)
            f, t = forces[0], torques[0]
            old_state = _time(lambda: old.call("state"), repeats)
            old_motion = _time(lambda: old.call("motion"), repeats)
            old_write = _time(lambda: old.call("set_fluid_loads", f, t), repeats)
            old_coupled = _time(lambda: (old.call("set_fluid_loads", f, t), old.call("advance", 1, steps=1),
                                         old.call("state")), repeats)
        finally:
            old.close()
    overhead = coupled - step_batch
    load = os.getloadavg()
    print(f"LIGGGHTS driver, {n} clumps ({n_spheres} spheres), setup {setup_s:.1f} s, {repeats} repeats, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"{'operation':<62} {'ms':>8} {'x DEM step':>11}")
    rows = [
        ("DEM step (batch of run N pre no post no)", step_batch),
        ("participant: advance 1 step, loads unchanged", advance_same),
        ("participant: write loads + advance 1 step (loads changed)", advance_new),
        ("participant: write fluid_force + fluid_torque (kept here)", write_only),
        ("participant: read position, quaternion, velocity, omega", read_motion),
        ("participant: read contact_force (asks the worker)", contact_force),
        ("participant: coupling step (write, advance 1, read), median", coupled),
        ("  in the worker: apply the loads", split["coupled"][0]),
        ("  in the worker: run 1 pre no post no", split["coupled"][1]),
        ("  in the worker: write the motion into shared memory", split["coupled"][2]),
        ("  socket round trip + orchestrator side (the rest)", coupled - sum(split["coupled"])),
        ("  driving overhead = coupling step - DEM step", overhead),
        ("participant: coupling step, direct views off (copies)", copies),
        ("  in the worker: apply the loads", split["copies"][0]),
        ("  in the worker: run 1 pre no post no", split["copies"][1]),
        ("  in the worker: write the motion into shared memory", split["copies"][2]),
        ("  driving overhead, views off", copies - step_batch),
        (f"participant: coupling step, worker polls {1e3 * CHILD_SPIN:g} ms before sleeping", child_spin),
        ("pickled calls: state (pose, velocities, mass, inertia)", old_state),
        ("pickled calls: motion (xcm, vcm, angmom)", old_motion),
        ("pickled calls: set_fluid_loads", old_write),
        ("pickled calls: coupling step (set loads, advance 1, state)", old_coupled),
        ("  their overhead = coupling step - DEM step", old_coupled - step_batch),
    ]
    for name, value in rows:
        print(f"{name:<62} {value:8.3f} {value / step_batch:11.2f}")
    print(f"overhead, participant over pickled calls: {overhead / max(old_coupled - step_batch, 1e-9):.2f}")
    print(f"overhead, views on over views off: {overhead / max(copies - step_batch, 1e-9):.2f}")
    print(f"RESULT liggghts_driver_ms_per_step={overhead:.3f}")


if __name__ == "__main__":
    main()
