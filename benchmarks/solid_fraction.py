"""Solid fraction, rigid velocity, reset and force sums on the gravel flume: today's code vs sparse.

The flume of ``cases/gravel_flume.toml`` (today 120 x 30 x 46 = 165,600 cells, 165 clumps, 1,898
spheres, and its fixed bed; issue 11 measured it at 302,400 cells and 282 clumps) at its initial
poses (``coupler.placement.initial_bodies`` through ``DemModel.from_case``). Per operation, on 1 and on 2 numba threads:

* ``solid fraction``: grains on the four location sets merged with the bed. *Old*: today's
  dense serial kernel (``union_solid_fraction``) plus the dense bed merge of
  ``SolidMap.update``. *New*: :class:`coupler.native.solid.SolidCache` with the bed cached,
  every body moved since the last call (all recomputed: the flume's grains are in motion), and
  with no body moved (a bed at rest: nothing recomputed); ``sparse`` is
  :func:`~coupler.native.solid.sparse_solid_fraction` alone, without the bed;
* ``rigid velocity`` (A.3.61) at the three face sets;
* ``reset`` (A.3.70, with the limit for the resolved grains as ``reset = "auto"``): the rigid
  velocity, the copy of the predicted velocity, the face density and the blend. *Old*: the dense
  code of ``CoupledModel._reset_velocity``; *new*: covered locations only;
* ``fluid reset``: ``NativeFluid._reset`` as the coupled step runs it, on the fields the solid map
  hands it (solid fraction, rigid velocity, owner density, limit flag per location): *old* the
  dense boolean masks it used, *new* the covered locations only (``covered_field_reset``), its
  momentum included;
* ``force sums``: the alpha-weighted and the unweighted integrals of the exchange force (old:
  ``integrate_fluid_force`` on dense arrays; new: ``integrate_sparse_force`` on the covered
  values).

Each new result is checked equal to the old one (``np.array_equal``) before timing. Times are
the median of ``--repeats`` calls (ms). The last line is ``RESULT solid_map_speedup=<old/new>``:
solid fraction (all moving) + reset + force sums, old over new, on 2 threads.

The share of the step is printed against ``--step-ms``: the issue's 883 ms by default; pass the
step measured on the same machine (the loop's ``coupling.timings`` of ``cases/gravel_flume.toml``).

Usage: ``python benchmarks/solid_fraction.py [--repeats 7] [--step-ms 883]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coupler.case import load_case  # noqa: E402
from coupler.coupling.solid_map import SolidMap, bed_from_case  # noqa: E402
from coupler.native.dem.model import DemModel  # noqa: E402
from coupler.native.grid import Grid  # noqa: E402
from coupler.native.participants import FACES, NativeFluid  # noqa: E402
from coupler.native.solid import (  # noqa: E402
    LOCATIONS,
    LOCATIONS_UVW,
    SolidCache,
    SolidFraction,
    _location_lattice,
    _period,
    _sorted_spheres,
    blend_solid_velocity,
    face_average,
    face_average_at,
    fixed_bed_solid,
    grid_lattices,
    integrate_sparse_force,
    reset_solid_velocity,
    sparse_rigid_velocity_at,
    sparse_solid_fraction,
)
from coupler.native.solid_kernels import (  # noqa: E402
    integrate_component_force,
    rigid_velocity_component,
    union_solid_fraction,
)

REPO = Path(__file__).resolve().parents[1]
#: The native coupled flume step this is measured against (issue 11: 883 ms on 2 threads).
FLUME_STEP_MS = 883.0


def median_ms(call, repeats: int) -> float:
    call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


# --------------------------------------------------------------------------- today's code


def old_solid(grid, pos, rad, start, n, bed):
    """Today's solid_fraction (dense serial kernel + periodic copy) and CoupledModel._solid's merge."""
    alpha, owner = {}, {}
    for loc in LOCATIONS:
        origin, spacing, counts, wrap = _location_lattice(grid, loc)
        a, o = union_solid_fraction(origin, spacing, counts, wrap, pos, rad, start, 4)
        for ax in range(3):
            if wrap[ax] > 0 and counts[ax] > wrap[ax]:
                first, last = [slice(None)] * 3, [slice(None)] * 3
                first[ax], last[ax] = 0, -1
                a[tuple(last)] = a[tuple(first)]
                o[tuple(last)] = o[tuple(first)]
        a_b = bed.alpha[loc]
        bed_owns = (a_b > 0.0) & (a_b > a)
        o[bed_owns] = n
        alpha[loc], owner[loc] = np.minimum(1.0, a + a_b), o
    return SolidFraction(grid=grid, alpha=alpha, owner=owner, n_bodies=n)


def old_rigid(solid, pos, vel, om):
    period = _period(solid.grid)
    out = []
    for comp, loc in enumerate(LOCATIONS_UVW):
        origin, spacing, _, _ = _location_lattice(solid.grid, loc)
        out.append(rigid_velocity_component(origin, spacing, period, solid.owner[loc], pos, vel, om, comp))
    return out


def old_reset(solid, u, pos, vel, om, rho_ccc, density, limit):
    """The body of CoupledModel._reset_velocity on arrays (returns u after, u before)."""
    us = old_rigid(solid, pos, vel, om)
    n = len(limit) - 1
    after, before = [], []
    for axis, loc in enumerate(LOCATIONS_UVW):
        ua = u[axis].copy()
        before.append(ua.copy())
        alpha, owner = solid.alpha[loc], solid.owner[loc]
        covered = alpha > 0.0
        full = covered & limit[np.clip(owner, 0, n)] & (owner >= 0)
        part = covered & ~full
        ua[full] = us[axis][full]
        rho_f = face_average(solid.grid, rho_ccc, axis)[part]
        ua[part] = blend_solid_velocity(ua[part], us[axis][part], alpha[part], density[owner[part]], rho_f)
        after.append(ua)
    return after, before


def old_forces(solid, dens, pos):
    """integrate_fluid_force weighted (buoyancy) and unweighted (exchange), as CoupledModel._integrate.

    The flume has no periodic axis, so no duplicate face is cut.
    """
    out = []
    for weighted in (True, False):
        force = np.zeros((len(pos), 3))
        torque = np.zeros((len(pos), 3))
        for comp, loc in enumerate(LOCATIONS_UVW):
            origin, spacing, _, _ = _location_lattice(solid.grid, loc)
            alpha = solid.alpha[loc] if weighted else (solid.alpha[loc] > 0.0).astype(np.float64)
            integrate_component_force(
                origin, spacing, _period(solid.grid), alpha, solid.owner[loc], dens[comp], pos, comp, force, torque
            )
        out.append((force, torque))
    return out


def old_fluid_reset(fluid, dt):
    """The dense body of ``NativeFluid._reset`` before the covered-only kernel (boolean masks)."""
    model, grid = fluid.model, fluid.grid
    alpha, us = fluid._solid["solid_fraction"], fluid._solid["solid_velocity"]
    rho_s, limit = fluid._solid["solid_density"], fluid._solid["solid_limit"]
    density = fluid._fluid_density()
    before = {}
    for name, loc in FACES:
        u = getattr(model, name)
        before[loc] = u.copy()
        a = alpha[loc]
        covered = a > 0.0
        full = covered & (limit[loc] > 0.5)
        part = covered & ~full
        u[full] = us[loc][full]
        u[part] = blend_solid_velocity(u[part], us[loc][part], a[part], rho_s[loc][part], density[loc][part])
    model.boundaries.apply_to_velocity(grid, model.u_fcc, model.v_cfc, model.w_ccf, model.time)
    return {loc: density[loc] * (before[loc] - getattr(model, name)) / dt * grid.cell_volume for name, loc in FACES}


# --------------------------------------------------------------------------- new code


def new_reset(sparse, u, pos, vel, om, rho_ccc, density, limit, grid):
    after, before = [], []
    for axis, loc in enumerate(LOCATIONS_UVW):
        s = sparse[loc]
        ua = u[axis].copy()  # the benchmark's fresh field (the model resets in place)
        before.append(ua.reshape(-1)[s.index])  # u^p where the exchange force needs it
        us = sparse_rigid_velocity_at(s, pos, vel, om)
        reset_solid_velocity(ua, s, us, face_average_at(grid, rho_ccc, axis, s.index), density, limit)
        after.append(ua)
    return after, before


def new_forces(sparse, dens_at, pos):
    faces = {loc: sparse[loc] for loc in LOCATIONS_UVW}
    return [integrate_sparse_force(faces, dens_at, pos, weighted=w) for w in (True, False)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--step-ms", type=float, default=FLUME_STEP_MS,
                        help="the native coupled flume step (ms) the share is taken of")
    args = parser.parse_args()
    case = load_case(REPO / "cases" / "gravel_flume.toml")
    grid = Grid.from_case(case)
    dem = DemModel.from_case(case)
    spos, srad, sbody = np.asarray(dem.sphere_position), np.asarray(dem.sphere_radius), np.asarray(dem.sphere_body)
    n = len(np.asarray(dem.mass))
    pos, rad, start = _sorted_spheres("benchmark", spos, srad, sbody, n, 4)
    rng = np.random.default_rng(1)
    body_pos = np.zeros((n + 1, 3))
    body_vel = np.zeros((n + 1, 3))
    body_om = np.zeros((n + 1, 3))
    body_pos[:n] = np.asarray(dem.position)
    body_vel[:n], body_om[:n] = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    density = np.full(n + 1, 2650.0)
    limit = np.ones(n + 1, dtype=bool)
    limit[-1] = False  # the bed is blended, as reset = "auto"
    limit[: n // 4] = False  # and a quarter of the grains, so that both branches run
    rho_ccc = np.where(grid.centres(2)[None, None, :] < 0.24, 1000.0, 1.2) * np.ones(grid.shape)
    u = [rng.normal(size=grid.face_shape(a)) for a in range(3)]
    dens = [rng.normal(size=grid.face_shape(a)) for a in range(3)]
    lattices = grid_lattices(grid)
    fluid = NativeFluid()
    fluid.initialize(case)
    fluid._started = True  # fields held without the reset at t = 0
    # the bed as the coupled step merges it (SolidMap's dense bed fraction per location set)
    bed_old = SimpleNamespace(alpha=SolidMap(lattices, np.zeros(0), np.zeros(0, np.int64), np.zeros(0),
                                             bed=bed_from_case(case))._bed_alpha)
    bed_new = fixed_bed_solid(case, lattices)
    print(
        f"gravel_flume: {grid.shape} = {grid.n_cells} cells, {n} clumps, {len(srad)} spheres; "
        f"load average {os.getloadavg()[0]:.2f} (2 cores shared)"
    )
    rows = []
    numba_threads = numba.config.NUMBA_NUM_THREADS
    totals = {}

    def measure(threads: int) -> tuple[dict[str, float], dict]:
        numba.set_num_threads(threads)
        # ---- correctness first: the new results equal today's
        solid = old_solid(grid, pos, rad, start, n, bed_old)
        cache = SolidCache(lattices, n, bed=bed_new)
        sparse = cache.update(spos, srad, sbody)
        for loc in LOCATIONS:
            a, o = sparse[loc].dense()
            assert np.array_equal(a, solid.alpha[loc]) and np.array_equal(o, solid.owner[loc]), loc
        a_old, b_old = old_reset(solid, u, body_pos, body_vel, body_om, rho_ccc, density, limit)
        a_new, b_new = new_reset(sparse, u, body_pos, body_vel, body_om, rho_ccc, density, limit, grid)
        for axis, loc in enumerate(LOCATIONS_UVW):
            assert np.array_equal(a_old[axis], a_new[axis])
            assert np.array_equal(b_old[axis].reshape(-1)[sparse[loc].index], b_new[axis])
        dens_at = {loc: dens[a].reshape(-1)[sparse[loc].index] for a, loc in enumerate(LOCATIONS_UVW)}
        pairs = zip(old_forces(solid, dens, body_pos), new_forces(sparse, dens_at, body_pos), strict=True)
        for (f0, t0), (f1, t1) in pairs:
            assert np.array_equal(f0, f1) and np.array_equal(t0, t1)

        # ---- timings
        shift = [0]

        def moved_update() -> None:
            # every body moved by 0.1 mm, far above its margin (all recomputed)
            shift[0] ^= 1
            cache.update(spos + 1e-4 * shift[0], srad, sbody)
            assert cache.recomputed == n

        def still_update() -> None:
            cache.update(spos, srad, sbody)

        t = {}
        t["solid_old"] = median_ms(lambda: old_solid(grid, pos, rad, start, n, bed_old), args.repeats)
        t["solid_new"] = median_ms(moved_update, args.repeats)
        cache.update(spos, srad, sbody)
        t["solid_rest"] = median_ms(still_update, args.repeats)
        assert cache.recomputed == 0
        t["sparse"] = median_ms(
            lambda: [sparse_solid_fraction(lat, spos, srad, sbody, n) for lat in lattices.values()], args.repeats
        )
        t["rigid_old"] = median_ms(lambda: old_rigid(solid, body_pos, body_vel, body_om), args.repeats)
        t["rigid_new"] = median_ms(
            lambda: [sparse_rigid_velocity_at(sparse[loc], body_pos, body_vel, body_om) for loc in LOCATIONS_UVW],
            args.repeats,
        )
        t["reset_old"] = median_ms(
            lambda: old_reset(solid, u, body_pos, body_vel, body_om, rho_ccc, density, limit), args.repeats
        )
        t["reset_new"] = median_ms(
            lambda: new_reset(sparse, u, body_pos, body_vel, body_om, rho_ccc, density, limit, grid), args.repeats
        )
        # the reset as NativeFluid runs it, on the fields the solid map hands it
        us_faces = old_rigid(solid, body_pos, body_vel, body_om)
        fields = {"solid_fraction": {}, "solid_velocity": {}, "solid_density": {}, "solid_limit": {}}
        for axis, loc in enumerate(LOCATIONS_UVW):
            owner = solid.owner[loc]
            fields["solid_fraction"][loc] = solid.alpha[loc]
            fields["solid_velocity"][loc] = us_faces[axis]
            fields["solid_density"][loc] = np.where(owner >= 0, density[np.clip(owner, 0, n)], 0.0)
            fields["solid_limit"][loc] = ((solid.alpha[loc] > 0.0) & (owner >= 0)
                                          & limit[np.clip(owner, 0, n)]).astype(np.float64)
        for key, values in fields.items():
            fluid.write(key, values)
        for axis, (name, _) in enumerate(FACES):
            getattr(fluid.model, name)[...] = u[axis]
        f_old = old_fluid_reset(fluid, 1e-3)
        u_old = [getattr(fluid.model, name).copy() for name, _ in FACES]
        for axis, (name, _) in enumerate(FACES):
            getattr(fluid.model, name)[...] = u[axis]
        fluid._reset(1e-3)
        f_new = fluid.read("reset_force")
        for axis, (name, loc) in enumerate(FACES):
            assert np.array_equal(getattr(fluid.model, name), u_old[axis]) and np.array_equal(f_new[loc], f_old[loc])
        # (repeated resets of the same fields converge u; the work per call is the same)
        t["fluid_reset_old"] = median_ms(lambda: old_fluid_reset(fluid, 1e-3), args.repeats)
        t["fluid_reset_new"] = median_ms(lambda: fluid._reset(1e-3), args.repeats)
        t["force_old"] = median_ms(lambda: old_forces(solid, dens, body_pos), args.repeats)
        t["force_new"] = median_ms(lambda: new_forces(sparse, dens_at, body_pos), args.repeats)
        return t, sparse

    for threads in sorted({1, min(2, numba_threads)}):
        t, sparse = measure(threads)
        totals[threads] = t
        rows += [
            (threads, "solid fraction, 4 sets + bed (all moved)", t["solid_old"], t["solid_new"]),
            (threads, "solid fraction, 4 sets + bed (none moved)", t["solid_old"], t["solid_rest"]),
            (threads, "sparse_solid_fraction, 4 sets, no bed", t["solid_old"], t["sparse"]),
            (threads, "rigid velocity (A.3.61), 3 face sets", t["rigid_old"], t["rigid_new"]),
            (threads, "reset (A.3.70) incl. rigid velocity", t["reset_old"], t["reset_new"]),
            (threads, "NativeFluid reset on the given fields", t["fluid_reset_old"], t["fluid_reset_new"]),
            (threads, "force sums (weighted + exchange)", t["force_old"], t["force_new"]),
        ]
    print(f"covered locations: {', '.join(f'{loc} {sparse[loc].size}' for loc in LOCATIONS)} of ~{grid.n_cells}")
    print(f"{'threads':>7}  {'operation':<44} {'old ms':>8} {'new ms':>8} {'old/new':>8}")
    for threads, name, old, new in rows:
        print(f"{threads:>7}  {name:<44} {old:8.2f} {new:8.2f} {old / new:8.2f}")
    t2 = totals[max(totals)]
    old_sum = t2["solid_old"] + t2["reset_old"] + t2["force_old"]
    new_sum = t2["solid_new"] + t2["reset_new"] + t2["force_new"]
    step = args.step_ms
    wired = t2["solid_new"] + t2["fluid_reset_new"]
    print(
        f"on {max(totals)} threads: solid fraction + reset + force sums {old_sum:.1f} ms -> {new_sum:.1f} ms; "
        f"solid fraction + reset {t2['solid_old'] + t2['reset_old']:.1f} -> {t2['solid_new'] + t2['reset_new']:.1f} ms "
        f"= {100 * (t2['solid_new'] + t2['reset_new']) / step:.1f} % of a {step:.0f} ms flume step (goal 10 %); "
        f"with the reset as NativeFluid runs it: {wired:.1f} ms = {100 * wired / step:.1f} %"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print(f"RESULT solid_map_speedup={old_sum / new_sum:.2f}")


if __name__ == "__main__":
    main()
