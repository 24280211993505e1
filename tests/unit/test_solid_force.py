"""Force integral (A.3.43), viscous operator, and the A.3.70 reset on prescribed fields."""

from __future__ import annotations

import numpy as np

from coupler.native.grid import Grid
from coupler.native.solid import (
    blend_solid_velocity,
    fluid_force_density,
    integrate_fluid_force,
    solid_fraction,
    viscous_force_density,
)

G = 9.81
RHO_W = 998.2
RHO_A = 1.204


def _hydrostatic(grid: Grid, level: float, top: float) -> np.ndarray:
    """Continuous hydrostatic pressure of water below ``level`` and air above, 0 at ``top``."""
    z = grid.centres(2)
    p_air = RHO_A * G * (top - z)
    p_lev = RHO_A * G * (top - level)
    p = np.where(z > level, p_air, p_lev + RHO_W * G * (level - z))
    return np.broadcast_to(p, grid.shape).copy()


def test_archimedes_fully_and_half_submerged_from_hydrostatic_pressure():
    d = 0.1
    dx = d / 16
    grid = Grid((0.0, 0.0, 0.0), (32, 32, 48), (dx, dx, dx))
    vol = np.pi / 6 * d**3
    for level, expected in ((0.28, RHO_W * G * vol), (0.1, 0.5 * (RHO_W + RHO_A) * G * vol)):
        p = _hydrostatic(grid, level, 0.3)
        centre = np.array([[0.1, 0.1, 0.1]])
        solid = solid_fraction(grid, centre, np.array([0.5 * d]), np.array([0]), 1, n_sub=4)
        force, torque = integrate_fluid_force(solid, *fluid_force_density(grid, p), centre)
        assert abs(force[0, 2] / expected - 1.0) <= 1e-2
        assert abs(force[0, 0]) <= 1e-9 * expected and abs(force[0, 1]) <= 1e-9 * expected
        assert np.abs(torque).max() <= 1e-9 * expected * d


def test_torque_of_linear_pressure_on_offset_clump():
    """A pressure gradient along x on a clump: N = (r_c - r_G) x F with r_c the volume centroid."""
    dx = 0.005
    grid = Grid((0.0, 0.0, 0.0), (40, 40, 40), (dx, dx, dx))
    centres = np.array([[0.08, 0.1, 0.1], [0.12, 0.1, 0.13]])
    radii = np.array([0.03, 0.02])
    x, _, _ = grid.mesh_ccc()
    grad = 1000.0
    p = -grad * x  # f = +grad e_x
    solid = solid_fraction(grid, centres, radii, np.array([0, 0]), 1, n_sub=4)
    xg = np.array([[0.1, 0.1, 0.1]])
    force, torque = integrate_fluid_force(solid, *fluid_force_density(grid, p), xg)
    alpha = solid.alpha["fcc"]
    xf, yf, zf = grid.face_mesh(0)
    vol = alpha.sum() * grid.cell_volume
    centroid = np.array([(alpha * c).sum() / alpha.sum() for c in (xf, yf, zf)])
    np.testing.assert_allclose(force[0], [grad * vol, 0.0, 0.0], rtol=1e-9, atol=1e-9 * grad * vol)
    expected = np.cross(centroid - xg[0], [grad * vol, 0.0, 0.0])
    np.testing.assert_allclose(torque[0], expected, rtol=1e-9, atol=1e-9 * grad * vol * 0.01)
    assert torque[0, 1] > 0.0  # centroid above x_G, pushed along +x: e_z x e_x = +e_y


def test_viscous_operator_second_order_and_exact_for_shear():
    mu = 1.3e-3
    errs = []
    for n in (16, 32):
        h = 1.0 / n
        grid = Grid((0.0, 0.0, 0.0), (n, n, 4), (h, h, h), (True, True, True))
        _, yf, _ = grid.face_mesh(0)
        k = 2 * np.pi
        u = np.sin(k * yf)
        v = np.zeros(grid.face_shape(1))
        w = np.zeros(grid.face_shape(2))
        fx, fy, fz = viscous_force_density(grid, u, v, w, np.full(grid.shape, mu))
        exact = -mu * k * k * np.sin(k * yf)
        errs.append(np.abs(fx - exact).max() / (mu * k * k))
        assert np.abs(fy).max() <= 1e-12 and np.abs(fz).max() <= 1e-12
    order = np.log2(errs[0] / errs[1])
    assert abs(order - 2.0) <= 0.1, order
    # simple shear u = gamma z, constant mu: no force in the interior
    grid = Grid((0.0, 0.0, 0.0), (6, 6, 8), (0.1, 0.1, 0.1), (True, True, False))
    _, _, zf = grid.face_mesh(0)
    u = 2.0 * zf
    fx, _, _ = viscous_force_density(
        grid, u, np.zeros(grid.face_shape(1)), np.zeros(grid.face_shape(2)), np.full(grid.shape, mu)
    )
    assert np.abs(fx[:, :, 1:-1]).max() <= 1e-12


def test_blend_limits_and_mass_weighting():
    up = np.array([1.0, 1.0, 1.0, 1.0])
    us = np.array([0.0, 0.0, 0.0, 0.0])
    alpha = np.array([0.0, 1.0, 0.5, 0.5])
    rho_f = np.array([1000.0, 1000.0, 1000.0, 1.2])
    u = blend_solid_velocity(up, us, alpha, 2650.0, rho_f)
    assert u[0] == 1.0 and u[1] == 0.0
    assert abs(u[2] - 1000.0 / 3650.0) <= 1e-15
    assert abs(u[3] - 1.2 / 2651.2) <= 1e-15
