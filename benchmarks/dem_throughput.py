"""DEM throughput: native (numba) against LIGGGHTS 3.8 on the same pour, then sorts and scaling.

Run: ``python benchmarks/dem_throughput.py [--steps N] [--no-liggghts]``.

1. The same scene on both engines: 1000 clumps of 5 spheres (five classes, D = 40-120 mm,
   one 5-sphere template per class, the same templates, bodies, walls, contact model and
   parameters, the same step), ``--steps`` steps after a warm-up; sphere-steps per second
   of each and the ratio, for Hertz-Mindlin and Hooke.
2. The cell-list sort: bitonic network, counting sort and numpy argsort, N = 2^10 ... 2^20.
3. Native cost per step for 1k, 10k and 100k bodies (a lattice of the same clumps).

The last line is ``RESULT dem_native_over_liggghts=<ratio>`` (Hertz, the LIGGGHTS default).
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

#: Timed runs per engine and setting; the best is reported (shared machine).
REPEATS = 3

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


def native_rate(case, n_steps: int, sort: str = "counting", threads: int | None = None,
                repeats: int = REPEATS) -> dict[str, float]:
    """Best of ``repeats`` runs of ``n_steps`` from the same start (the machine is shared: take the least loaded)."""
    wall = float("inf")
    for _ in range(repeats):
        model = DemModel.from_case(case, sort=sort, threads=threads)
        dt = model.stable_dt()
        model.step(dt, 10)  # compile / warm up
        t0 = time.perf_counter()
        model.step(dt, n_steps)
        wall = min(wall, time.perf_counter() - t0)
    return {"sphere_steps_per_s": model.n_spheres * n_steps / wall, "n_spheres": model.n_spheres,
            "dt_s": dt, "wall_s": wall, "rebuilds": model.rebuilds}


def liggghts_rate(case, n_steps: int, repeats: int = REPEATS) -> dict[str, float] | None:
    """Best of ``repeats`` LIGGGHTS runs (setup and insertion not timed)."""
    try:
        from coupler.liggghts.run import run_liggghts_steps

        runs = [run_liggghts_steps(case, n_steps) for _ in range(repeats)]
        return max(runs, key=lambda r: r["sphere_steps_per_s"])
    except Exception as exc:  # noqa: BLE001 - report why LIGGGHTS could not run, keep the native numbers
        print(f"LIGGGHTS not run: {type(exc).__name__}: {exc}")
        return None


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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--no-liggghts", action="store_true")
    args = parser.parse_args()
    print(f"# DEM throughput, {os.cpu_count()} cores, numba threads {os.environ.get('NUMBA_NUM_THREADS', 'all')}")
    print("# sphere-steps per second; native on 1 and on 2 numba threads, LIGGGHTS serial (1 MPI rank)")
    print(f"{'model':>6} {'spheres':>8} {'dt (s)':>10} {'native 1 thr':>13} {'native 2 thr':>13} "
          f"{'LIGGGHTS':>10} {'best native/LIGGGHTS':>21}")
    ratio_hertz = float("nan")
    for model in ("hertz", "hooke"):
        case = bench_case(model)
        one = native_rate(case, args.steps, threads=1)
        two = native_rate(case, args.steps, threads=2)
        lig = None if args.no_liggghts else liggghts_rate(case, args.steps)
        lig_rate = lig["sphere_steps_per_s"] if lig else float("nan")
        best = max(one["sphere_steps_per_s"], two["sphere_steps_per_s"])
        ratio = best / lig_rate
        if model == "hertz":
            ratio_hertz = ratio
        print(f"{model:>6} {one['n_spheres']:>8} {one['dt_s']:>10.3g} {one['sphere_steps_per_s']:>13.3g} "
              f"{two['sphere_steps_per_s']:>13.3g} {lig_rate:>10.3g} {ratio:>21.2f}")
    case = bench_case("hertz")
    rates = {s: native_rate(case, max(200, args.steps // 4), sort=s, threads=1, repeats=1)["sphere_steps_per_s"]
             for s in ("counting", "bitonic")}
    print(f"\n# neighbour sort inside the pour (1 thread; lists are rebuilt rarely, so the sort hardly shows): "
          f"counting {rates['counting']:.3g}, bitonic {rates['bitonic']:.3g} sphere-steps/s")
    sort_table()
    grain = DemModel.from_case(case).clumps[0]
    scaling_table(grain, threads=1)
    import numba

    print(f"\n# numba threading layer: {numba.threading_layer()}; native uses 2 parallel regions per step")
    print(f"RESULT dem_native_over_liggghts={ratio_hertz:.3f}")


if __name__ == "__main__":
    main()
