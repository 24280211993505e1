"""Fluid kernels against answers that do not share their formulas: exact values of the discrete
operators on linear and quadratic fields, where second-order differences carry no truncation error.

* Smagorinsky (Eq. (A.3.30)): on a linear velocity ``u = A x`` the strain rate is the constant
  ``S = (A + A^T) / 2``, so ``nu_t = (C_s Delta)^2 sqrt(2 S_ij S_ij)`` with the filter width
  ``Delta = (dx dy dz)^(1/3)`` (``sqrt(dx dz)`` for a one-cell slab), whatever the stencil.
* momentum (Eq. (A.3.30)): a linear pressure ``P = G x`` over cells of scattered density gives the
  face acceleration ``-G / rho_face`` with ``rho_face = (rho_{i-1} + rho_i) / 2`` (A.4.3); a
  quadratic shear ``u = c z^2`` gives the viscous acceleration ``2 c mu / rho_face``; a linear
  stretch ``u = c x`` gives the advection ``d(u^2)/dx = 2 c^2 x``.
"""

from __future__ import annotations

import numpy as np
import pytest

from coupler.native import fluid_kernels as fk
from coupler.native.grid import Grid
from coupler.native.turbulence import Smagorinsky

SPACING = (0.01, 0.02, 0.015)
SHAPE = (5, 4, 6)


def _positions(shape: tuple[int, int, int], axis_faces: int | None) -> tuple[np.ndarray, ...]:
    """Coordinates (m) of padded (2 ghosts) face or cell locations: x_f = (I - 2) h, x_c = (I - 1.5) h."""
    coords = []
    for axis in range(3):
        if axis == axis_faces:
            coords.append((np.arange(shape[axis] + 5) - 2.0) * SPACING[axis])
        else:
            coords.append((np.arange(shape[axis] + 4) - 1.5) * SPACING[axis])
    return np.meshgrid(*coords, indexing="ij")


def _linear_velocity(gradient: np.ndarray, shape: tuple[int, int, int]) -> tuple[np.ndarray, ...]:
    out = []
    for comp in range(3):
        x = _positions(shape, comp)
        out.append(sum(gradient[comp, j] * x[j] for j in range(3)))
    return tuple(out)


@pytest.mark.parametrize("constant", [0.1, 0.17])
def test_smagorinsky_viscosity_of_a_linear_field_is_the_analytic_one(constant: float) -> None:
    rng = np.random.default_rng(4)
    gradient = rng.standard_normal((3, 3))
    gradient -= np.trace(gradient) / 3.0 * np.eye(3)  # solenoidal
    grid = Grid((0.0, 0.0, 0.0), SHAPE, SPACING)
    up, vp, wp = _linear_velocity(gradient, SHAPE)
    nu_t = Smagorinsky(constant).viscosity(grid, up, vp, wp)
    strain = 0.5 * (gradient + gradient.T)
    delta = (SPACING[0] * SPACING[1] * SPACING[2]) ** (1.0 / 3.0)
    expected = (constant * delta) ** 2 * np.sqrt(2.0 * np.sum(strain * strain))
    # exact up to round-off on a linear field
    assert np.max(np.abs(nu_t - expected)) <= 1e-12 * expected


def test_smagorinsky_filter_width_of_a_slab_is_the_area_root() -> None:
    shape = (5, 1, 6)
    gradient = np.array([[0.3, 0.0, 2.0], [0.0, 0.0, 0.0], [-0.5, 0.0, -0.3]])
    grid = Grid((0.0, 0.0, 0.0), shape, SPACING, (False, True, False))
    up, vp, wp = _linear_velocity(gradient, shape)
    nu_t = Smagorinsky(0.1).viscosity(grid, up, vp, wp)
    strain = 0.5 * (gradient + gradient.T)
    expected = (0.1 * np.sqrt(SPACING[0] * SPACING[2])) ** 2 * np.sqrt(2.0 * np.sum(strain * strain))
    assert np.max(np.abs(nu_t - expected)) <= 1e-12 * expected


def _tendency(up, vp, wp, pp, rhop, mup, limiter=fk.LIMITER_CENTRAL, body=0.0, nutp=None):
    out = np.empty((SHAPE[0] + 1, SHAPE[1], SHAPE[2]))
    nutp = np.zeros_like(mup) if nutp is None else nutp
    fk.momentum_tendency_x(up, vp, wp, up, vp, wp, pp, rhop, rhop, mup, nutp, *SPACING, body, limiter, 0, out)
    return out


def _cells(value: float | np.ndarray) -> np.ndarray:
    return np.broadcast_to(value, tuple(s + 4 for s in SHAPE)).astype(float).copy()


def _zero_faces(axis: int) -> np.ndarray:
    shape = [s + 4 for s in SHAPE]
    shape[axis] += 1
    return np.zeros(shape)


def test_pressure_acceleration_uses_the_arithmetic_face_density() -> None:
    rng = np.random.default_rng(6)
    rho = rng.choice(np.array([998.2, 1.204, 2650.0]), size=tuple(s + 4 for s in SHAPE))
    slope = 9790.0  # Pa/m
    x_c = _positions(SHAPE, None)[0]
    out = _tendency(_zero_faces(0), _zero_faces(1), _zero_faces(2), slope * x_c, rho, _cells(0.0), body=-1.5)
    rho_face = 0.5 * (rho[1:-2, 2:-2, 2:-2] + rho[2:-1, 2:-2, 2:-2])  # cells i-1 and i of x-face i
    expected = -1.5 - slope / rho_face
    assert np.max(np.abs(out - expected)) <= 1e-12 * np.max(np.abs(expected))


def test_viscous_acceleration_of_a_quadratic_shear() -> None:
    rng = np.random.default_rng(7)
    rho = rng.choice(np.array([998.2, 1.204]), size=tuple(s + 4 for s in SHAPE))
    mu, c = 1.3e-3, 40.0  # Pa s, 1/(m s)
    z = _positions(SHAPE, 0)[2]
    out = _tendency(c * z * z, _zero_faces(1), _zero_faces(2), _cells(0.0), rho, _cells(mu))
    rho_face = 0.5 * (rho[1:-2, 2:-2, 2:-2] + rho[2:-1, 2:-2, 2:-2])
    expected = 2.0 * c * mu / rho_face
    assert np.max(np.abs(out - expected)) <= 1e-10 * np.max(np.abs(expected))


@pytest.mark.parametrize("limiter", [fk.LIMITER_CENTRAL, fk.LIMITER_VAN_LEER, fk.LIMITER_SUPERBEE])
def test_advection_of_a_linear_stretch(limiter: int) -> None:
    c = 3.0  # 1/s
    x = _positions(SHAPE, 0)[0] + 0.2  # keep u > 0: one upwind direction
    out = _tendency(c * x, _zero_faces(1), _zero_faces(2), _cells(0.0), _cells(1000.0), _cells(0.0), limiter)
    expected = -2.0 * c * c * x[2:-2, 2:-2, 2:-2]
    assert np.max(np.abs(out - expected)) <= 1e-12 * np.max(np.abs(expected))


def test_subgrid_acceleration_of_a_quadratic_shear_is_kinematic() -> None:
    """``u = c z^2`` with a uniform ``nu_t`` and no molecular viscosity across scattered densities:
    the sub-grid acceleration is ``2 c nu_t`` on every face, air or water (``div(2 nu_t S)``),
    whatever the density of the neighbouring cells."""
    rng = np.random.default_rng(9)
    rho = rng.choice(np.array([998.2, 1.204]), size=tuple(s + 4 for s in SHAPE))
    nu_t, c = 2.0e-4, 40.0  # m2/s, 1/(m s)
    z = _positions(SHAPE, 0)[2]
    out = _tendency(c * z * z, _zero_faces(1), _zero_faces(2), _cells(0.0), rho, _cells(0.0), nutp=_cells(nu_t))
    assert np.max(np.abs(out - 2.0 * c * nu_t)) <= 1e-10 * 2.0 * c * nu_t
