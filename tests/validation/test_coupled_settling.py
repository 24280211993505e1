"""Settling of a sphere: Stokes terminal velocity with the periodic-array correction of Hasimoto.

A sphere of diameter D settles in a triply periodic box of side L (a simple cubic array of
spheres at solid fraction c = pi D^3 / (6 L^3)). Hasimoto (1959, J. Fluid Mech. 5, 317) and
Sangani & Acrivos (1982, Int. J. Multiphase Flow 8, 343) give the drag on each sphere as
F = 3 pi mu D U / K(c) with

    K(c) = 1 - 1.7601 c^(1/3) + c - 1.5593 c^2 + 3.9799 c^(8/3) - 3.0734 c^(10/3),

where U is the superficial velocity of the fluid relative to the spheres (the mean over the
whole box) and F the whole force of the fluid on a sphere, the mean pressure gradient's part
included. A periodic box with gravity needs the weight of the suspension balanced: the fluid
carries a uniform body force (``fluid.driving_acceleration``) equal to g plus the spheres'
excess weight spread over the box, which the grains feel too; then F = (rho_s - rho_f) V g.
"""

from __future__ import annotations

import math

import pytest

from coupler.native.fluid import FluidModel
from coupler.native.scenes import hasimoto_factor, periodic_settling_case
from coupler.native.simulation import CoupledModel, RigidBodies

G = 9.81


def superficial_slip(model: CoupledModel) -> float:
    """Mean of (w_fluid - w_sphere) over the whole box, fluid cells only contributing (m/s)."""
    w = model.fluid.w_ccf[:, :, :-1]
    alpha = model.solid.alpha["ccf"][:, :, :-1]
    v = float(model.bodies.velocity[0, 2])
    return float(((1.0 - alpha) * (w - v)).mean())


@pytest.mark.slow
def test_stokes_terminal_velocity_with_hasimoto_correction_at_d_over_dx_12():
    d, nu, rho_s, rho_f = 0.01, 4e-3, 2650.0, 1000.0
    case, c = periodic_settling_case(d, 12, 2.0, nu, rho_s, rho_f, cfl=0.5)
    fluid = FluidModel.from_case(case)
    model = CoupledModel(case, fluid, RigidBodies.from_case(case, motion="free"))
    u_stokes = (rho_s - rho_f) * G * d**2 / (18.0 * rho_f * nu)
    # the force of Sangani & Acrivos includes the mean-gradient part: F = (rho_s - rho_f) V g exactly
    expected = u_stokes * hasimoto_factor(c)
    tau_fluid = (2.0 * d) ** 2 / (4.0 * math.pi**2 * nu)
    dt = fluid.stable_dt()
    history = []
    while model.time < 6.0 * tau_fluid:
        model.step(dt)
        history.append(superficial_slip(model))
    slip = history[-1]
    reynolds = slip * d / nu
    assert reynolds < 0.1
    # steady: the last tenth of the run changes the slip by less than 1 %
    assert abs(history[-1] - history[int(0.9 * len(history))]) <= 0.01 * slip
    assert abs(slip / expected - 1.0) <= 0.05, slip / expected
