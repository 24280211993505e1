"""OpenFOAM-only runs through the one loop against OpenFOAM alone (and, optionally, the old loop).

For each shipped fluid-only case run on OpenFOAM (``--set coupling.fluid=openfoam``), side by side
in one process, alternating:

* ``loop``: ``coupler run`` as users start it (a subprocess: case writer, mesh, interFoam or
  pimpleFoam with the plugin on its own clock, one exchange per output interval, results.h5 and
  VTK frame by frame);
* ``solver``: the same written case solved by OpenFOAM alone, without the plugin
  (``write_foam_case`` + blockMesh + the solver, ``coupler.foam.runner``), the floor any loop has;
* ``old`` (with ``--old PATH``): ``coupler run`` of another checkout (PYTHONPATH=PATH), e.g. one
  whose OpenFOAM-only scenes ran the solver first and converted its time folders after.

It prints the wall times, the ratios loop / solver (and loop / old), the load average, and last::

    RESULT foam_fluid_only_over_solver=<sum of the loop times / sum of the solver times>

The solver column runs in this process, so it leaves out the interpreter's start and imports
(about 0.6 s) that both ``coupler run`` columns hold: on the small cases the ratio is mostly that.

Usage: ``python benchmarks/foam_fluid_only.py [--old /path/to/checkout] [--repeat 1] [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coupler.case import load_case  # noqa: E402

#: name -> overrides (the shipped resolution where the 2-core machine allows it; shorter end times)
CASES = {
    "dam_break": ("time.end=0.1", "output.vtk=true"),
    "channel_flow": ("domain.cell_size=0.01", "time.end=2.0"),
    "open_channel": ("domain.cell_size=0.02", "time.end=0.2"),
}
#: ``--quick``: the same cases, shorter (a few seconds each)
QUICK = {
    "dam_break": ("time.end=0.03", "output.vtk=true"),
    "channel_flow": ("domain.cell_size=0.01", "time.end=2.0"),
    "open_channel": ("domain.cell_size=0.02", "time.end=0.05", "output.interval=0.01"),
}


def _cli(name: str, out: Path, overrides: tuple[str, ...], pythonpath: Path) -> float:
    cmd = [sys.executable, "-m", "coupler", "run", str(ROOT / "cases" / f"{name}.toml"), "--out", str(out),
           "--set", "coupling.fluid=openfoam"]
    for item in overrides:
        cmd += ["--set", item]
    env = dict(os.environ, PYTHONPATH=str(pythonpath))
    started = time.perf_counter()
    result = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if result.returncode != 0:
        raise SystemExit(f"{name} ({pythonpath}): exit {result.returncode}: {result.stderr.strip()}")
    return wall


def _solver_alone(name: str, out: Path, overrides: tuple[str, ...]) -> float:
    from coupler.foam.case_writer import write_foam_case
    from coupler.foam.run import prepare_mesh
    from coupler.foam.runner import run_solver

    case = load_case(ROOT / "cases" / f"{name}.toml", overrides=("coupling.fluid=openfoam", *overrides))
    started = time.perf_counter()
    foam_case = write_foam_case(case, out / "foam", write_format="binary", overwrite=True)
    prepare_mesh(foam_case)
    run_solver(foam_case.path, foam_case.solver, case.coupling.ranks)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, help="a checkout to time beside (its coupler run)")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="shorter runs (a few seconds each)")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    rows = []
    root = Path(tempfile.mkdtemp(prefix="foam_fluid_only_"))
    try:
        for name, overrides in (QUICK if args.quick else CASES).items():
            times: dict[str, list[float]] = {"loop": [], "solver": [], "old": []}
            for k in range(args.repeat):
                times["loop"].append(_cli(name, root / f"{name}_loop_{k}", overrides, ROOT))
                times["solver"].append(_solver_alone(name, root / f"{name}_solver_{k}", overrides))
                if args.old is not None:
                    times["old"].append(_cli(name, root / f"{name}_old_{k}", overrides, args.old))
            rows.append((name, {key: min(v) for key, v in times.items() if v}))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"{'case':<14}{'loop s':>9}{'solver s':>10}{'old s':>8}{'loop/solver':>13}{'loop/old':>10}")
    for name, t in rows:
        old = t.get("old")
        print(f"{name:<14}{t['loop']:>9.2f}{t['solver']:>10.2f}{(old or float('nan')):>8.2f}"
              f"{t['loop'] / t['solver']:>13.3f}{(t['loop'] / old if old else float('nan')):>10.3f}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    total = sum(t["loop"] for _, t in rows) / sum(t["solver"] for _, t in rows)
    print(f"RESULT foam_fluid_only_over_solver={total:.3f}")


if __name__ == "__main__":
    main()
