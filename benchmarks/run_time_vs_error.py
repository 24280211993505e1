"""Run time against error of the native resolved coupling, and its stability map.

1. Settling sphere (Re < 0.1) in a triply periodic box of side 2 D at D/dx = 6, 8, 12, 16, 24:
   terminal velocity against Stokes' law with the periodic-array correction of Hasimoto (1959)
   as extended by Sangani & Acrivos (1982), and the wall time of each run. The same physical
   case at every resolution; the viscous step limit makes the cost grow as (D/dx)^5.
2. Settling at Re 12 in the closed box of ten Cate et al. (2002), case E3, at D/dx = 6 and 8,
   both resets (``limit``, the default, and ``blend``, Eq. (A.3.70) as written): mean settling
   speed while the centre falls from 5 d to 3 d above the floor, against Schiller-Naumann times
   the wall factor of Di Felice (1996) (tests/validation/test_coupled_settling_re.py).
3. Stability map of a small closed-box scene (grains falling onto the floor through water):
   time step (CFL 0.1-1.0) x density ratio (1.2-5), then contact stiffness. Each run is
   ``bounded`` (finished, the largest grain speed during the run below the free-fall bound, so a
   transient blow-up that dies down counts), ``refused`` (with the number that exceeded the
   limit) or ``failed`` (blow-up, NaN, or speeds beyond the bound at any step). Refused runs are
   also run past the refusal (``--no-probe`` skips that) to show what the refusal prevents.

Last line: ``RESULT unstable_unrefused_runs=<count>`` (goal 0), when the map ran.

Usage::

    python benchmarks/run_time_vs_error.py [--resolutions 6 8 12 16 24] [--re-resolutions 6 8]
        [--resets limit blend] [--quick] [--no-probe] [--skip-settling] [--skip-re] [--skip-map]
        [--cfls 0.1 0.3 0.5 0.7 1.0] [--stiffness 1e3 1e4 1e5 1e6]

The parts can run one at a time (``--skip-...``, ``--cfls``, ``--stiffness`` with no value for
none) to keep each run short on a shared machine; the rows are the same as in one whole run.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coupler.case import loads_case  # noqa: E402
from coupler.errors import CaseError, CouplerError  # noqa: E402
from coupler.native.fluid import FluidModel  # noqa: E402
from coupler.native.scenes import (  # noqa: E402
    TEN_CATE,
    TEN_CATE_SPHERE,
    di_felice_wall_factor,
    equivalent_tube_ratio,
    hasimoto_factor,
    periodic_settling_case,
    schiller_naumann_terminal_velocity,
    ten_cate_fall,
)
from coupler.native.simulation import MIN_DENSITY_RATIO, CoupledModel, RigidBodies, run_coupled  # noqa: E402

G = 9.81


def settling_error(cells_per_d: int, box_over_d: float = 2.0, cfl: float = 0.5) -> tuple[float, float, int]:
    """Relative terminal-velocity error, wall seconds and steps of the periodic Stokes settling."""
    d, nu, rho_s, rho_f = 0.01, 4e-3, 2650.0, 1000.0
    side = box_over_d * d
    case, c = periodic_settling_case(d, cells_per_d, box_over_d, nu, rho_s, rho_f, cfl)
    start = time.perf_counter()
    fluid = FluidModel.from_case(case)
    model = CoupledModel(case, fluid, RigidBodies.from_case(case, motion="free"))
    expected = (rho_s - rho_f) * G * d**2 / (18.0 * rho_f * nu) * hasimoto_factor(c)
    tau = side**2 / (4.0 * math.pi**2 * nu)
    dt = fluid.stable_dt()
    while model.time < 6.0 * tau:
        model.step(dt)
    w = fluid.w_ccf[:, :, :-1]
    alpha = model.solid.alpha["ccf"][:, :, :-1]
    slip = float(((1.0 - alpha) * (w - model.bodies.velocity[0, 2])).mean())
    return slip / expected - 1.0, time.perf_counter() - start, model.steps


def closed_box_speed(cells_per_d: int, reset: str, name: str = "E3") -> tuple[float, float, int]:
    """Mean settling speed (m/s) from 5 d to 3 d above the floor, wall seconds and steps in ten Cate's box."""
    d = TEN_CATE_SPHERE["d"]
    start = time.perf_counter()
    t, z, _, sim = ten_cate_fall(name, cells_per_d, end=1.3, reset=reset, stop_height=2.5 * d)
    ta, za = t, -z
    speed = 2.0 * d / (np.interp(-3.0 * d, za, ta) - np.interp(-5.0 * d, za, ta))
    return float(speed), time.perf_counter() - start, sim.steps


BOX = """
name = "stability_box"
[domain]
upper = [0.08, 0.08, 0.12]
cell_size = 0.005  # 16 x 16 x 24 cells, 5 cells per grain diameter
[fluid]
[grains]
density = {rho_s}
placement = "explicit"
[[grains.classes]]
name = "D25"
diameter = 0.025
[[grains.bodies]]
class = "D25"
position = [0.03, 0.04, 0.05]
[[grains.bodies]]
class = "D25"
position = [0.05, 0.04, 0.085]
quaternion = [0.9238795, 0.3826834, 0.0, 0.0]
[contact]
normal_stiffness = {kn}
restitution = 0.3
friction = 0.5
[time]
end = {end}
cfl = {cfl}
[output]
interval = {end}
vtk = false
contacts = false
"""


def stability_run(cfl: float, ratio: float, kn: float, end: float, probe: bool) -> tuple[str, str]:
    """Run the closed-box scene; returns (verdict, detail)."""
    case = loads_case(BOX.format(rho_s=ratio * 998.2, kn=kn, end=end, cfl=cfl))
    bound = 2.0 * math.sqrt(2.0 * G * 0.12)  # twice the free-fall speed over the box height
    with tempfile.TemporaryDirectory() as tmp:
        try:
            summary = run_coupled(case, Path(tmp) / "run", progress=False)
        except CaseError as exc:
            detail = str(exc).split(": ", 2)[-1]
            if probe:
                outcome = _probe(case, bound)
                detail += f" [run anyway: {outcome}]"
            return "refused", detail
        except CouplerError as exc:
            return "failed", str(exc)[:80]
    # the loop's own record: the largest grain speed after every coupled step (Simulation._track_speed),
    # so a transient blow-up that dies down before the end counts
    largest = float(summary["peak_speed"])
    if not largest <= bound:
        return "failed", (f"largest grain speed {largest:.3g} m/s > {bound:.3g} m/s "
                          f"(final {summary['max_speed']:.3g} m/s)")
    return "bounded", (f"largest grain speed {largest:.3g} m/s (final {summary['max_speed']:.3g}), "
                       f"{summary['steps']} steps")


def _probe(case, bound: float) -> str:
    """Run a refused case past the refusal (same loop, without the density check)."""
    from coupler.native.dem.model import DemModel

    try:
        fluid = FluidModel.from_case(case)
        model = CoupledModel(case, fluid, DemModel.from_case(case))
        while model.time < case.time.end:
            model.step(min(fluid.stable_dt(), case.time.end - model.time + 1e-12))
            speed = float(np.linalg.norm(np.asarray(model.bodies.velocity), axis=1).max())
            if not speed <= bound:
                return f"unstable, grain speed {speed:.3g} m/s at t = {model.time:.3g} s"
        return "bounded"
    except (CouplerError, FloatingPointError) as exc:
        return f"unstable ({str(exc)[:60]})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", type=int, nargs="*", default=[6, 8, 12, 16, 24])
    parser.add_argument("--re-resolutions", type=int, nargs="*", default=[6, 8])
    parser.add_argument("--quick", action="store_true", help="a shorter stability map")
    parser.add_argument("--no-probe", action="store_true", help="do not run refused cases past the refusal")
    parser.add_argument("--resets", nargs="*", default=["limit", "blend"], help="resets of the Re 12 table")
    parser.add_argument("--skip-settling", action="store_true", help="leave out the Stokes settling table")
    parser.add_argument("--skip-re", action="store_true", help="leave out the Re 12 closed-box table")
    parser.add_argument("--skip-map", action="store_true", help="leave out the stability map")
    parser.add_argument("--cfls", type=float, nargs="*", help="CFL numbers of the map (default 0.1 0.3 0.5 0.7 1.0)")
    parser.add_argument(
        "--stiffness", type=float, nargs="*", help="contact stiffnesses at CFL 0.5 (default 1e3 1e4 1e5 1e6)"
    )
    args = parser.parse_args()

    if not args.skip_settling:
        print("Settling sphere, Re < 0.1, periodic box 2 D, viscous CFL 0.5 (Stokes x Hasimoto), reset=auto (= limit)")
        print(f"{'D/dx':>5} {'cells':>8} {'steps':>6} {'error %':>8} {'wall s':>8} {'wall/prev':>9}")
        prev = None
        for n in args.resolutions:
            err, wall, steps = settling_error(n)
            ratio = "" if prev is None else f"{wall / prev:9.2f}"
            print(f"{n:5d} {(2 * n) ** 3:8d} {steps:6d} {100 * err:8.2f} {wall:8.1f} {ratio:>9}", flush=True)
            prev = wall

    if not args.skip_re:
        d, rho_s = TEN_CATE_SPHERE["d"], TEN_CATE_SPHERE["rho_s"]
        width, depth, _ = TEN_CATE_SPHERE["box"]
        tc = TEN_CATE["E3"]
        u_inf, re_inf = schiller_naumann_terminal_velocity(d, rho_s, tc["rho_f"], tc["mu"])
        lam = equivalent_tube_ratio(d, width, depth)
        expected = u_inf * di_felice_wall_factor(lam, re_inf)
        print(
            f"\nSettling at Re {re_inf:.0f}, ten Cate E3 box, viscous CFL 0.5: Schiller-Naumann u_inf "
            f"{u_inf:.4f} m/s x Di Felice {expected / u_inf:.3f} (lambda {lam:.3f}) = {expected:.4f} m/s"
        )
        print(f"{'D/dx':>5} {'reset':>6} {'steps':>6} {'u m/s':>8} {'error %':>8} {'wall s':>8}")
        for n in args.re_resolutions:
            for reset in args.resets:
                speed, wall, steps = closed_box_speed(n, reset)
                err = 100 * (speed / expected - 1)
                print(f"{n:5d} {reset:>6} {steps:6d} {speed:8.4f} {err:8.2f} {wall:8.1f}", flush=True)

    if args.skip_map:
        return
    end = 0.3  # the grains land on the floor and on each other at about 0.1 s
    cfls = [0.1, 0.5, 1.0] if args.quick else [0.1, 0.3, 0.5, 0.7, 1.0]
    ratios = [1.2, 1.5, 2.65, 5.0] if args.quick else [1.2, 1.35, 1.5, 2.0, 2.65, 5.0]
    stiff = [1.0e3, 1.0e5] if args.quick else [1.0e3, 1.0e4, 1.0e5, 1.0e6]
    cfls = cfls if args.cfls is None else args.cfls
    stiff = stiff if args.stiffness is None else args.stiffness
    print(
        f"\nStability map: two grains falling in a closed water box, {end} s; refusal bound "
        f"rho_s/rho_f >= {MIN_DENSITY_RATIO}"
    )
    print(f"{'CFL':>5} {'rho_s/rho_f':>11} {'k_n N/m':>9} {'verdict':>8}  detail")
    unstable_unrefused = 0
    runs = [(c, r, 1.0e4) for c in cfls for r in ratios] + [(0.5, 2.65, k) for k in stiff]
    for cfl, ratio, kn in runs:
        verdict, detail = stability_run(cfl, ratio, kn, end, probe=not args.no_probe)
        if verdict == "failed":
            unstable_unrefused += 1
        print(f"{cfl:5.2f} {ratio:11.2f} {kn:9.1e} {verdict:>8}  {detail}", flush=True)
    print(f"RESULT unstable_unrefused_runs={unstable_unrefused}")


if __name__ == "__main__":
    main()
