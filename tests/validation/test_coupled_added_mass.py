"""Added mass: a sphere held in a uniformly accelerated liquid, the exchange force against theory.

The liquid of a periodic box starts from rest and is accelerated by a uniform body force ``a``
(``fluid.driving_acceleration``, the stand-in for a mean pressure gradient); the sphere is held.
Here the exchange force carries the whole answer: there is no gravity, so no buoyancy term is
added, and the force is the momentum the reset takes out of the fluid (``force_model =
"exchange"``, coupler.coupling.step).

Reference: for a sphere held in an unbounded liquid whose velocity far away is ``U(t) = a t``,
the unsteady Stokes equations give exactly (Basset 1888; Maxey & Riley 1983, Phys. Fluids 26,
883, the sphere at rest)

    F / (rho_f V a) = (1 + C_m) + 9 sqrt(nu t / pi) / R + (9/2) nu t / R^2,   C_m = 1/2,

the pressure gradient that accelerates the liquid (Froude-Krylov, ``rho_f V a``), the added mass
``C_m rho_f V a``, Basset's history force and the quasi-steady Stokes drag ``6 pi mu R a t``.
The added-mass and pressure parts are half of the force at ``nu t / R^2 = 0.05``.

Confinement. In the periodic box of solid fraction ``phi`` the potential flow is that past a
simple cubic array of spheres: the macroscopic velocity still accelerates at ``a`` (the pressure
is periodic), and ``C_m`` becomes ``I / V`` with ``I`` the surface integral of the disturbance
potential, ``C_m = (1 - phi - K) / phi`` for the array's effective conductivity ``K`` of
insulating spheres, ``K = 1 - 3 phi / (2 + phi) + O(phi^(10/3))`` (Rayleigh 1892, Phil. Mag. 34,
481, the dipole sum of the cubic lattice), so ``C_m = (1 - phi) / (2 + phi)``, to 1e-7 at the
``phi = 0.0082`` of the 4 D box here (0.4939 against 1/2). The viscous parts feel the images only as
the uniform flow their dipoles induce, an O(phi) change: measured at D/dx = 8 in boxes of 3, 4
and 6 D it is linear in ``phi``, ``-4.3 phi`` (units of ``rho_f V a``) at ``nu t / R^2 = 0.1``,
of which ``-0.75 phi`` is Rayleigh's; at the 4 D box here the remaining ``-0.03`` is -0.8 % of
the force, inside the tolerance and of the sign that lowers the force.

Tolerance: 3 % at D/dx = 12, the bound issue 14 sets for the Stokes drag of the same forced set
(the viscous parts share its discretisation error), and the error must fall from D/dx = 8 to 12.
Time-step error: the force is read at the end of each step, the step ``nu dt / R^2 <= 0.0023``
at D/dx = 12 moves the reference by < 0.3 %. Re = a t D / nu < 1e-5: Stokes flow.

Measured with the interface-reconstruction forcing (issue 14 item 3): +5.7 / +3.9 % at D/dx = 8,
+1.8 / +0.7 % at D/dx = 12 (``nu t / R^2`` = 0.05 / 0.1). With the covered forced set (every
location with a sub-sample inside) the error stays at +4 to +5 % from D/dx = 8 to 16 (+4.6 / +4.5 % at 16): the forced
shell reaches beyond the sphere, the test is marked as an expected failure there.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupler.case import loads_case
from coupler.native.fluid import FluidModel
from coupler.native.simulation import CoupledModel, RigidBodies

D = 0.01  # m
R = 0.5 * D
BOX = 4.0  # box side / D
NU = 1.0e-6  # m2/s
ACCELERATION = 1.0e-6  # m/s2: the liquid stays at Re < 1e-5
RHO = 1000.0  # kg/m3
TIMES = (0.05, 0.1)  # nu t / R^2
TOLERANCE = 0.03

CASE = """
name = "added_mass"
[domain]
upper = [{side}, {side}, {side}]
cell_size = {cell}
gravity = [0.0, 0.0, 0.0]
[fluids.water]
density = {rho}
viscosity = {nu}
[fluid]
advection = "central"
driving_acceleration = [{a}, 0.0, 0.0]
[boundaries]
x_min = {{ type = "periodic" }}
x_max = {{ type = "periodic" }}
y_min = {{ type = "periodic" }}
y_max = {{ type = "periodic" }}
z_min = {{ type = "periodic" }}
z_max = {{ type = "periodic" }}
[grains]
density = 2650.0
placement = "explicit"
[[grains.classes]]
name = "sphere"
diameter = {d}
shape = "sphere"
[[grains.bodies]]
class = "sphere"
position = [{centre}, {centre}, {centre}]
[time]
end = 1.0
cfl = 0.5
"""


def unsteady_stokes_force(tau: float, phi: float) -> float:
    """``F / (rho_f V a)`` on a held sphere at ``tau = nu t / R^2`` (module docstring)."""
    added_mass = (1.0 - phi) / (2.0 + phi)
    return 1.0 + added_mass + 9.0 * math.sqrt(tau / math.pi) + 4.5 * tau


def _force_history(cells_per_d: int) -> tuple[np.ndarray, np.ndarray, str]:
    side = BOX * D
    text = CASE.format(side=side, cell=D / cells_per_d, rho=RHO, nu=NU, a=ACCELERATION, d=D, centre=side / 2)
    case = loads_case(text)
    fluid = FluidModel.from_case(case)
    bodies = RigidBodies.from_case(case, motion="fixed")
    model = CoupledModel(case, fluid, bodies)
    forcing = str(getattr(model.map, "forcing", "covered"))
    dt = fluid.stable_dt()
    scale = RHO * math.pi / 6.0 * D**3 * ACCELERATION
    taus, forces = [], []
    while model.time < max(TIMES) * R * R / NU:
        model.step(dt)
        taus.append(model.time * NU / R**2)
        forces.append(model.fluid_force[0] / scale)
    forces_arr = np.array(forces)
    # the sphere sits on a symmetry point of the grid: no force across the acceleration
    assert np.max(np.abs(forces_arr[:, 1:])) <= 1e-6 * np.max(np.abs(forces_arr[:, 0]))
    return np.array(taus), forces_arr[:, 0], forcing


def _errors(cells_per_d: int) -> tuple[list[float], str]:
    taus, forces, forcing = _force_history(cells_per_d)
    phi = math.pi / 6.0 / BOX**3
    out = []
    for tau in TIMES:
        k = int(np.searchsorted(taus, tau))
        out.append(float(forces[k] / unsteady_stokes_force(float(taus[k]), phi) - 1.0))
    return out, forcing


def test_held_sphere_in_accelerated_liquid_feels_added_mass_and_history_force(request):
    """Exchange force within 3 % of the unsteady Stokes force at D/dx = 12, the error falling from 8."""
    coarse, forcing = _errors(8)
    if forcing == "covered":
        request.applymarker(pytest.mark.xfail(
            strict=True, reason="the covered forced set reaches beyond the sphere: +4 to +5 % at D/dx 8-16 "
                                "(issue 14 item 3)"))
    fine, _ = _errors(12)
    print(f"added mass: F / F_ref - 1 at nu t / R^2 = {TIMES}: D/dx 8 {coarse}, D/dx 12 {fine}")
    assert all(abs(e) <= TOLERANCE for e in fine), fine
    assert all(abs(f) < abs(c) for f, c in zip(fine, coarse, strict=True)), (coarse, fine)


def test_exchange_force_is_the_momentum_the_liquid_lost():
    """Each step, the exchange force = ``rho_f a L^3 - dP/dt`` of the liquid, to round-off.

    In the periodic box the body force puts ``rho_f a L^3`` into the liquid, advection, viscosity
    and the projection move momentum without creating any, and the reset of the held sphere is the
    only sink; the exchange force must be that sink whatever the forced set (D/dx = 8, 10 steps).
    A coupling force of the wrong sign, or momentum counted twice, fails it by O(1).
    """
    side = BOX * D
    text = CASE.format(side=side, cell=D / 8, rho=RHO, nu=NU, a=ACCELERATION, d=D, centre=side / 2)
    case = loads_case(text)
    fluid = FluidModel.from_case(case)
    model = CoupledModel(case, fluid, RigidBodies.from_case(case, motion="fixed"))
    dt = fluid.stable_dt()
    cell = fluid.grid.cell_volume

    def momentum() -> float:
        return RHO * float(np.sum(fluid.u_fcc[:-1])) * cell  # the last x face is the first one again

    for _ in range(10):
        before = momentum()
        model.step(dt)
        budget = RHO * ACCELERATION * side**3 - (momentum() - before) / dt
        assert abs(model.fluid_force[0][0] / budget - 1.0) <= 1e-9, (model.fluid_force[0], budget)
