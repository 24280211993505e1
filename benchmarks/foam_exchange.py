"""Exchange overhead of the OpenFOAM coupling against the solver's own step time.

interFoam (free surface at 70 % of a closed box, a solid block moving at 0.05 m/s imposed by
the coupler plugin) at about 20k, 100k and 400k cells, with coupler's Python end answering
every step over each transport. Per step, OpenFOAM measures the wall time of the exchange
(force density in the solid cells, send p U rho f, wait for and apply alpha.solid and Us) and
of the solver step between two exchanges; the table gives their medians and ratio, and the
part of the exchange OpenFOAM spent waiting for the Python end's reply (its work, the transfer
back and the two process wake-ups, which dominate on a loaded machine).

Every transport runs as the coupled loop configures it (the state's arrays through a mapped
file in /dev/shm, the socket or message file carrying header and meta); the row
``file-noshm`` is the file transport with the arrays in the message files too (what a folder
shared by hosts needs), printed for comparison and left out of the RESULT.

A second table (``--participant``, on by default) drives the same kind of scene through
:class:`coupler.foam.participant.FoamParticipant`, as the simulation loop does (write the solid
in lattice order, ``advance(dt)`` with the step in the solid message, read ``reset_force`` and
``force_density`` back on the lattice): OpenFOAM's solver step, the exchange round trip as
OpenFOAM measures it, and the participant's own Python work per step (reordering, sparse
packing, unpacking), at 27^3 and 47^3 cells.

Usage::

    python benchmarks/foam_exchange.py [--steps 20] [--sizes 27,47,74] [--transports unix,tcp,file,file-noshm]
        [--participant-sizes 27,47]

Last line: ``RESULT foam_exchange_fraction=<largest exchange / step ratio of unix, tcp, file>``
(goal <= 0.05).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coupler.foam.exchange import TRANSPORTS, FoamExchange  # noqa: E402
from coupler.foam.setup import ensure_plugin  # noqa: E402
from tests.integration.foam_box_case import foam_env, write_box_case  # noqa: E402


def run_one(n: int, transport: str, steps: int, plugin: Path, work: Path) -> tuple[int, float, float, float]:
    """One coupled interFoam run of ``steps`` steps on n^3 cells: (cells, exchange s, wait s, step s)."""
    length = (0.1, 0.1, 0.1)
    name, _, variant = transport.partition("-")
    with FoamExchange(name, work / f"run_{n}_{transport}", timeout=300.0, shared_memory=variant != "noshm") as ex:
        case = write_box_case(work / f"case_{n}_{transport}", (n, n, n), length, plugin, steps=steps, dt=5e-4,
                              water_level=0.07, function_object=ex.function_object_text(plugin))
        log = case.root / "log.interFoam"
        with log.open("w") as handle:
            proc = subprocess.Popen(["interFoam", "-case", str(case.root)], stdout=handle, stderr=subprocess.STDOUT,
                                    env=foam_env())
        try:
            ex.attach(proc, log)
            geo = ex.accept()
            c = geo.centres
            alpha = np.all(np.abs(c - [0.05, 0.05, 0.03]) < 0.015, axis=1).astype(float)
            us = np.zeros((geo.n_cells, 3))
            us[alpha > 0] = (0.05, 0.0, 0.0)
            ex.send_solid(alpha, us)
            exchange, wait, step = [], [], []
            while (state := ex.receive()) is not None:
                ex.send_solid(alpha, us)
                if state.time_index > 1:  # the first step includes the solver's set-up
                    exchange.append(state.exchange_seconds)
                    wait.append(state.wait_seconds)
                    step.append(state.step_seconds)
            proc.wait(timeout=300)
        finally:
            if proc.poll() is None:
                proc.kill()
    return geo.n_cells, float(np.median(exchange)), float(np.median(wait)), float(np.median(step))


def run_participant(n: int, steps: int, plugin: Path, work: Path) -> dict[str, float]:
    """A held-then-moving sphere through :class:`FoamParticipant` on n^3 cells of 4 mm: medians (s)."""
    from coupler.case import loads_case
    from coupler.foam.participant import FoamParticipant

    size = n * 0.004
    case = loads_case(f"""
name = "bench"
[domain]
lower = [0.0, 0.0, 0.0]
upper = [{size!r}, {size!r}, {size!r}]
cell_size = 0.004
[fluid]
free_surface = true
water_depth = {0.7 * size!r}
[time]
end = 1.0
[coupling]
fluid = "openfoam"
reset = "limit"
timeout = 300
""")
    fluid = FoamParticipant(work / f"participant_{n}", plugin=plugin)
    try:
        fluid.initialize(case)
        lattice = fluid.cell_lattice()
        axes = np.meshgrid(*(lattice.axis(a) for a in range(3)), indexing="ij")
        centre = 0.5 * size
        alpha = (sum((x - centre) ** 2 for x in axes) < 0.02**2).astype(float)  # a 40 mm sphere, cell sampled
        us = np.zeros(lattice.shape + (3,))
        us[alpha > 0] = (0.05, 0.0, 0.0)
        python, advance, step, exchange = [], [], [], []
        for i in range(steps):
            t0 = time.perf_counter()
            fluid.write("solid_fraction", {"cell": alpha})
            fluid.write("solid_velocity", {"cell": us})
            t1 = time.perf_counter()
            fluid.advance(5e-4)
            t2 = time.perf_counter()
            fluid.read("reset_force")
            fluid.read("force_density")
            fluid.read("fluid_density")
            t3 = time.perf_counter()
            state = fluid.state
            assert state is not None
            if i > 1:  # the first steps include the solver's set-up
                python.append((t1 - t0) + (t3 - t2))
                advance.append(t2 - t1)
                step.append(state.step_seconds)
                exchange.append(state.exchange_seconds)
        t0 = time.perf_counter()
        fluid.read("pressure")
        pull = time.perf_counter() - t0
        cells = lattice.size
    finally:
        fluid.finalize()
    return {"cells": cells, "python": float(np.median(python)), "advance": float(np.median(advance)),
            "step": float(np.median(step)), "exchange": float(np.median(exchange)), "pull": pull}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20, help="steps per run (at most 8 above 200k cells)")
    parser.add_argument("--sizes", default="27,47,74", help="cells per edge of the cubic box")
    parser.add_argument("--transports", default=",".join((*TRANSPORTS, "file-noshm")))
    parser.add_argument("--participant-sizes", default="27,47", help="cells per edge for the participant table "
                        "('' for none)")
    args = parser.parse_args()
    plugin = ensure_plugin()
    sizes = [int(s) for s in args.sizes.split(",")]
    transports = args.transports.split(",")
    print(f"interFoam + coupler plugin, {args.steps} steps per run (8 above 200k cells; first excluded), "
          "medians per step")
    print(f"{'cells':>8} {'transport':>10} {'solver step ms':>15} {'exchange ms':>12} {'of it waiting':>14} "
          f"{'exchange/step':>14}")
    fractions = []
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="coupler_bench_") as tmp:
        for n in sizes:
            for transport in transports:
                steps = args.steps if n**3 < 200_000 else min(args.steps, 8)
                cells, exchange, wait, step = run_one(n, transport, steps, plugin, Path(tmp))
                if transport in TRANSPORTS:
                    fractions.append(exchange / step)
                print(f"{cells:>8} {transport:>10} {1e3 * step:>15.1f} {1e3 * exchange:>12.2f} {1e3 * wait:>14.2f} "
                      f"{exchange / step:>14.4f}", flush=True)
        if args.participant_sizes:
            print("\nFoamParticipant (interFoam, unix transport, limit reset of a 40 mm sphere moving at 0.05 m/s), "
                  "medians per step")
            print(f"{'cells':>8} {'solver step ms':>15} {'exchange ms':>12} {'advance() ms':>13} "
                  f"{'python ms':>10} {'pull p ms':>10}")
            for n in (int(v) for v in args.participant_sizes.split(",")):
                r = run_participant(n, args.steps, plugin, Path(tmp))
                print(f"{int(r['cells']):>8} {1e3 * r['step']:>15.1f} {1e3 * r['exchange']:>12.2f} "
                      f"{1e3 * r['advance']:>13.1f} {1e3 * r['python']:>10.2f} {1e3 * r['pull']:>10.2f}", flush=True)
    print(f"(wall {time.perf_counter() - start:.0f} s)")
    print(f"RESULT foam_exchange_fraction={max(fractions):.4f}")


if __name__ == "__main__":
    main()
