"""Rigid velocity, reset, force sums and the cache on covered locations only, against today's code.

Today's code: the dense kernels :func:`~coupler.native.solid_kernels.rigid_velocity_component`
and :func:`~coupler.native.solid_kernels.integrate_component_force`, the masks and
:func:`~coupler.native.solid.blend_solid_velocity` of ``CoupledModel._reset_velocity`` and
:func:`~coupler.native.solid.face_average`. Sparse results must be the same floats
(``np.array_equal``).
"""

from __future__ import annotations

import numpy as np
import pytest

from coupler.native.grid import Grid
from coupler.native.solid import (
    LOCATIONS,
    LOCATIONS_UVW,
    SolidCache,
    _location_lattice,
    _period,
    blend_solid_velocity,
    face_average,
    face_average_at,
    grid_lattices,
    integrate_fluid_force,
    integrate_sparse_force,
    merge_bed,
    reset_solid_velocity,
    rigid_velocity,
    solid_fraction,
    sparse_rigid_velocity_at,
    sparse_solid_fraction,
    sparse_solids,
)
from coupler.native.solid_kernels import integrate_component_force, rigid_velocity_component

GRID = Grid((0.0, 0.0, 0.0), (12, 9, 10), (0.01, 0.011, 0.012), (True, False, False))


def scene(seed: int, n_bodies: int = 6):
    rng = np.random.default_rng(seed)
    box = np.array(GRID.upper)
    centres, radii, body = [], [], []
    for b in range(n_bodies):
        centre = rng.uniform(0.1, 0.9, 3) * box
        centre[0] = rng.uniform(0.0, box[0])  # some cross the periodic x faces
        for _ in range(rng.integers(1, 4)):
            centres.append(centre + rng.normal(0.0, 0.005, 3))
            radii.append(rng.uniform(0.008, 0.018))
            body.append(b)
    return np.array(centres), np.array(radii), np.array(body, dtype=np.int64)


def body_state(seed: int, n: int):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 1.0, (n, 3)) * np.array(GRID.upper)
    return pos, rng.normal(size=(n, 3)), 10.0 * rng.normal(size=(n, 3))


def test_rigid_velocity_equals_the_dense_kernel():
    centres, radii, body = scene(1)
    solid = solid_fraction(GRID, centres, radii, body, 6)
    pos, vel, om = body_state(2, 6)
    us = rigid_velocity(solid, pos, vel, om)
    sparse = sparse_solids(solid)
    for comp, loc in enumerate(LOCATIONS_UVW):
        origin, spacing, _, _ = _location_lattice(GRID, loc)
        dense = rigid_velocity_component(origin, spacing, _period(GRID), solid.owner[loc], pos, vel, om, comp)
        assert np.array_equal(us[comp], dense)
        at = sparse_rigid_velocity_at(sparse[loc], pos, vel, om)
        assert np.array_equal(at, dense.reshape(-1)[sparse[loc].index])
    # a collocated lattice gives all three components
    cells = sparse["ccc"]
    all3 = sparse_rigid_velocity_at(cells, pos, vel, om)
    assert all3.shape == (cells.size, 3)
    origin, spacing, _, _ = _location_lattice(GRID, "ccc")
    for comp in range(3):
        dense = rigid_velocity_component(origin, spacing, _period(GRID), solid.owner["ccc"], pos, vel, om, comp)
        assert np.array_equal(all3[:, comp], dense.reshape(-1)[cells.index])


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_face_average_at_equals_face_average(axis):
    rho = np.random.default_rng(3).uniform(1.0, 1000.0, GRID.shape)
    full = face_average(GRID, rho, axis).reshape(-1)
    index = np.arange(full.size, dtype=np.int64)
    assert np.array_equal(face_average_at(GRID, rho, axis, index), full)


def todays_reset(u, us, alpha, owner, density, limit, rho_f_faces):
    """The masks and blend of CoupledModel._reset_velocity (one component)."""
    u = u.copy()
    n = len(limit) - 1
    covered = alpha > 0.0
    full = covered & limit[np.clip(owner, 0, n)] & (owner >= 0)
    part = covered & ~full
    u[full] = us[full]
    if part.any():
        u[part] = blend_solid_velocity(u[part], us[part], alpha[part], density[owner[part]], rho_f_faces[part])
    return u


def test_reset_equals_todays_masks_and_blend():
    centres, radii, body = scene(4)
    solid = solid_fraction(GRID, centres, radii, body, 6)
    pos, vel, om = body_state(5, 6)
    us = rigid_velocity(solid, pos, vel, om)
    rng = np.random.default_rng(6)
    rho = rng.uniform(1.2, 1000.0, GRID.shape)
    density = np.array([2650.0, 2000.0, 2650.0, 3000.0, 2650.0, 2500.0])
    limit = np.array([True, False, True, False, False, True])
    sparse = sparse_solids(solid)
    for axis, loc in enumerate(LOCATIONS_UVW):
        u = rng.normal(size=GRID.face_shape(axis))
        rho_f = face_average(GRID, rho, axis)
        expected = todays_reset(u, us[axis], solid.alpha[loc], solid.owner[loc], density, limit, rho_f)
        s = sparse[loc]
        u_new = u.copy()
        reset_solid_velocity(
            u_new,
            s,
            sparse_rigid_velocity_at(s, pos, vel, om),
            face_average_at(GRID, rho, axis, s.index),
            density,
            limit,
        )
        assert np.array_equal(u_new, expected), loc


def todays_force(solid, dens, pos, weighted):
    period = _period(GRID)
    force = np.zeros((len(pos), 3))
    torque = np.zeros((len(pos), 3))
    for comp, loc in enumerate(LOCATIONS_UVW):
        origin, spacing, _, _ = _location_lattice(GRID, loc)
        alpha = solid.alpha[loc] if weighted else (solid.alpha[loc] > 0).astype(np.float64)
        owner, f = solid.owner[loc], dens[comp]
        if GRID.periodic[comp]:
            cut = [slice(None)] * 3
            cut[comp] = slice(0, -1)
            alpha, owner, f = alpha[tuple(cut)], owner[tuple(cut)], f[tuple(cut)]
        integrate_component_force(
            origin, spacing, period, np.ascontiguousarray(alpha), np.ascontiguousarray(owner),
            np.ascontiguousarray(f), pos, comp, force, torque,
        )  # fmt: skip
    return force, torque


@pytest.mark.parametrize("weighted", [True, False])
def test_force_sums_equal_the_dense_kernel(weighted):
    centres, radii, body = scene(7)
    solid = solid_fraction(GRID, centres, radii, body, 6)
    pos, _, _ = body_state(8, 6)
    rng = np.random.default_rng(9)
    dens = [rng.normal(size=GRID.face_shape(a)) for a in range(3)]
    dens[0][-1] = dens[0][0]
    f_old, t_old = todays_force(solid, dens, pos, weighted)
    sparse = {loc: s for loc, s in sparse_solids(solid).items() if loc != "ccc"}
    f_new, t_new = integrate_sparse_force(sparse, dict(zip(LOCATIONS_UVW, dens, strict=True)), pos, weighted)
    assert np.array_equal(f_new, f_old) and np.array_equal(t_new, t_old)
    # the same from values at the covered locations only
    at = {loc: dens[a].reshape(-1)[sparse[loc].index] for a, loc in enumerate(LOCATIONS_UVW)}
    f_at, t_at = integrate_sparse_force(sparse, at, pos, weighted)
    assert np.array_equal(f_at, f_old) and np.array_equal(t_at, t_old)
    if weighted:
        f_api, t_api = integrate_fluid_force(solid, *dens, pos)
        assert np.array_equal(f_api, f_old) and np.array_equal(t_api, t_old)
    assert np.abs(f_old).max() > 0.0


def test_force_on_a_collocated_lattice_sums_three_components():
    centres, radii, body = scene(10)
    lattice = grid_lattices(GRID)["ccc"]
    s = sparse_solid_fraction(lattice, centres, radii, body, 6)
    pos, _, _ = body_state(11, 6)
    f = np.random.default_rng(12).normal(size=(*GRID.shape, 3))
    force, torque = integrate_sparse_force({"cell": s}, {"cell": f}, pos)
    vol = lattice.cell_volume
    f_ref = np.zeros((6, 3))
    t_ref = np.zeros((6, 3))
    period = _period(GRID)
    for e, idx in enumerate(s.index):
        ijk = np.array(np.unravel_index(idx, GRID.shape))
        r = lattice.origin + ijk * lattice.spacing - pos[s.owner[e]]
        r -= period * np.floor(np.divide(r, period, out=np.zeros(3), where=period > 0) + 0.5) * (period > 0)
        fv = s.alpha[e] * f.reshape(-1, 3)[idx] * vol
        f_ref[s.owner[e]] += fv
        t_ref[s.owner[e]] += np.cross(r, fv)
    np.testing.assert_allclose(force, f_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(torque, t_ref, rtol=1e-12, atol=1e-17)


def fresh(lattices, centres, radii, body, n, bed=None):
    out = {}
    for loc, lat in lattices.items():
        s = sparse_solid_fraction(lat, centres, radii, body, n)
        out[loc] = s if bed is None else merge_bed(s, bed[loc], n)
    return out


def assert_same(a, b):
    for loc in a:
        assert np.array_equal(a[loc].index, b[loc].index), loc
        assert np.array_equal(a[loc].alpha, b[loc].alpha), loc
        assert np.array_equal(a[loc].owner, b[loc].owner), loc


def test_cache_recomputes_only_moved_bodies_and_equals_a_fresh_computation():
    centres, radii, body = scene(13, n_bodies=8)
    lattices = grid_lattices(GRID)
    bed_c = np.array([[0.03, 0.03, 0.0], [0.09, 0.05, 0.0]])
    bed = {
        loc: sparse_solid_fraction(lat, bed_c, np.array([0.03, 0.03]), np.zeros(2, np.int64), 1)
        for loc, lat in lattices.items()
    }
    cache = SolidCache(lattices, 8, bed=bed)
    assert_same(cache.update(centres, radii, body), fresh(lattices, centres, radii, body, 8, bed))
    assert cache.recomputed == 8
    assert_same(cache.update(centres, radii, body), fresh(lattices, centres, radii, body, 8, bed))
    assert cache.recomputed == 0
    rng = np.random.default_rng(14)
    margin = cache._margin.copy()
    assert np.all(margin > 0.0) and np.all(margin <= 0.5 * min(GRID.spacing) / 4)
    # bodies 0-3 creep by 0.4 of their margin (kept), 4-5 move by a cell (recomputed)
    moved = centres.copy()
    for b in range(6):
        step = rng.normal(size=3)
        step *= (0.4 * margin[b] if b < 4 else 0.01) / np.linalg.norm(step)
        moved[body == b] += step
    got = cache.update(moved, radii, body)
    assert cache.recomputed == 2
    assert_same(got, fresh(lattices, moved, radii, body, 8, bed))
    # a body leaves (its spheres dropped) and the others stay
    keep = body != 7
    got = cache.update(moved[keep], radii[keep], body[keep])
    assert cache.recomputed == 1
    assert_same(got, fresh(lattices, moved[keep], radii[keep], body[keep], 8, bed))
    assert not np.any(got["ccc"].owner == 7) or np.all(got["ccc"].owner[got["ccc"].owner == 7] == 8)


def test_cache_margin_is_a_safe_bound():
    """Many random creeps just under half the margin: every result equals a fresh one."""
    centres, radii, body = scene(15, n_bodies=5)
    lattices = {loc: lat for loc, lat in grid_lattices(GRID).items() if loc in LOCATIONS}
    cache = SolidCache(lattices, 5)
    cache.update(centres, radii, body)
    rng = np.random.default_rng(16)
    for _ in range(20):
        base = cache._pos.copy()  # the poses the kept entries belong to
        order = np.argsort(body, kind="stable")
        moved = centres.copy()
        moved[order] = base
        for b in range(5):
            step = rng.normal(size=3)
            moved[body == b] += step * 0.49 * cache._margin[b] / np.linalg.norm(step)
        got = cache.update(moved, radii, body)
        assert cache.recomputed == 0
        assert_same(got, fresh(lattices, moved, radii, body, 5))


def test_cache_creep_adds_up_to_a_recomputation():
    """Two creeps of 0.3 margin: the second is 0.6 from the pose the entries belong to."""
    centres, radii, body = scene(17, n_bodies=3)
    lattices = grid_lattices(GRID)
    cache = SolidCache(lattices, 3)
    cache.update(centres, radii, body)
    step = np.zeros_like(centres)
    step[:, 2] = 0.3 * cache._margin[body]
    cache.update(centres + step, radii, body)
    assert cache.recomputed == 0
    got = cache.update(centres + 2.0 * step, radii, body)
    assert cache.recomputed == 3
    assert_same(got, fresh(lattices, centres + 2.0 * step, radii, body, 3))
