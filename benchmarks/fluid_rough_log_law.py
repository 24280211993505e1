"""Native LES of fully rough open-channel flow over the fixed bed of spheres, against the log law (issue 15 item 3).

A channel periodic in x and y under a rigid free-slip lid, driven by a uniform body force ``a``
(the slope's ``g S``), over one random layer of fixed spheres of diameter D (the rough bed of
``cases/open_channel.toml``). In the statistically steady state the body force on the water is
carried by the bed alone, so the friction velocity follows from the momentum balance without any
fit: ``u*^2 = a V_w / A`` with ``V_w`` the water volume (pores of the bed included, solid excluded)
and ``A`` the bed area. The mean streamwise velocity (over x, y and the snapshots of a late window,
weighted by the fluid fraction) is compared with the rough-wall law

    u / u* = (1 / 0.41) ln((z - d) / k_s) + 8.5,

with k_s = D (the grains' diameter; Nikuradse's sand roughness of a single packed layer of spheres is
of that order) and the zero-plane displacement d fitted below the top of the bed
(:func:`coupler.analysis.velocity_profile.fit_log_law`), over the log layer from the top of the bed to
half the depth above it. A free fit (kappa, k_s and d, with u* from the balance) is printed beside it.
The Reynolds number of the roughness u* k_s / nu is printed (fully rough above about 70).

Prints the case, the cost, u* and the bulk velocity over time (the approach to the steady state), the
profile against the law point by point and both fits; last line ``RESULT les_rough_log_law_rms=<value>``:
the RMS relative deviation of the measured profile from the law over the log layer (goal 0.05).

    python benchmarks/fluid_rough_log_law.py                      # 5 mm cells, 16 s
    python benchmarks/fluid_rough_log_law.py --cell-size 0.004 --end 12
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coupler.analysis.run import Window, open_run  # noqa: E402
from coupler.analysis.velocity_profile import fit_log_law, log_law, velocity_profile_of_run  # noqa: E402
from coupler.case import loads_case  # noqa: E402
from coupler.runner import run_case  # noqa: E402

CASE = """
name = "rough_log_law"
description = "Periodic open channel under a rigid lid over a fixed layer of spheres, driven by a body force"
[domain]
lower = [0.0, 0.0, 0.0]
upper = [{lx}, {ly}, {lz}]
cell_size = {h}
[fluid]
driving_acceleration = [{a}, 0.0, 0.0]
initial_velocity = [{u0}, 0.0, 0.0]
[fluids.water]
density = 1000.0
viscosity = {nu}
[turbulence]
model = "smagorinsky"
[boundaries]
x_min = {{ type = "periodic" }}
x_max = {{ type = "periodic" }}
y_min = {{ type = "periodic" }}
y_max = {{ type = "periodic" }}
z_max = {{ type = "free_slip" }}
[bed]
type = "grains"
grain_diameter = {d}
layers = 1
arrangement = "random"
[time]
end = {end}
cfl = 0.5
[output]
interval = {interval}
vtk = false
fields = ["velocity", "solid_fraction", "nu_t"]
"""


def load() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "n/a"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell-size", type=float, default=0.005, help="m (default 0.005: D/dx = 4)")
    parser.add_argument("--diameter", type=float, default=0.02, help="bed grain diameter D (m)")
    parser.add_argument("--depth", type=float, default=0.12, help="lid height above the floor (m)")
    parser.add_argument("--u-star", type=float, default=0.03, help="target friction velocity (m/s): sets a")
    parser.add_argument("--end", type=float, default=16.0, help="simulated time (s)")
    parser.add_argument("--window", type=float, default=6.0, help="averaging window at the end (s)")
    parser.add_argument("--interval", type=float, default=0.25, help="snapshot interval (s)")
    parser.add_argument("--u0", type=float, default=None,
                        help="initial bulk velocity (m/s); default: the law's bulk velocity for k_s = D")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default: a temporary one)")
    args = parser.parse_args()

    h, d, depth = args.cell_size, args.diameter, args.depth
    nu = 1.0e-6
    # the water above the zero plane (about 0.7 D below the top of a layer of spheres on the floor)
    a = args.u_star**2 / (depth - 0.3 * d)
    # start near the law's bulk velocity so that the approach to the steady state is short
    above = depth - d
    u0 = args.u_star * ((np.log(above / d) - 1.0) / 0.41 + 8.5) if args.u0 is None else args.u0
    text = CASE.format(lx=20 * d, ly=10 * d, lz=depth, h=h, a=a, u0=u0, nu=nu, d=d, end=args.end,
                       interval=args.interval)
    case = loads_case(text, source="rough_log_law.toml")
    out = args.out or Path(tempfile.mkdtemp(prefix="loglaw-")) / "run"
    print(f"rough-bed log law: box {20 * d:.3f} x {10 * d:.3f} x {depth:.3f} m, cells {h * 1e3:.1f} mm "
          f"(D/dx {d / h:.1f}, {case.domain.shape} = {int(np.prod(case.domain.shape))} cells), D {d * 1e3:.0f} mm, "
          f"a {a:.4e} m/s2, nu {nu:.1e} m2/s, {args.end} s; load before {load()}")
    start = time.perf_counter()
    summary = run_case(case, out)
    wall = time.perf_counter() - start
    print(f"ran {summary['steps']} steps in {wall:.0f} s ({summary.get('cell_steps_per_second', float('nan')):.3g} "
          f"cell-steps/s); load after {load()}")

    run = open_run(out)
    x, y, z = run.coordinates
    dz = float(z[1] - z[0])
    area = (x[-1] - x[0] + (x[1] - x[0])) * (y[-1] - y[0] + (y[1] - y[0]))
    # the approach to the steady state: the bed's share of the driving force, 1 - (dU/dt) / a
    print("\n   t (s)   bulk U (m/s)   bed stress / driving force")
    times = run.fluid_time
    every = max(1, len(times) // 16)
    previous = None
    for s in range(0, len(times), every):
        vel = run.fluid("velocity", s)
        fluid = 1.0 - run.fluid("solid_fraction", s)
        bulk = float((vel[..., 0] * fluid).sum() / fluid.sum())
        share = "" if previous is None else f"{1.0 - (bulk - previous[1]) / (times[s] - previous[0]) / a:14.3f}"
        print(f"{times[s]:8.2f} {bulk:12.4f} {share}")
        previous = (times[s], bulk)

    window = Window(args.end - args.window, args.end)
    fluid_volume = float((1.0 - run.fluid("solid_fraction", len(times) - 1)).sum()) * (x[1] - x[0]) * (y[1] - y[0]) * dz
    u_star = float(np.sqrt(a * fluid_volume / area))
    bed = run.floor  # the top of the fixed bed
    profile = velocity_profile_of_run(run, window, u_star=u_star, surface_size=d, bed=float(bed), ks_factor=1.0)
    layer = profile.layer
    law = profile.law
    print(f"\nwindow {window.start:.1f}-{window.end:.1f} s; u* = {u_star:.4f} m/s from the momentum balance; "
          f"u* k_s / nu = {u_star * d / nu:.0f}; bed top {profile.bed * 1e3:.1f} mm; "
          f"{int(layer.sum())} log-layer points")
    if law is None:
        raise SystemExit(f"no log-law fit: {profile.note}")
    print("\n  z (mm)   u (m/s)   law (m/s)   u / law")
    model = log_law(profile.z[layer], u_star, d, law.d)
    for zz, uu, mm in zip(profile.z[layer], profile.u[layer], model, strict=True):
        print(f"{zz * 1e3:8.1f} {uu:9.4f} {mm:11.4f} {uu / mm:9.4f}")
    free = profile.free or fit_log_law(profile.z[layer], profile.u[layer], u_star, d_bounds=(0.0, profile.bed))
    print(f"\nlaw fit (kappa 0.41, k_s = D): zero plane d = {law.d * 1e3:.1f} mm "
          f"({(profile.bed - law.d) / d:.2f} D below the top), RMS relative error {law.rms_relative_error:.4f}")
    print(f"free fit: kappa {free.kappa:.3f}, k_s {free.k_s / d:.2f} D, d {free.d * 1e3:.1f} mm, "
          f"RMS {free.rms_relative_error:.4f}")
    print(f"cost {wall:.0f} s for {args.end} s simulated at {h * 1e3:.1f} mm; load {load()}")
    print(f"RESULT les_rough_log_law_rms={law.rms_relative_error:.4f}")


if __name__ == "__main__":
    main()
