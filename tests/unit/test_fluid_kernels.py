"""numba fluid kernels against their numpy references; ghost layers; VOF conservation and bounds."""

from __future__ import annotations

import numpy as np
import pytest

from coupler.native import fluid_kernels as fk
from coupler.native.fluid_boundaries import FluidBoundaries, pad_cells, pad_faces
from coupler.native.grid import Grid, divergence_ccc
from tests.unit import fluid_kernel_references as ref

SHAPE = (6, 5, 4)


def _padded(rng: np.random.Generator, shape: tuple[int, int, int]) -> np.ndarray:
    return rng.standard_normal(tuple(s + 4 for s in shape))


@pytest.mark.parametrize("mass_form", [0, 1])
@pytest.mark.parametrize("limiter", [fk.LIMITER_CENTRAL, fk.LIMITER_VAN_LEER, fk.LIMITER_SUPERBEE])
def test_momentum_tendency_matches_numpy_reference(limiter: int, mass_form: int) -> None:
    rng = np.random.default_rng(1)
    nx, ny, nz = SHAPE
    up = _padded(rng, (nx + 1, ny, nz))
    vp = _padded(rng, (nx, ny + 1, nz))
    wp = _padded(rng, (nx, ny, nz + 1))
    if mass_form:
        fluxes = tuple(1000.0 * _padded(rng, s) for s in ((nx + 1, ny, nz), (nx, ny + 1, nz), (nx, ny, nz + 1)))
    else:
        fluxes = (up, vp, wp)
    pp = _padded(rng, SHAPE)
    rhop = 1.0 + rng.random(tuple(s + 4 for s in SHAPE)) * 1000.0
    rho_adv = 1.0 + rng.random(tuple(s + 4 for s in SHAPE)) * 1000.0
    mup = 1e-3 * (1.0 + rng.random(tuple(s + 4 for s in SHAPE)))
    nutp = 1e-4 * rng.random(tuple(s + 4 for s in SHAPE))
    out = np.empty((nx + 1, ny, nz))
    args = (up, vp, wp, *fluxes, pp, rhop, rho_adv, mup, nutp, 0.01, 0.02, 0.015, -9.81, limiter, mass_form)
    fk.momentum_tendency_x(*args, out)
    slow = ref.momentum_tendency_x_reference(*args)
    assert np.max(np.abs(out - slow)) <= 1e-12 * np.max(np.abs(slow))


def test_momentum_tendency_on_permuted_views_matches_reference() -> None:
    """The y- and z-components are computed on transposed (non-contiguous) views."""
    rng = np.random.default_rng(2)
    nx, ny, nz = SHAPE
    up = _padded(rng, (nx + 1, ny, nz))
    vp = _padded(rng, (nx, ny + 1, nz))
    wp = _padded(rng, (nx, ny, nz + 1))
    fluxes = [_padded(rng, s) for s in ((nx + 1, ny, nz), (nx, ny + 1, nz), (nx, ny, nz + 1))]
    cells = [rng.random(tuple(s + 4 for s in SHAPE)) + 1.0 for _ in range(5)]
    t = (2, 0, 1)
    out = np.empty((nx, ny, nz + 1))
    order = (fluxes[2], fluxes[0], fluxes[1])
    fk.momentum_tendency_x(
        wp.transpose(t), up.transpose(t), vp.transpose(t), *(f.transpose(t) for f in order),
        *(c.transpose(t) for c in cells), 0.015, 0.01, 0.02, -9.81, fk.LIMITER_VAN_LEER, 1, out.transpose(t),
    )
    slow = ref.momentum_tendency_x_reference(
        np.ascontiguousarray(wp.transpose(t)), np.ascontiguousarray(up.transpose(t)),
        np.ascontiguousarray(vp.transpose(t)), *(np.ascontiguousarray(f.transpose(t)) for f in order),
        *(np.ascontiguousarray(c.transpose(t)) for c in cells), 0.015, 0.01, 0.02, -9.81, fk.LIMITER_VAN_LEER, 1,
    )
    assert np.max(np.abs(out.transpose(t) - slow)) <= 1e-12 * np.max(np.abs(slow))


def test_smagorinsky_matches_numpy_reference_and_vanishes_for_rigid_rotation() -> None:
    rng = np.random.default_rng(3)
    nx, ny, nz = SHAPE
    up = _padded(rng, (nx + 1, ny, nz))
    vp = _padded(rng, (nx, ny + 1, nz))
    wp = _padded(rng, (nx, ny, nz + 1))
    out = np.empty(SHAPE)
    fk.smagorinsky_viscosity(up, vp, wp, 0.01, 0.02, 0.015, 2.5e-5, out)
    slow = ref.smagorinsky_viscosity_reference(up, vp, wp, 0.01, 0.02, 0.015, 2.5e-5)
    assert np.max(np.abs(out - slow)) <= 1e-12 * np.max(slow)
    # rigid rotation about z: u = -Omega y, v = Omega x has zero strain rate
    h = 0.01
    x_f = (np.arange(nx + 5) - 2) * h
    y_c = (np.arange(ny + 4) - 2 + 0.5) * h
    x_c = (np.arange(nx + 4) - 2 + 0.5) * h
    y_f = (np.arange(ny + 5) - 2) * h
    up = np.broadcast_to(-2.0 * y_c[None, :, None], (nx + 5, ny + 4, nz + 4)).copy()
    vp = np.broadcast_to(2.0 * x_c[:, None, None], (nx + 4, ny + 5, nz + 4)).copy()
    del x_f, y_f
    wp = np.zeros((nx + 4, ny + 4, nz + 5))
    fk.smagorinsky_viscosity(up, vp, wp, h, h, h, 1.0, out)
    assert np.max(np.abs(out)) < 1e-10


def _rotating_velocity(grid: Grid, omega: float):
    """Discretely divergence-free vortex in x-z from a stream function at the cell edges."""
    nx, ny, nz = grid.shape
    dx, _, dz = grid.spacing
    xf, zf = grid.faces(0), grid.faces(2)
    lx, lz = xf[-1] - xf[0], zf[-1] - zf[0]
    # psi = 0 on the walls, so the wall-normal velocity vanishes there
    psi = omega * lx * lz / np.pi**2 * np.sin(np.pi * xf[:, None] / lx) * np.sin(np.pi * zf[None, :] / lz)
    u = np.zeros((nx + 1, ny, nz))
    w = np.zeros((nx, ny, nz + 1))
    u[:, :, :] = ((psi[:, 1:] - psi[:, :-1]) / dz)[:, None, :]
    w[:, :, :] = (-(psi[1:, :] - psi[:-1, :]) / dx)[:, None, :]
    return u, np.zeros((nx, ny + 1, nz)), w


def _upwind_divergence(grid: Grid, alpha: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """div(alpha u) with first-order upwind face values (x-z plane, closed box)."""
    a = alpha[:, 0, :]
    fx = np.zeros((a.shape[0] + 1, a.shape[1]))
    fz = np.zeros((a.shape[0], a.shape[1] + 1))
    ux, wz = u[:, 0, :], w[:, 0, :]
    fx[1:-1] = np.where(ux[1:-1] >= 0, ux[1:-1] * a[:-1], ux[1:-1] * a[1:])
    fz[:, 1:-1] = np.where(wz[:, 1:-1] >= 0, wz[:, 1:-1] * a[:, :-1], wz[:, 1:-1] * a[:, 1:])
    div = np.diff(fx, axis=0) / grid.spacing[0] + np.diff(fz, axis=1) / grid.spacing[2]
    return div[:, None, :]


def test_vof_matches_reference_conserves_volume_and_stays_bounded() -> None:
    grid = Grid((0.0, 0.0, 0.0), (24, 1, 24), (0.01, 0.01, 0.01), (False, True, False))
    bounds = FluidBoundaries.uniform("free_slip", y_min="periodic", y_max="periodic")
    u, v, w = _rotating_velocity(grid, 2.0)
    assert np.max(np.abs(divergence_ccc(grid, u, v, w))) < 1e-12
    x, _, z = grid.mesh_ccc()
    alpha = ((np.abs(x - 0.09) < 0.04) & (np.abs(z - 0.12) < 0.06)).astype(float)
    volume = alpha.sum()
    periodic = np.array(grid.periodic, dtype=np.int64)
    dt = 0.4 * 0.01 / np.max(np.abs(u))
    out = np.empty(grid.shape)
    upwind = alpha.copy()
    for step in range(60):
        upwind = upwind - dt * _upwind_divergence(grid, upwind, u, w)
        ap = pad_cells(alpha, grid, bounds)
        fluxes = tuple(np.empty_like(c) for c in (u, v, w))
        fk.vof_fct_update(ap, u, v, w, dt, 0.01, 0.01, 0.01, fk.LIMITER_SUPERBEE, periodic, out, *fluxes)
        if step == 0:
            slow, slow_fluxes = ref.vof_fct_update_reference(
                ap, u, v, w, dt, 0.01, 0.01, 0.01, fk.LIMITER_SUPERBEE, periodic
            )
            assert np.max(np.abs(out - slow)) <= 1e-14
            for f, f_slow in zip(fluxes, slow_fluxes, strict=True):
                assert np.max(np.abs(f - f_slow)) <= 1e-14
        # the returned fluxes are the ones of the update (div u = 0 here)
        assert np.max(np.abs(out - (alpha - dt * divergence_ccc(grid, *fluxes)))) <= 1e-13
        alpha = out.copy()
    assert abs(alpha.sum() - volume) <= 1e-12 * volume
    assert alpha.min() >= -1e-12
    assert alpha.max() <= 1.0 + 1e-12
    # the limited high-order flux keeps the interface far sharper than first-order upwind
    def smeared(a):
        return np.count_nonzero((a > 0.01) & (a < 0.99))

    assert smeared(alpha) < 0.6 * smeared(upwind)


def test_ghost_layers_follow_the_boundary_types() -> None:
    grid = Grid((0.0, 0.0, 0.0), (4, 3, 5), (0.1, 0.1, 0.1), (True, False, False))
    bounds = FluidBoundaries.uniform(
        "no_slip", x_min="periodic", x_max="periodic", y_min="free_slip", z_max="atmosphere"
    )
    rng = np.random.default_rng(8)
    u = rng.standard_normal((5, 3, 5))
    u[-1] = u[0]
    up = pad_faces(u, 0, grid, bounds)
    assert np.array_equal(up[1, 2:-2, 2:-2], u[3])  # periodic: face -1 = face n-1
    assert np.array_equal(up[2:-2, 1, 2:-2], u[:, 0])  # free slip y_min: mirror
    assert np.array_equal(up[2:-2, -2, 2:-2], -u[:, -1])  # no slip y_max: antisymmetric
    assert np.array_equal(up[2:-2, 2:-2, -2], u[:, :, -1])  # atmosphere: zero gradient
    w = rng.standard_normal((4, 3, 6))
    w[:, :, 0] = 0.0
    wp = pad_faces(w, 2, grid, bounds)
    assert np.array_equal(wp[2:-2, 2:-2, 1], -w[:, :, 1])  # wall: normal velocity odd
    p = rng.standard_normal((4, 3, 5))
    pp = pad_cells(p, grid, bounds, dirichlet_negate=True)
    assert np.array_equal(pp[2:-2, 2:-2, -2], -p[:, :, -1])  # P = 0 on the open top
    assert np.array_equal(pp[2:-2, 2:-2, 1], p[:, :, 0])  # Neumann at the bottom
