"""FluidModel: state round trip, time-step limits, solid reset, projection, input refusals."""

from __future__ import annotations

import numpy as np
import pytest

from coupler.errors import CaseError
from coupler.native.fluid import FluidModel, Phase
from coupler.native.fluid_boundaries import FluidBoundaries
from coupler.native.free_surface import initial_water_fraction
from coupler.native.grid import Grid


def _pool() -> FluidModel:
    grid = Grid((0.0, 0.0, 0.0), (8, 4, 10), (0.01, 0.01, 0.01))
    bounds = FluidBoundaries.uniform("no_slip", z_max="atmosphere")
    alpha = initial_water_fraction(grid, None, ((0.0, 0.0, 0.0), (0.04, 0.04, 0.08)))
    return FluidModel(grid, bounds, alpha_ccc=alpha)


def test_state_round_trip_reproduces_the_next_step_bit_for_bit() -> None:
    model = _pool()
    model.step(1e-3)
    state = model.get_state()
    model.step(1e-3)
    first = (model.u_fcc.copy(), model.p_ccc.copy(), model.alpha_ccc.copy())
    model.set_state(state)
    model.step(1e-3)
    assert np.array_equal(model.u_fcc, first[0])
    assert np.array_equal(model.p_ccc, first[1])
    assert np.array_equal(model.alpha_ccc, first[2])


def test_projection_leaves_a_divergence_free_velocity() -> None:
    model = _pool()
    for _ in range(5):
        model.step(model.stable_dt())
    div = model.divergence_ccc()
    scale = model.max_speed() / 0.01
    assert np.max(np.abs(div)) <= 1e-6 * scale
    # Heun: the inner stage's solve to inner_pressure_tolerance, the final one to pressure_tolerance
    inner, final = model.pressure_reports
    assert final.residual <= 1e-8
    assert inner.residual <= model.inner_pressure_tolerance == 1e-5


def test_stable_dt_follows_the_advective_and_viscous_limits() -> None:
    grid = Grid((0.0, 0.0, 0.0), (8, 8, 8), (0.01, 0.02, 0.04), (True, True, True))
    model = FluidModel(grid, FluidBoundaries.uniform("periodic"), water=Phase(1000.0, 1e-6),
                       gravity=(0.0, 0.0, 0.0), cfl=0.5)
    model.u_fcc[...] = 2.0
    model.w_ccf[...] = 1.0
    assert model.stable_dt() == pytest.approx(0.5 / (2.0 / 0.01 + 1.0 / 0.04), rel=1e-12)
    slow = FluidModel(grid, FluidBoundaries.uniform("periodic"), water=Phase(1000.0, 1.0),
                      gravity=(0.0, 0.0, 0.0), cfl=0.5)
    viscous = 1.0 / (2.0 * 1.0 * (1 / 0.01**2 + 1 / 0.02**2 + 1 / 0.04**2))
    assert slow.stable_dt() == pytest.approx(0.5 * viscous, rel=1e-12)


def test_fixed_solid_brings_the_fluid_inside_it_to_rest() -> None:
    model = _pool()
    solid = np.zeros(model.grid.shape)
    solid[:, :, :3] = 1.0
    model.set_solid(solid, 2650.0, at_rest=True)
    for _ in range(3):
        model.step(model.stable_dt())
    assert np.max(np.abs(model.w_ccf[:, :, 1:3])) == 0.0
    assert np.max(np.abs(model.u_fcc[:, :, :3])) == 0.0
    assert model.rho_ccc[0, 0, 0] == pytest.approx(2650.0, rel=1e-12)


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"advection": "quick"}, "fluid.advection: 'quick' is not one of central, tvd"),
        ({"pressure_solver": "cg"}, "fluid.pressure_solver: 'cg' is not one of auto, sor, multigrid, fft"),
        ({"pressure_solver": "fft"}, "'fft' needs a uniform density"),
    ],
)
def test_unknown_or_invalid_choices_are_refused(kwargs: dict, message: str) -> None:
    grid = Grid((0.0, 0.0, 0.0), (4, 4, 4), (0.01, 0.01, 0.01))
    alpha = np.ones(grid.shape) * 0.5
    with pytest.raises(CaseError, match=message):
        FluidModel(grid, FluidBoundaries.uniform("no_slip", z_max="atmosphere"), alpha_ccc=alpha, **kwargs)


def _advected_momentum_change(mass_form: bool) -> tuple[float, float]:
    """Momentum change of one advective prediction of a water blob moving through air in a periodic box.

    Returns (|change of sum(rho_f u)|, sum |rho_f u|) over the x-faces (kg/m2/s): no gravity, no viscosity
    and a discretely divergence-free velocity, so only advection acts.
    """
    n, h = 24, 0.01
    grid = Grid((0.0, 0.0, 0.0), (n, 1, n), (h, h, h), (True, True, True))
    x, _, z = grid.mesh_ccc()
    alpha = ((np.abs(x - 0.1) < 0.05) & (np.abs(z - 0.12) < 0.04)).astype(float)
    model = FluidModel(
        grid, FluidBoundaries.uniform("periodic"), water=Phase(998.2, 0.0), air=Phase(1.204, 0.0),
        gravity=(0.0, 0.0, 0.0), alpha_ccc=alpha, advection="tvd",
    )
    # u = 1 + d psi/dz, w = -d psi/dx from a nodal stream function: discrete divergence exactly zero
    xn = np.arange(n + 1) * h
    psi = 0.004 * np.sin(2 * np.pi * xn[:, None] / (n * h)) * np.sin(2 * np.pi * xn[None, :] / (n * h))
    model.u_fcc[:, 0, :] = 1.0 + (psi[:, 1:] - psi[:, :-1]) / h
    model.w_ccf[:, 0, :] = -(psi[1:, :] - psi[:-1, :]) / h
    assert np.max(np.abs(model.divergence_ccc())) < 1e-11
    before = model._face_average(model.rho_fluid_ccc, 0) * model.u_fcc
    dt = 0.4 * h / model.max_speed()
    alpha_new, water_flux = model.vof.advance(model.alpha_ccc, model.u_fcc, model.v_cfc, model.w_ccf, dt)
    model.alpha_ccc = alpha_new
    model._update_properties()
    if mass_form:
        model._set_mass_fluxes((model.u_fcc, model.v_cfc, model.w_ccf), water_flux)
    fu, _, _ = model.tendency(model.u_fcc, model.v_cfc, model.w_ccf)
    after = model._face_average(model.rho_fluid_ccc, 0) * (model.u_fcc + dt * fu)
    return abs(float(np.sum(after[:-1]) - np.sum(before[:-1]))), float(np.sum(np.abs(before[:-1])))


def test_mass_consistent_advection_conserves_momentum_across_the_air_water_jump() -> None:
    """Momentum carried with the VOF mass fluxes is conserved to round-off; the velocity form is not."""
    change, total = _advected_momentum_change(mass_form=True)
    assert change <= 1e-12 * total, change / total
    change_velocity_form, _ = _advected_momentum_change(mass_form=False)
    assert change_velocity_form >= 3e-5 * total, change_velocity_form / total


def test_initial_velocity_above_starts_the_water_below_at_rest_without_divergence() -> None:
    """``fluid.initial_velocity_above``: moving above the elevation, at rest below, divergence free."""
    grid = Grid((0.0, 0.0, 0.0), (8, 4, 10), (0.01, 0.01, 0.01), (True, False, False))
    bounds = FluidBoundaries.uniform("no_slip", x_min="periodic", x_max="periodic", z_max="atmosphere")
    alpha = initial_water_fraction(grid, 0.08, None)
    model = FluidModel(grid, bounds, alpha_ccc=alpha)
    model.set_uniform_velocity((1.5, 0.0, 0.0), above=0.03)
    z = grid.centres(2)
    inner = model.u_fcc[:, 1:-1, :]
    assert np.all(inner[:, :, z < 0.03] == 0.0)
    assert np.allclose(inner[:, :, (z > 0.03) & (z < 0.07)], 1.5, rtol=1e-12, atol=0.0)
    assert np.max(np.abs(model.divergence_ccc())) <= 1e-12 * 1.5 / 0.01  # round-off of the periodic sum
