"""DEM throughput: native (numba) against LIGGGHTS 3.8 on the same pour to rest, phase by phase.

Run: ``python benchmarks/dem_throughput.py [--cores 1,2] [--repeats N] [--hooke] [--tables] [--no-liggghts]``.

1. The same scene on both engines: 1000 clumps of 5 spheres (five classes, D = 40-120 mm,
   one 5-sphere template per class, the same templates, bodies, walls, contact model and
   parameters, the same step) poured to rest: 8 chunks of 2000 steps (1.35 s), each timed,
   with the native contact count at its end; the phases free fall (chunks 1-2), impact
   (3-5) and settled (6-8) and the whole pour. Like for like: native on n numba threads
   against LIGGGHTS on n MPI ranks, n = 1 and 2; LIGGGHTS without the coupling fixes
   (``couple/cfd``, ``couple/cfd/force``), which a DEM-only scene does not need.
2. ``--tables``: the cell-list sort (bitonic, counting, numpy argsort, N = 2^10 ... 2^20) and
   the native cost per step for 1k, 10k and 100k bodies.

The machine is shared: every table line states the load average. The last line is
``RESULT dem_native_over_liggghts=<worst>``: the worst of native speed / LIGGGHTS speed
(>= 1: native at least as fast) over {settled, whole pour} x {1, 2} cores, Hertz.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coupler.case import loads_case  # noqa: E402
from coupler.native.dem import Clump, ContactLaw, DemModel  # noqa: E402
from coupler.native.dem.neighbours_kernels import bitonic_argsort, counting_argsort  # noqa: E402

CASE = """
name = "bench_pour"
description = "1000 five-sphere clumps falling into a 1 m x 0.5 m box (benchmark)"
[domain]
lower = [0.0, 0.0, 0.0]
upper = [1.0, 0.5, 2.4]
cell_size = 0.05
[grains]
density = 2650.0
count = 1000
fraction_basis = "mass"
seed = 3
placement = "random"
{classes}
[boundaries]
z_max = {{ type = "atmosphere" }}
[contact]
model = "{model}"
normal_stiffness = 1.0e6
youngs_modulus = 5.0e7
poisson_ratio = 0.25
restitution = 0.3
friction = 0.5
[time]
end = 1.0
[output]
vtk = false
contacts = false
"""

#: A 5-sphere clump (a flattened cross), scaled per class to its equivalent diameter.
FIVE = ("[[0.0, 0.0, 0.0, 0.5], [0.45, 0.0, 0.0, 0.4], [-0.45, 0.0, 0.0, 0.4], "
        "[0.0, 0.35, 0.05, 0.35], [0.0, -0.35, -0.05, 0.35]]")


def bench_case(model: str):
    classes = "".join(
        f'[[grains.classes]]\nname = "D{round(d * 1000)}"\ndiameter = {d}\nshape = "spheres"\nspheres = {FIVE}\n'
        for d in (0.04, 0.05, 0.07, 0.09, 0.12))
    return loads_case(CASE.format(classes=classes, model=model), source="bench_pour.toml")


#: The pour to rest: CHUNKS timed chunks of CHUNK_STEPS steps each (16,000 steps, 1.4 s: the bed is at rest).
CHUNKS = 8
CHUNK_STEPS = 2000

#: Phases of the pour (chunk ranges, fixed in advance from the native contact count of the Hertz pour:
#: ~0 contacts per sphere in the first two chunks, the bed forming in chunks 3-5, ~3,400 contacts
#: changing little after).
PHASES = (("free fall", 0, 2), ("impact", 2, 5), ("settled", 5, 8))


def pour_native(case, threads: int, chunks: int = CHUNKS, chunk_steps: int | None = None) -> dict:
    """Native pour to rest on ``threads`` numba threads: wall time (s) of each chunk, contacts at its end."""
    chunk_steps = chunk_steps or CHUNK_STEPS
    model = DemModel.from_case(case, threads=threads)
    dt = model.stable_dt()
    model.step(dt, 1)  # compile / warm up (the compiled kernels are cached on disk)
    wall, contacts = [], []
    for _ in range(chunks):
        t0 = time.perf_counter()
        model.step(dt, chunk_steps)
        wall.append(time.perf_counter() - t0)
        contacts.append(len(model.contacts()[0]))
    return {"wall": wall, "contacts": contacts, "n_spheres": model.n_spheres, "dt_s": dt,
            "rebuilds": model.rebuilds}


def pour_liggghts(case, ranks: int, chunks: int = CHUNKS, chunk_steps: int | None = None) -> dict | None:
    """LIGGGHTS pour to rest on ``ranks`` MPI ranks (setup and insertion not timed): wall time (s) per chunk."""
    chunk_steps = chunk_steps or CHUNK_STEPS
    import tempfile

    from coupler.liggghts.run import open_session

    lean = case.model_copy(update={"fluid": None,
                                   "coupling": case.coupling.model_copy(update={"dem_ranks": ranks})})
    try:
        with tempfile.TemporaryDirectory(prefix="dem_pour_") as tmp:
            # no coupling fixes in the timed steps: none in the input on one rank (the views place the
            # bodies); on several the interface places them, then the fixes go and a `run 1` (with
            # setup, which rebuilds LIGGGHTS's lists of fixes) follows (coupler.liggghts.writer.COUPLING_FIXES)
            worker, inp = open_session(lean, tmp, thermo_every=chunk_steps, data_interface=ranks > 1)
            try:
                if ranks > 1:
                    for fix in ("cfdforce", "cfd"):
                        worker.call("command", f"unfix {fix}")
                    worker.call("command", "run 1", steps=1)
                else:
                    worker.call("advance", 1, steps=1)
                wall = []
                for _ in range(chunks):
                    t0 = time.perf_counter()
                    worker.call("advance", chunk_steps, steps=chunk_steps)
                    wall.append(time.perf_counter() - t0)
            finally:
                worker.close()
            return {"wall": wall, "dt_s": inp.dt, "input": inp.text}
    except Exception as exc:  # noqa: BLE001 - report why LIGGGHTS could not run, keep the native numbers
        print(f"LIGGGHTS ({ranks} ranks) not run: {type(exc).__name__}: {exc}")
        return None


def load() -> str:
    """The 1-minute load average (the machine is shared)."""
    return f"{os.getloadavg()[0]:.2f}"


def pour_table(model: str, cores: tuple[int, ...], use_liggghts: bool, repeats: int) -> list[float]:
    """Pour to rest, phase by phase, native on n threads against LIGGGHTS on n ranks; returns the ratios
    (native speed / LIGGGHTS speed) of the settled phase and of the whole pour for every core count."""
    case = bench_case(model)
    worst: list[float] = []
    for n in cores:
        best_native: list[float] | None = None
        best_lig: list[float] | None = None
        loads = [load()]
        for _ in range(repeats):
            nat = pour_native(case, threads=n)
            best_native = nat["wall"] if best_native is None else list(map(min, best_native, nat["wall"]))
            loads.append(load())
            lig = pour_liggghts(case, ranks=n) if use_liggghts else None
            if lig is not None:
                best_lig = lig["wall"] if best_lig is None else list(map(min, best_lig, lig["wall"]))
                if abs(lig["dt_s"] - nat["dt_s"]) > 1e-12 * nat["dt_s"]:
                    print(f"# warning: steps differ, native {nat['dt_s']:.6g} s, LIGGGHTS {lig['dt_s']:.6g} s")
            loads.append(load())
        lig_wall = best_lig if best_lig is not None else [float("nan")] * CHUNKS
        print(f"\n# {model}: pour to rest, {nat['n_spheres']} spheres, dt {nat['dt_s']:.4g} s, {CHUNKS} x "
              f"{CHUNK_STEPS} steps; native on {n} numba thread(s) against LIGGGHTS on {n} MPI rank(s); best of "
              f"{repeats}; load average {' -> '.join(loads)}; native list rebuilds {nat['rebuilds']}")
        print(f"{'chunk':>5} {'steps':>13} {'contacts':>9} {'native s':>9} {'LIGGGHTS s':>11} {'native/LIGGGHTS':>16}")
        for c in range(CHUNKS):
            print(f"{c + 1:>5} {c * CHUNK_STEPS:>6}-{(c + 1) * CHUNK_STEPS:<6} {nat['contacts'][c]:>9} "
                  f"{best_native[c]:>9.3f} {lig_wall[c]:>11.3f} {lig_wall[c] / best_native[c]:>16.2f}")
        print(f"{'phase':>12} {'native s':>9} {'LIGGGHTS s':>11} {'native/LIGGGHTS':>16}")
        for name, lo, hi in (*PHASES, ("whole pour", 0, CHUNKS)):
            tn = sum(best_native[lo:hi])
            tl = sum(lig_wall[lo:hi])
            print(f"{name:>12} {tn:>9.3f} {tl:>11.3f} {tl / tn:>16.2f}")
            if name in ("settled", "whole pour"):
                worst.append(tl / tn)
    return worst


def sort_table() -> None:
    print("\n# cell-list sort (random cell ids, 1/8 as many cells as keys), ms per sort")
    print(f"{'N':>9} {'bitonic':>10} {'counting':>10} {'np.argsort':>11} {'bitonic/counting':>17}")
    rng = np.random.default_rng(0)
    faster: list[str] = []
    bitonic_argsort(np.arange(4, dtype=np.int64))
    counting_argsort(np.arange(4, dtype=np.int64), 4)
    for p in range(10, 21, 2):
        n = 2**p
        keys = rng.integers(0, max(1, n // 8), n).astype(np.int64)
        times = []
        for fn in (lambda k=keys: bitonic_argsort(k), lambda k=keys, c=n // 8 + 1: counting_argsort(k, c),
                   lambda k=keys: np.argsort(k, kind="stable")):
            reps = max(1, min(50, 2**20 // n))
            t0 = time.perf_counter()
            for _ in range(reps):
                fn()
            times.append((time.perf_counter() - t0) / reps * 1e3)
        print(f"{n:>9} {times[0]:>10.3f} {times[1]:>10.3f} {times[2]:>11.3f} {times[0] / times[1]:>17.1f}")
        faster.append("counting" if times[1] < times[0] else "bitonic")
    print(f"default sort (faster at every N here): {max(set(faster), key=faster.count)}")


def scaling_table(template: Clump, threads: int) -> None:
    print(f"\n# native cost per step against the number of bodies (lattice of 5-sphere clumps, gravity, box, "
          f"{threads} thread(s))")
    print(f"{'bodies':>8} {'spheres':>8} {'ms/step':>9} {'us/body-step':>13}")
    from coupler.native.dem.walls import Walls

    for n in (1_000, 10_000, 100_000):
        side = int(np.ceil((n / 2) ** (1 / 3)))
        pitch = 2.2 * float(np.max(np.linalg.norm(template.offsets, axis=1) + template.radii))
        idx = np.array([(i, j, k) for k in range(2 * side) for j in range(side) for i in range(side)][:n], float)
        pos = (idx + 0.5) * pitch
        upper = (np.array([side, side, 2 * side]) + 0.5) * pitch
        walls = Walls()
        walls.add_plane("z_min", (0, 0, 0), (0, 0, 1), 0.5)
        law = ContactLaw(kn=1e6, kt=1e6 * 2 * 0.75 / 1.75, restitution=0.3, friction=0.5)
        rng = np.random.default_rng(1)
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        m = DemModel([template], np.zeros(n, int), pos, q, rng.normal(0, 0.1, (n, 3)), np.zeros((n, 3)), law,
                     walls=walls, domain_lower=(0, 0, 0), domain_upper=upper, threads=threads)
        dt = m.stable_dt()
        m.step(dt, 5)
        steps = max(5, 200_000 // n)
        t0 = time.perf_counter()
        m.step(dt, steps)
        per = (time.perf_counter() - t0) / steps
        print(f"{n:>8} {m.n_spheres:>8} {per * 1e3:>9.3f} {per / n * 1e6:>13.3f}")


def main() -> None:
    global CHUNK_STEPS
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-liggghts", action="store_true")
    parser.add_argument("--repeats", type=int, default=1, help="pours per engine and core count (best chunk)")
    parser.add_argument("--cores", default="1,2", help="core counts to compare (native threads = LIGGGHTS ranks)")
    parser.add_argument("--hooke", action="store_true", help="also the Hooke pour (not in the RESULT)")
    parser.add_argument("--tables", action="store_true", help="also the sort and scaling tables")
    parser.add_argument("--chunk-steps", type=int, default=2000, help="steps per chunk (a quick look)")
    args = parser.parse_args()
    CHUNK_STEPS = args.chunk_steps
    cores = tuple(int(c) for c in args.cores.split(","))
    print(f"# DEM throughput, {os.cpu_count()} cores, numba threads {os.environ.get('NUMBA_NUM_THREADS', 'all')}, "
          f"load average {load()}")
    worst = pour_table("hertz", cores, not args.no_liggghts, args.repeats)
    if args.hooke:
        pour_table("hooke", cores, not args.no_liggghts, args.repeats)
    if args.tables:
        sort_table()
        grain = DemModel.from_case(bench_case("hertz")).clumps[0]
        scaling_table(grain, threads=1)
    import numba

    print(f"\n# numba threading layer: {numba.threading_layer()}")
    print("# RESULT: the worst of native/LIGGGHTS (speed ratio) over {settled, whole pour} x cores "
          f"{list(cores)} (Hertz): {', '.join(f'{r:.3f}' for r in worst)}")
    print(f"RESULT dem_native_over_liggghts={min(worst):.3f}")


if __name__ == "__main__":
    main()
