"""The solid-phase numba kernels against slow, obviously correct numpy references."""

from __future__ import annotations

import numpy as np

from coupler.native.grid import Grid
from coupler.native.solid import (
    LOCATIONS,
    _location_lattice,
    _period,
    integrate_fluid_force,
    rigid_velocity,
    solid_fraction,
)


def _reference_fraction(grid: Grid, loc: str, centres, radii, body, n_bodies, n_sub):
    """Brute force: every sub-sample of every control volume against every sphere (minimum image)."""
    origin, spacing, counts, wrap = _location_lattice(grid, loc)
    period = _period(grid)
    axes = []
    for a in range(3):
        base = origin[a] + np.arange(counts[a]) * spacing[a]
        offs = ((np.arange(n_sub) + 0.5) / n_sub - 0.5) * spacing[a]
        axes.append((base[:, None] + offs[None, :]).reshape(-1))
    px, py, pz = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([px, py, pz], axis=-1)
    per_body = np.zeros((n_bodies, *counts))
    for b in range(n_bodies):
        inside = np.zeros(px.shape, dtype=bool)
        for c, r in zip(centres[body == b], radii[body == b], strict=True):
            d = pts - c
            for a in range(3):
                if period[a] > 0:
                    d[..., a] -= period[a] * np.floor(d[..., a] / period[a] + 0.5)
            inside |= (d**2).sum(axis=-1) <= r * r
        shaped = inside.reshape(counts[0], n_sub, counts[1], n_sub, counts[2], n_sub)
        per_body[b] = shaped.mean(axis=(1, 3, 5))
    alpha = np.minimum(per_body.sum(axis=0), 1.0)
    owner = np.where(alpha > 0, per_body.argmax(axis=0), -1)
    return alpha, owner, per_body


def _scene(periodic):
    grid = Grid((0.0, 0.0, 0.0), (10, 8, 9), (0.01, 0.012, 0.011), periodic)
    rng = np.random.default_rng(3)
    centres = np.array(
        [[0.005, 0.05, 0.05], [0.012, 0.055, 0.052], [0.06, 0.02, 0.03], [0.066, 0.02, 0.04], [0.07, 0.09, 0.09]]
    )
    centres += rng.uniform(-1e-3, 1e-3, centres.shape)
    radii = np.array([0.012, 0.01, 0.015, 0.011, 0.013])
    body = np.array([0, 0, 1, 1, 2])
    return grid, centres, radii, body


def test_union_fraction_matches_brute_force_walls_and_periodic():
    for periodic in ((False, False, False), (True, False, True)):
        grid, centres, radii, body = _scene(periodic)
        solid = solid_fraction(grid, centres, radii, body, 3, n_sub=3)
        for loc in LOCATIONS:
            alpha_ref, owner_ref, per_body = _reference_fraction(grid, loc, centres, radii, body, 3, 3)
            np.testing.assert_allclose(solid.alpha[loc], alpha_ref, rtol=0.0, atol=1e-12)
            # the owner agrees wherever the largest share is unique
            top2 = np.sort(per_body, axis=0)[-2:]
            unique = (alpha_ref > 0) & (top2[1] - top2[0] > 1e-9)
            assert np.array_equal(solid.owner[loc][unique], owner_ref[unique]), (periodic, loc)
            assert np.array_equal(solid.owner[loc] >= 0, alpha_ref > 0)


def test_overlapping_grains_cap_at_one():
    grid = Grid((0.0, 0.0, 0.0), (6, 6, 6), (0.01, 0.01, 0.01))
    centres = np.array([[0.03, 0.03, 0.03], [0.031, 0.03, 0.03]])
    solid = solid_fraction(grid, centres, np.array([0.02, 0.02]), np.array([0, 1]), 2, n_sub=4)
    assert solid.alpha["ccc"].max() <= 1.0 + 1e-12
    assert solid.alpha["ccc"].max() >= 1.0 - 1e-12


def test_rigid_velocity_and_force_kernels_match_reference():
    grid, centres, radii, body = _scene((True, False, False))
    solid = solid_fraction(grid, centres, radii, body, 3, n_sub=2)
    rng = np.random.default_rng(5)
    pos = np.array([[0.008, 0.052, 0.051], [0.063, 0.02, 0.035], [0.07, 0.09, 0.09]])
    vel = rng.normal(size=(3, 3))
    om = rng.normal(size=(3, 3)) * 10
    us = rigid_velocity(solid, pos, vel, om)
    period = _period(grid)
    dens = [rng.normal(size=grid.face_shape(a)) for a in range(3)]
    for a in range(3):
        dens[a][-1] = dens[a][0] if a == 0 else dens[a][-1]  # periodic x: last x-face equals first
    force, torque = integrate_fluid_force(solid, dens[0], dens[1], dens[2], pos)
    f_ref = np.zeros((3, 3))
    t_ref = np.zeros((3, 3))
    vol = grid.cell_volume
    for a, loc in enumerate(("fcc", "cfc", "ccf")):
        origin, spacing, counts, _ = _location_lattice(grid, loc)
        owner = solid.owner[loc]
        for idx in zip(*np.nonzero(owner >= 0), strict=True):
            b = owner[idx]
            x = origin + np.array(idx) * spacing
            r = x - pos[b]
            for ax in range(3):
                if period[ax] > 0:
                    r[ax] -= period[ax] * np.floor(r[ax] / period[ax] + 0.5)
            expected = (vel[b] + np.cross(om[b], r))[a]
            assert abs(us[a][idx] - expected) <= 1e-12 * (1 + abs(expected))
            if a == 0 and idx[0] == counts[0] - 1:
                continue  # duplicate periodic face
            e = np.zeros(3)
            e[a] = solid.alpha[loc][idx] * dens[a][idx] * vol
            f_ref[b] += e
            t_ref[b] += np.cross(r, e)
        assert np.all(us[a][owner < 0] == 0.0)
    np.testing.assert_allclose(force, f_ref, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(torque, t_ref, rtol=1e-12, atol=1e-20)
