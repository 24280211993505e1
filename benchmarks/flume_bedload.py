"""Steady bedload of the native gravel flume against Wong & Parker (2006).

Default layout (``--mode recirculate``, session 5): the shipped flume as in ``feed`` below (0.02 m cells,
slope 0.1, inflow 4 m/s x 0.2 m) with a **recirculating feed** (``grains.feed = { recirculate = true }``):
every grain that leaves through the outlet enters again at the inlet, as in a recirculating laboratory
flume, so the grains in the box are conserved and the bed can reach a steady state at the flow's own
transport capacity. Printed per 0.5 s: the grains in the box, the bed top (the froude helper's: solid
fraction > 0.3 joined to the floor, y-mean, middle 80 % of the flume), the depth over it and the outlet and
mid-length q_s; then theta from rho g h S with h over that bed top, from Eq. (6.1) and from the grains'
summed fluid force; q* per class and in total from every exit in the window (``/exits``).

Older layout (``--mode feed``, session 4): the shipped flume, ``cases/gravel_flume.toml`` (its settled
bed, wall-function side walls), at 0.02 m cells, slope 0.1, inflow 4 m/s x 0.2 m and a gravel feed of
``--feed`` kg/s (all classes by mass) at the inlet, 3 s; window 1-3 s. Measured: the bed washes out
(232 of 241 bodies leave), the transport is set by the supply (README, "Bedload benchmark").
The older layouts (periodic, no feed) follow.

The gravel flume (``BASE_TOML`` below: ``cases/gravel_flume.toml`` as it was before it took a
pre-poured bed, the five thesis classes, 40-120 mm, mass fractions 0.2 each, placed at random
over a fixed rough base) made **periodic in x** with the bed slope as a
tilted gravity, g = 9.81 (sin b, 0, -cos b), tan b = S: the water and the grains that leave
downstream come back upstream, so the transport can become steady without a sediment feed.
Three layouts (``--mode``): ``surface`` (default; periodic, sloped, free surface under the open
top), ``lid`` (periodic, sloped, a free-slip lid instead of the free surface: water to the top)
and ``inflow`` (the shipped inflow/outflow flume, horizontal, no feed).

What limits it (session 3, 0.03 m cells, 212 grains, 1.2 x 0.3 m): no layout gave a steady
bedload. ``surface`` at S = 0.07 runs 2 s (the default; the transport still decays, from 0.06 to
0.004 m2/s between 0.2 and 2 s, as the grains settle into a bed) and blew up at 2.15 s when run
on (0.75 s with time.cfl = 0.25; 0.79 s at S = 0.03); ``lid`` blew up at 0.29 s (contact
stiffness 2e4 and 1e6 alike); ``inflow`` loses every grain through the outlet within 3 s. The
blow-ups are |v| > 20 m/s inside the grain layer, in the native coupled engine (a tilted gravity
also drives the air of the periodic free-surface box, which nothing holds; the lid case has no
air and failed sooner, so that is not the whole cause).
After a spin-up the script averages over the window [spin-up, end]:

- q_s: the net count of grain volume through the mid-length section (every lap counts), and for
  comparison the flume-mean grain volume flux sum V_i u_x,i / (L W) (all grains, every frame of
  the window; :func:`coupler.analysis.bedload.flume_mean_flux`);
- theta = tau / ((rho_s - rho) g D_m), D_m the volume-weighted mean diameter of the grains,
  tau = rho g h S the depth-slope product (h = the lid minus the mean elevation of the grain
  surface seen from above); the Eq. (6.1) stress and the grains' summed fluid force per bed area
  are printed beside it;
- q* = q_s / sqrt((s - 1) g D_m^3) and its ratio to Wong & Parker's 3.97 (theta - 0.0495)^1.5.

Last line: ``RESULT bedload_over_wong_parker=<ratio>`` (goal: within a factor 2, 0.5-2).
Long: run it under the CPU lock. ``--reuse`` recomputes the numbers of an existing run folder.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coupler.analysis import Window, bed_stress, bedload, froude, open_run, surface_size  # noqa: E402
from coupler.analysis.report import depth_slope_stress  # noqa: E402

#: The flume of the benchmark (the shipped gravel flume with grains placed at random; the --set keys
#: of :func:`overrides` coarsen it and pick the layout).
BASE_TOML = """name = "gravel_flume"
description = "The thesis's gravel flume scaled to one machine: mixed 40-120 mm clumps on a fixed rough base."

[domain]
lower = [0.0, 0.0, 0.0]
upper = [1.2, 0.3, 0.84]
cell_size = 0.01

[fluid]
free_surface = true
water_depth = 0.24
initial_velocity = [2.0, 0.0, 0.0]

[turbulence]
model = "smagorinsky"

[boundaries]
x_min = { type = "inflow", velocity = 2.0, depth = 0.24 }
x_max = { type = "outflow" }
y_min = { type = "no_slip" }
y_max = { type = "no_slip" }
z_max = { type = "atmosphere" }

[bed]
type = "grains"
grain_diameter = 0.03
layers = 1

[grains]
density = 2650.0
packing_height = 0.12
fraction_basis = "mass"
seed = 11
placement = "random"
region = { lower = [0.0, 0.0, 0.03], upper = [1.2, 0.3, 0.84] }

[[grains.classes]]
name = "D40"
diameter = 0.040
fraction = 0.2

[[grains.classes]]
name = "D50"
diameter = 0.050
fraction = 0.2

[[grains.classes]]
name = "D70"
diameter = 0.070
fraction = 0.2

[[grains.classes]]
name = "D90"
diameter = 0.090
fraction = 0.2

[[grains.classes]]
name = "D120"
diameter = 0.120
fraction = 0.2

[contact]
model = "hooke"
normal_stiffness = 1.0e6
restitution = 0.3
friction = 0.6

[time]
end = 2.0
cfl = 0.4

[output]
interval = 0.05
"""


def overrides(args: argparse.Namespace) -> list[str]:
    beta = math.atan(args.slope)
    g = 9.81
    length, width = args.length, 0.3
    height = args.height
    tilt = f"domain.gravity=[{g * math.sin(beta):.6f}, 0.0, {-g * math.cos(beta):.6f}]"
    periodic = ['boundaries.x_min={type="periodic"}', 'boundaries.x_max={type="periodic"}']
    if args.mode == "lid":
        sets = [*periodic, 'boundaries.z_max={type="free_slip"}', "fluid.free_surface=false", tilt]
    elif args.mode == "surface":
        sets = [
            *periodic,
            tilt,
            f"fluid.water_depth={args.depth}",
            'output.fields=["alpha_water", "velocity", "pressure", "solid_fraction", "nu_t"]',
        ]
    else:  # the shipped inflow/outflow flume with its free surface, horizontal
        sets = ['output.fields=["alpha_water", "velocity", "pressure", "solid_fraction", "nu_t"]']
    return (
        sets
        + [
            f"domain.cell_size={args.cell}",
            f"domain.upper=[{length}, {width}, {height}]",
            f"grains.region.upper=[{length}, {width}, {height - args.cell}]",
            f"grains.packing_height={args.packing}",
            f"fluid.initial_velocity=[{args.velocity}, 0.0, 0.0]",
            f"contact.normal_stiffness={args.stiffness}",
            f"time.end={args.time}",
            f"time.cfl={args.cfl}",
            f"output.interval={args.interval}",
            "output.vtk=false",
        ]
        + (['output.fields=["velocity", "pressure", "solid_fraction", "nu_t"]'] if args.mode == "lid" else [])
    )


def feed_overrides(args: argparse.Namespace) -> list[str]:
    """``--mode feed``: the shipped flume (``cases/gravel_flume.toml``: its settled bed, wall-function
    side walls) at ``--cell``, sloped, with a gravel feed of ``--feed`` kg/s of every class at the inlet."""
    return [
        f"domain.cell_size={args.cell}",
        f"domain.slope={args.slope}",
        f'boundaries.x_min={{type="inflow", velocity={args.velocity}, depth={args.inflow_depth}}}',
        f"fluid.initial_velocity=[{args.velocity}, 0.0, 0.0]",
        f"grains.feed={{rate={args.feed}}}",
        f"time.end={args.time}",
        f"output.interval={args.interval}",
        "output.vtk=false",
    ]


def recirculate_overrides(args: argparse.Namespace) -> list[str]:
    """``--mode recirculate``: the shipped flume as in ``feed`` mode, with a recirculating feed (every grain that
    leaves through the outlet enters again at the inlet, ``grains.feed.recirculate``), plus ``--feed`` kg/s if > 0."""
    feed = "{recirculate=true" + (f", rate={args.feed}" if args.feed > 0 else "") + "}"
    return [s if not s.startswith("grains.feed=") else f"grains.feed={feed}" for s in feed_overrides(args)]


def bed_profile(run: object, snapshot: int) -> froude.FroudeProfile:
    """Water surface, bed top (solid fraction > 0.3, joined to the floor) and depth per x of one snapshot."""
    x, _y, z = run.coordinates
    solid = run.fluid("solid_fraction", snapshot) if "solid_fraction" in run.fluid_fields else None
    g = run.gravity
    return froude.froude_profile(x, z, run.fluid("alpha_water", snapshot), run.fluid("velocity", snapshot), solid,
                                 z_lower=float(run.domain_bounds[0][2]), g_normal=float(-g[2]))


def middle(values: np.ndarray) -> np.ndarray:
    """The middle 80 % of a per-x array (the inlet's entry region and the outlet's drawdown left out)."""
    n = len(values)
    return values[int(0.1 * n): max(int(0.1 * n) + 1, int(np.ceil(0.9 * n)))]


def steadiness(run: object, t_end: float, length: float, step: float = 0.5) -> list[dict]:
    """Per ``step`` s: grains in the box, the mean bed top and depth (middle 80 %), the outlet and mid-length
    q_s over the last ``step`` s."""
    rows = []
    for t_b in np.arange(step, t_end + 1e-9, step):
        k = int(np.argmin(np.abs(run.time - t_b)))
        snap = int(np.argmin(np.abs(run.fluid_time - t_b)))
        prof = bed_profile(run, snap)
        part = bedload.bedload_of_run(run, Window(t_b - step, t_b), section_x=0.5 * length)
        rows.append({"t": float(run.time[k]), "inside": int(run.inside(k).sum()),
                     "bed": float(middle(prof.bed).mean()), "depth": float(middle(prof.h).mean()),
                     "outlet": part.outlet_total, "section": part.section_total})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--mode",
        choices=("lid", "surface", "inflow", "feed", "recirculate"),
        default="recirculate",
        help="lid: periodic, sloped, free-slip lid; surface: periodic, sloped, free surface; "
        "inflow: the shipped inflow/outflow flume (horizontal, no feed); feed: the shipped flume (settled bed, "
        "inflow/outflow) sloped, with a gravel feed at the inlet (--feed kg/s); recirculate (default): the same with "
        "every grain that leaves through the outlet entering again at the inlet (plus --feed kg/s if > 0)",
    )
    p.add_argument("--feed", type=float, default=None,
                   help="gravel feed (kg/s, all classes by mass); mode feed (default 2) and recirculate (default 0)")
    p.add_argument("--inflow-depth", type=float, default=0.2, help="inflow depth (m), mode feed")
    p.add_argument("--depth", type=float, default=0.27, help="initial water depth (m), mode surface")
    p.add_argument("--cell", type=float, default=None, help="fluid cell (m; feed 0.02, else 0.03)")
    p.add_argument("--length", type=float, default=1.2, help="flume length (m), periodic")
    p.add_argument("--height", type=float, default=0.66, help="box height (m): room to place the grains at random")
    p.add_argument("--slope", type=float, default=None, help="bed slope S = tan b (feed 0.1, else 0.07)")
    p.add_argument("--packing", type=float, default=0.09, help="grains.packing_height (m)")
    p.add_argument("--velocity", type=float, default=None, help="initial (feed: inflow) velocity (m/s; feed 4, else 2)")
    p.add_argument("--stiffness", type=float, default=2.0e4, help="contact.normal_stiffness (N/m)")
    p.add_argument("--time", type=float, default=None, help="simulated time (s; feed 3, else 2)")
    p.add_argument("--cfl", type=float, default=0.4, help="time.cfl")
    p.add_argument("--spinup", type=float, default=1.0, help="start of the averaging window (s)")
    p.add_argument(
        "--window-end",
        type=float,
        default=None,
        help="end of the averaging window (s; feed: the end, else 1.95: the frame at 2.0 s of the periodic layouts "
        "already holds the start of their blow-up, pressure +-4e5 Pa, grain fluid forces 10x)",
    )
    p.add_argument("--interval", type=float, default=0.05, help="output interval (s)")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "flume_bedload")
    p.add_argument("--reuse", action="store_true", help="analyse an existing run folder instead of running")
    args = p.parse_args(argv)
    feed = args.mode in ("feed", "recirculate")
    if args.feed is None:
        args.feed = 0.0 if args.mode == "recirculate" else 2.0
    for key, feed_value, other in (("cell", 0.02, 0.03), ("slope", 0.1, 0.07), ("velocity", 4.0, 2.0),
                                   ("time", 3.0, 2.0)):
        if getattr(args, key) is None:
            setattr(args, key, feed_value if feed else other)
    if args.window_end is None:
        args.window_end = args.time if feed else 1.95

    sets = {"feed": feed_overrides, "recirculate": recirculate_overrides}.get(args.mode, overrides)(args)
    wall = None
    if not args.reuse:
        from coupler.case import load_case, loads_case
        from coupler.runner import run_case

        if feed:
            case = load_case(ROOT / "cases" / "gravel_flume.toml", sets)
            print("case: cases/gravel_flume.toml --set " + " --set ".join(f"'{s}'" for s in sets), flush=True)
        else:
            case = loads_case(BASE_TOML, source="benchmarks/flume_bedload.py:BASE_TOML", overrides=sets)
            print("case: BASE_TOML --set " + " --set ".join(f"'{s}'" for s in sets), flush=True)
        t0 = time.perf_counter()
        run_case(case, args.out, force=True)
        wall = time.perf_counter() - t0
    if args.mode == "recirculate":
        with open_run(args.out) as run:
            ratio = analyse_recirculating(run, args, wall)
        print(f"RESULT bedload_over_wong_parker={ratio:.4f}")
        return 0
    with open_run(args.out) as run:
        wall = wall if wall is not None else float(run.summary.get("wall_time_s", float("nan")))
        t_end = float(run.time[-1])
        window = Window(args.spinup, args.window_end)
        frames = run.frames(window)
        raster = surface_size.raster_of_run(run, int(frames[-1]))
        bed_z = float(raster.height.mean())
        tau_ds, info = depth_slope_stress(run, window, bed_z)
        stress = bed_stress.bed_stress_of_run(run, window)
        load = bedload.bedload_of_run(run, window, section_x=0.5 * args.length, tau=tau_ds, tau_source="depth-slope")
        g = float(np.linalg.norm(run.gravity))
        rho = run.water[0]
        area = args.length * 0.3
        vol = np.pi * run.body("diameter") ** 3 / 6.0
        fx = run.body("fluid_force")[frames][:, :, 0].sum(axis=1)
        tau_grains = float(np.mean(fx)) / area
        tau_drag = float(np.mean(fx + rho * float(run.gravity[0]) * vol.sum())) / area
        print(f"mode {args.mode}")
        s = load.density_ratio
        d_m = load.mean_diameter
        rho_s = s * rho
        theta = bedload.shields_number(tau_ds, rho_s, rho, g, d_m)
        theta_61 = bedload.shields_number(stress.mean, rho_s, rho, g, d_m)
        q_flume = float(load.flume_rate.sum())
        q_section = load.section_total
        q_star_flume = bedload.einstein_number(q_flume, s, g, d_m)
        q_star = bedload.einstein_number(q_section, s, g, d_m)
        wp = float(bedload.wong_parker(theta))
        mpm = float(bedload.meyer_peter_muller(theta))
        n_exit = int(np.sum(np.isfinite(run.body("exit_time"))))
        if args.mode == "feed":
            lo_b, hi_b = run.domain_bounds
            exit_t = run.body("exit_time")
            print(f"fed {args.feed:g} kg/s = {args.feed / (rho_s * 0.3):.4g} m2/s of grain volume per width")
            print("| t (s) | grains in the box | q_s through mid-length over the last 0.5 s (m2/s) |")
            print("|---|---|---|")
            for t_b in np.arange(0.5, t_end + 1e-9, 0.5):
                k = int(np.argmin(np.abs(run.time - t_b)))
                x_k = run.body("position")[k][:, 0]
                gone = np.isfinite(exit_t) & (exit_t <= run.time[k])
                inside = int(np.sum((x_k >= lo_b[0]) & (x_k <= hi_b[0]) & ~gone))
                part = bedload.bedload_of_run(run, Window(t_b - 0.5, t_b), section_x=0.5 * args.length)
                print(f"| {run.time[k]:.2f} | {inside} | {part.section_total:.4g} |")
        speed = np.linalg.norm(run.body("velocity")[frames], axis=2)
        print(
            f"simulated {t_end:.3g} s, wall {wall:.1f} s, cost {wall / t_end:.1f} wall s per simulated s; "
            f"steps {run.summary.get('steps')}, grains {run.n_bodies} (exited {n_exit})"
        )
        print(
            f"window {args.spinup:g}-{float(run.time[frames[-1]]):.3g} s ({len(frames)} frames); "
            f"grid {args.cell} m, flume {args.length} x 0.3 m ({args.mode}), "
            f"slope {0 if args.mode == 'inflow' else args.slope}"
            + (f", feed {args.feed:g} kg/s" if args.mode == "feed" else "")
        )
        print(
            f"D_m {d_m * 1e3:.1f} mm, s {s:.3f}, depth h {info['depth_m']:.4f} m (surface: {info['surface_source']}), "
            f"water-surface slope {info['surface_slope']:.4g}, bed slope {info['bed_slope_from_gravity']:.4g}"
        )
        print(f"moving grains (> 0.3 m/s) per frame: mean {np.mean(np.sum(speed > 0.3, axis=1)):.1f} of {run.n_bodies}")
        print("| quantity | value |")
        print("|---|---|")
        for name, value in (
            ("tau depth-slope (Pa)", tau_ds),
            ("tau Eq. (6.1), mean (Pa)", stress.mean),
            ("tau = sum of the grains' fluid force x / bed area (Pa)", tau_grains),
            ("same without the buoyancy's x part (Pa)", tau_drag),
            ("theta (depth-slope)", theta),
            ("theta (Eq. (6.1))", theta_61),
            ("q_s flume mean (m2/s)", q_flume),
            ("q_s mid-section count (m2/s)", q_section),
            ("q* (section count)", q_star),
            ("q* (flume mean)", q_star_flume),
            ("q* Wong & Parker at theta", wp),
            ("q* Meyer-Peter & Müller at theta", mpm),
            ("q* / Wong & Parker (flume mean)", q_star_flume / wp if wp > 0 else float("nan")),
        ):
            print(f"| {name} | {value:.4g} |")
        ratio = q_star / wp if wp > 0 else float("inf")
        print(f"theta={theta:.4f} q*={q_star:.4g} q*_WP={wp:.4g}")
    print(f"RESULT bedload_over_wong_parker={ratio:.4f}")
    return 0


def analyse_recirculating(run: object, args: argparse.Namespace, wall: float | None) -> float:
    """The numbers of a ``--mode recirculate`` run (printed); returns q* (outlet) over Wong & Parker."""
    wall = wall if wall is not None else float(run.summary.get("wall_time_s", float("nan")))
    t_end = float(run.time[-1])
    window = Window(args.spinup, args.window_end)
    frames = run.frames(window)
    t0, t1 = window.bounds(run.time)
    g_vec = run.gravity
    g = float(np.linalg.norm(g_vec))
    rho = run.water[0]
    lower, upper = run.domain_bounds
    width = float(upper[1] - lower[1])
    floor = run.floor
    rows = steadiness(run, t_end, args.length)
    print("mode recirculate (every grain leaving through the outlet enters again at the inlet)"
          + (f", plus a feed of {args.feed:g} kg/s" if args.feed > 0 else ""))
    body, when, _where = run.exits
    print(f"{run.n_bodies} grains, {len(body)} exits of {len(np.unique(body))} of them in {t_end:.3g} s "
          f"(last exit {float(when.max()) if len(when) else float('nan'):.3g} s)")
    print("| t (s) | grains in the box | bed top above the floor (m) | depth over the bed (m) "
          "| q_s outlet, last 0.5 s (m2/s) | q_s mid-length, last 0.5 s (m2/s) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['t']:.2f} | {r['inside']} | {r['bed'] - floor:.4f} | {r['depth']:.4f} | {r['outlet']:.4g} "
              f"| {r['section']:.4g} |")
    in_window = [r for r in rows if r["t"] > t0 + 1e-9 and r["t"] <= t1 + 1e-9]
    for key, label in (("inside", "grains in the box"), ("bed", "bed top above the floor")):
        vals = np.array([r[key] - (floor if key == "bed" else 0.0) for r in in_window])
        if len(vals):
            spread = float((vals.max() - vals.min()) / vals.mean())
            print(f"steadiness over the window {t0:g}-{t1:g} s: {label} {vals.min():.4g}..{vals.max():.4g}, "
                  f"spread (max - min) / mean = {100 * spread:.1f} % ({'within' if spread <= 0.1 else 'NOT within'} "
                  f"10 %)")
    # depth over the moving bed: the water surface minus the bed top, per x, mean over the window's snapshots
    snaps = run.fluid_snapshots(window)
    profs = [bed_profile(run, int(k)) for k in snaps]
    depth = float(np.mean([middle(pr.h).mean() for pr in profs]))
    bed_top = float(np.mean([middle(pr.bed).mean() for pr in profs]))
    _tau, info = depth_slope_stress(run, window, bed_top)
    s_total = info["surface_slope"] + info["bed_slope_from_gravity"]
    tau_ds = rho * g * depth * s_total
    stress = bed_stress.bed_stress_of_run(run, window)
    load = bedload.bedload_of_run(run, window, section_x=0.5 * args.length, tau=tau_ds, tau_source="depth-slope")
    s = load.density_ratio
    d_m = load.mean_diameter
    rho_s = s * rho
    inside = run.inside(frames)
    fx = np.where(inside, run.body("fluid_force")[frames][:, :, 0], 0.0).sum(axis=1)
    tau_grains = float(np.mean(fx)) / (args.length * width)
    theta = bedload.shields_number(tau_ds, rho_s, rho, g, d_m)
    theta_61 = bedload.shields_number(stress.mean, rho_s, rho, g, d_m)
    theta_grains = bedload.shields_number(tau_grains, rho_s, rho, g, d_m)
    q_out = load.outlet_total
    q_star = bedload.einstein_number(q_out, s, g, d_m)
    q_star_sec = bedload.einstein_number(load.section_total, s, g, d_m)
    q_star_flume = bedload.einstein_number(float(load.flume_rate.sum()), s, g, d_m)
    wp = float(bedload.wong_parker(theta))
    print(f"simulated {t_end:.3g} s, wall {wall:.1f} s, cost {wall / t_end:.1f} wall s per simulated s; "
          f"steps {run.summary.get('steps')}")
    print(f"window {t0:g}-{t1:.3g} s ({len(frames)} frames, {len(snaps)} fluid snapshots); grid {args.cell} m, "
          f"flume {args.length} x {width:g} m, slope {args.slope}, inflow {args.velocity} m/s x {args.inflow_depth} m")
    print(f"D_m {d_m * 1e3:.1f} mm, s {s:.3f}; over the middle 80 % of the flume: bed top {bed_top - floor:.4f} m "
          f"above the floor, depth over it h {depth:.4f} m ({info['surface_source']}), slope S = bed "
          f"{info['bed_slope_from_gravity']:.4g} + water-surface fall {info['surface_slope']:.4g} = {s_total:.4g}")
    print("| class | exits in the window | q_s outlet (m2/s) | share | q*_i = q_s,i / sqrt((s-1) g D_i^3) |")
    print("|---|---|---|---|---|")
    d_class = [float(run.body("diameter")[run.body("class") == k][0]) if np.any(run.body("class") == k) else d_m
               for k in range(len(load.class_names))]
    for k, name in enumerate(load.class_names):
        share = load.outlet_rate[k] / q_out if q_out > 0 else float("nan")
        print(f"| {name} | {int(load.outlet_count[k])} | {load.outlet_rate[k]:.4g} | {share:.3f} | "
              f"{bedload.einstein_number(float(load.outlet_rate[k]), s, g, d_class[k]):.4g} |")
    print("| quantity | value |")
    print("|---|---|")
    for name, value in (
        ("tau depth-slope rho g h S over the moving bed (Pa)", tau_ds),
        ("tau Eq. (6.1), mean (Pa)", stress.mean),
        ("tau = sum of the grains' fluid force x / bed area (Pa)", tau_grains),
        ("theta (depth-slope)", theta),
        ("theta (Eq. (6.1))", theta_61),
        ("theta (grains' fluid force)", theta_grains),
        ("q_s outlet, every pass (m2/s)", q_out),
        ("q_s mid-section count (m2/s)", load.section_total),
        ("q_s flume mean (m2/s)", float(load.flume_rate.sum())),
        ("q* (outlet)", q_star),
        ("q* (mid-section)", q_star_sec),
        ("q* (flume mean)", q_star_flume),
        ("q* Wong & Parker at theta (depth-slope)", wp),
        ("q* Meyer-Peter & Müller at theta (depth-slope)", float(bedload.meyer_peter_muller(theta))),
        ("q* (outlet) / Wong & Parker at theta (Eq. (6.1))",
         q_star / float(bedload.wong_parker(theta_61)) if bedload.wong_parker(theta_61) > 0 else float("nan")),
        ("q* (outlet) / Wong & Parker at theta (grains' force)", q_star / float(bedload.wong_parker(theta_grains))),
    ):
        print(f"| {name} | {value:.4g} |")
    print(f"theta={theta:.4f} q*={q_star:.4g} q*_WP={wp:.4g}")
    return q_star / wp if wp > 0 else float("inf")


def lower_x(run: object) -> float:
    """The upstream end of the box (m): fed grains wait upstream of it until their entry time."""
    return float(run.domain_bounds[0][0])


if __name__ == "__main__":
    sys.exit(main())
