"""Native one-fluid LES against OpenFOAM's interFoam on the same 3-D dam break.

Runs the collapse of a water column (width a, height 2a; Martin & Moyce 1952) with the native
solver and with stock interFoam (the case written by ``coupler.foam.case_writer``, GAMG for
p_rgh) in one run, and prints cell-steps per second of each, their ratio, and the surge-front
error of each against Martin & Moyce at equal resolution; then a pressure-solver table (SOR,
multigrid-CG, FFT where valid) on the dam-break density field. The last line is
``RESULT fluid_native_over_interfoam=<ratio>``.

Each solver runs on one and on two cores (native: numba threads, ``numba.set_num_threads``;
interFoam: MPI ranks after decomposePar); the ratio column compares the native run with the
interFoam run on as many cores, and the RESULT is the two-core ratio.

Usage::

    python benchmarks/fluid_throughput.py [--cells-across 20] [--width-cells 26] [--end-T 3] [--cores 1,2]

The defaults give 85 x 26 x 45 = 99,450 cells (20 cells across a). The numba threading layer
is the environment's (``NUMBA_THREADING_LAYER``; printed in the table).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from coupler.case import loads_case
from coupler.native.free_surface import initial_water_fraction
from coupler.native.grid import Grid
from coupler.native.pressure import PoissonProblem, solve_pressure
from coupler.native.threads import limited_threads
from coupler.results import ResultsReader
from coupler.runner import run_case

A = 0.05715  # m, the larger column of Martin & Moyce (1952)
G = 9.81
# Martin & Moyce (1952), Phil. Trans. R. Soc. A 244, Fig. 3, column a = 0.05715 m (public digitisation)
MM_T = np.array([0.832, 1.219, 1.997, 2.547, 3.345, 4.034])
MM_Z = np.array([1.217, 1.474, 2.292, 2.995, 4.134, 4.944])


def case_text(n: int, width_cells: int, end_T: float, backend: str, ranks: int) -> str:
    h = A / n
    lx, ly, lz = round(4.25 * n) * h, width_cells * h, round(2.25 * n) * h
    t_end = float(end_T / np.sqrt(2.0 * G / A))
    return f"""
name = "dam_break_benchmark"
[domain]
lower = [0.0, 0.0, 0.0]
upper = [{lx!r}, {ly!r}, {lz!r}]
cell_size = {h!r}
[fluid]
free_surface = true
water_region = {{ lower = [0.0, 0.0, 0.0], upper = [{A!r}, {ly!r}, {2 * A!r}] }}
[boundaries]
x_min = {{ type = "free_slip" }}
x_max = {{ type = "free_slip" }}
y_min = {{ type = "free_slip" }}
y_max = {{ type = "free_slip" }}
z_min = {{ type = "free_slip" }}
z_max = {{ type = "atmosphere" }}
[time]
end = {t_end!r}
cfl = 0.5
[output]
interval = {t_end / 24!r}
fields = ["alpha_water"]
vtk = false
[coupling]
backend = "{backend}"
ranks = {ranks}
"""


def front_error(results: Path) -> tuple[float, int]:
    """Mean relative error of the front Z(T) against Martin & Moyce for 0.8 <= T <= end."""
    with ResultsReader(results) as reader:
        times = reader.fluid_time
        x = reader.fluid_coordinates[0]
        alpha = reader.fluid("alpha_water")
    dx = x[1] - x[0]
    T = times * np.sqrt(2.0 * G / A)
    Z = []
    for snap in alpha:
        row = snap[:, :, 0].mean(axis=1)
        wet = np.nonzero(row > 0.5)[0]
        Z.append((x[wet[-1]] + 0.5 * dx) / A if wet.size else 0.0)
    Z = np.array(Z)
    check = (MM_T >= 0.8) & (T[-1] >= MM_T)
    errors = np.abs(np.interp(MM_T[check], T, Z) - MM_Z[check]) / MM_Z[check]
    return float(np.mean(errors)), int(check.sum())


def foam_log_work(log: Path) -> dict:
    """interFoam's time steps and pressure work from its log: steps (its ``Time =`` lines), p_rgh solves,
    GAMG iterations, last final residual, ExecutionTime."""
    text = log.read_text(errors="replace")
    steps = len(re.findall(r"^Time = ", text, re.MULTILINE))
    solves = re.findall(r"Solving for p_rgh, Initial residual = \S+, Final residual = (\S+), No Iterations (\d+)", text)
    times = re.findall(r"ExecutionTime = ([0-9.eE+-]+) s", text)
    return {"steps": steps, "pressure_solves": len(solves), "pressure_iterations": sum(int(n) for _, n in solves),
            "pressure_residual_last": float(solves[-1][0].rstrip(",")) if solves else float("nan"),
            "execution_time": float(times[-1]) if times else float("nan")}


def run(backend: str, n: int, width: int, end_T: float, ranks: int, root: Path) -> dict:
    """One run; ``wall`` is timed the same way for both solvers: run_case from start to end, setup included.

    ``loop`` is each solver's own time stepping (native: the time loop; interFoam: its ExecutionTime,
    without process start, decomposePar and reconstructPar).
    """
    case = loads_case(case_text(n, width, end_T, backend, ranks), source=f"<benchmark {backend}>")
    out = root / f"{backend}_{ranks}"
    started = time.perf_counter()
    # native: ``ranks`` numba threads (the interFoam run gets as many MPI ranks)
    with limited_threads(ranks if backend == "native" else None):
        summary = run_case(case, out)
    wall = time.perf_counter() - started
    cells = summary["cells"]
    steps = summary["steps"]
    if backend == "native":
        loop = summary["loop_wall_s"]
        # rk2: an inner and a final solve per step
        work = {"pressure_solves": 2 * steps, "pressure_iterations": 2 * steps * summary["pressure_iterations_mean"],
                "pressure_residual_last": summary["pressure_residual_max"]}
    else:
        # the loop's own count is its exchanges with OpenFOAM (a fluid-only OpenFOAM run advances to the
        # next output time per exchange, at its own adaptive step): interFoam's steps come from its log
        work = foam_log_work(out / "foam" / "log.interFoam")
        steps = work.pop("steps")
        loop = work["execution_time"]
    error, points = front_error(out / "results.h5")
    return {"cells": cells, "steps": steps, "wall": wall, "loop": loop, "rate": cells * steps / wall,
            "loop_rate": cells * steps / loop, "front_error": error, "points": points, **work}


def pressure_table(n: int, width: int) -> list[tuple[str, int, float, float]]:
    """Solve one dam-break pressure system with each solver."""
    h = A / n
    grid = Grid((0.0, 0.0, 0.0), (round(4.25 * n), width, round(2.25 * n)), (h, h, h))
    alpha = initial_water_fraction(grid, None, ((0.0, 0.0, 0.0), (A, width * h, 2 * A)))
    rho = alpha * 998.2 + (1.0 - alpha) * 1.204
    dirichlet = (0, 0, 0, 0, 0, 1)
    rhs = np.random.default_rng(1).standard_normal(grid.shape)
    rows = []
    problem = PoissonProblem.from_density(grid, rho, dirichlet)
    for solver in ("multigrid", "sor"):
        solve_pressure(solver, problem, rhs, tolerance=1e-2, max_iterations=100000)  # compile
        _, report = solve_pressure(solver, problem, rhs, tolerance=1e-8, max_iterations=100000)
        rows.append((f"{solver} (rho ratio 829)", report.iterations, report.seconds, report.residual))
    uniform = PoissonProblem.from_density(grid, np.full(grid.shape, 998.2), dirichlet)
    for solver in ("fft", "multigrid"):
        solve_pressure(solver, uniform, rhs, tolerance=1e-2)
        _, report = solve_pressure(solver, uniform, rhs, tolerance=1e-8)
        rows.append((f"{solver} (uniform)", report.iterations, report.seconds, report.residual))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells-across", type=int, default=20, help="cells across the column width a")
    parser.add_argument("--width-cells", type=int, default=26, help="cells across the tank (y)")
    parser.add_argument("--end-T", type=float, default=3.0, help="end time in T = t sqrt(2g/a)")
    parser.add_argument("--cores", default="1,2", help="comma-separated core counts (numba threads = MPI ranks)")
    args = parser.parse_args(argv)
    cores = [int(c) for c in args.cores.split(",")]
    if max(cores) > numba.config.NUMBA_NUM_THREADS:
        parser.error(f"--cores {max(cores)} exceeds NUMBA_NUM_THREADS = {numba.config.NUMBA_NUM_THREADS}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="fluid_bench_") as tmp:
        root = Path(tmp)
        # load the numba kernels once (JIT cache), so that the timed runs compare steady throughput
        run("native", args.cells_across, args.width_cells, 0.1, 1, root / "warmup")
        for c in cores:
            native = run("native", args.cells_across, args.width_cells, args.end_T, c, root)
            foam = run("external", args.cells_across, args.width_cells, args.end_T, c, root)
            rows.append((c, native, foam))
    layer = numba.threading_layer()
    print(f"3-D dam break, {rows[0][1]['cells']} cells, {args.cells_across} cells across a, T <= {args.end_T:g}, "
          f"numba threading layer {layer}; load {os.getloadavg()}")
    print(f"{'solver':<22}{'steps':>7}{'wall s':>9}{'loop s':>9}{'cell-steps/s':>14}{'loop c-s/s':>12}"
          f"{'p solves':>10}{'p iters':>9}{'p resid':>10}{'front err':>11}{'ratio':>7}{'loop ratio':>11}")
    for c, native, foam in rows:
        for name, r, ref in ((f"native ({c} threads)", native, foam), (f"interFoam ({c} ranks)", foam, foam)):
            print(f"{name:<22}{r['steps']:>7}{r['wall']:>9.1f}{r['loop']:>9.1f}{r['rate']:>14.3e}{r['loop_rate']:>12.3e}"
                  f"{r['pressure_solves']:>10}{r['pressure_iterations']:>9.0f}{r['pressure_residual_last']:>10.1e}"
                  f"{r['front_error']:>11.3f}{r['rate'] / ref['rate']:>7.2f}{r['loop_rate'] / ref['loop_rate']:>11.2f}")
    print(f"front error: mean |Z - Z_MM| / Z_MM over {rows[0][1]['points']} Martin & Moyce points; wall: run_case "
          "start to end for both (setup, process start, decomposePar/reconstructPar, output included); loop: native's "
          "time loop, interFoam's ExecutionTime; ratio: native over interFoam on as many cores; p resid: native's "
          "largest final relative residual (||r|| / ||b||, 2-norm), interFoam's last GAMG final residual (its own "
          "normalised 1-norm): not yet one norm")
    if len(rows) > 1:
        one, two = rows[0][1], rows[-1][1]
        print(f"native {rows[-1][0]} threads over {rows[0][0]} thread: wall {two['rate'] / one['rate']:.2f}, "
              f"loop {two['loop_rate'] / one['loop_rate']:.2f}")
    print()
    print(f"{'pressure solver':<28}{'iterations':>11}{'seconds':>10}{'residual':>11}{'factor/iter':>12}")
    for name, iterations, seconds, residual in pressure_table(args.cells_across, args.width_cells):
        # mean convergence factor per iteration: (final relative residual)^(1 / iterations)
        factor = residual ** (1.0 / iterations) if iterations > 1 else float("nan")
        print(f"{name:<28}{iterations:>11}{seconds:>10.3f}{residual:>11.2e}{factor:>12.3f}")
    c, native, foam = rows[-1]
    if len(rows) > 1:
        print(f"RESULT fluid_native_2_over_1_threads={rows[-1][1]['rate'] / rows[0][1]['rate']:.3f}")
    print(f"RESULT fluid_native_over_interfoam={native['rate'] / foam['rate']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
