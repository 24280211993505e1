"""Archimedes: a grain held in still water receives rho_f g V; half out of the water, about half.

Reference: a body at rest in fluid at rest receives the weight of the displaced fluid
(shared reference list, "Archimedes").
"""

from __future__ import annotations

import numpy as np

from coupler.case import loads_case
from coupler.native.fluid import FluidModel
from coupler.native.simulation import CoupledModel, RigidBodies

D = 0.04
G = 9.81

CASE = """
name = "archimedes"
[domain]
upper = [0.08, 0.08, 0.12]
cell_size = {cell}
[fluids.water]
density = 1000.0
viscosity = 1.0e-6
[fluid]
{fluid}
[boundaries]
z_max = {{ type = "{top}" }}
[grains]
density = 2650.0
placement = "explicit"
[[grains.classes]]
name = "gravel"
diameter = 0.04
shape = "{shape}"
[[grains.bodies]]
class = "gravel"
position = [0.04, 0.04, {z}]
[time]
end = 0.01
"""


def _held_force(text: str, steps: int = 20) -> tuple[np.ndarray, float, float]:
    case = loads_case(text)
    fluid = FluidModel.from_case(case)
    bodies = RigidBodies.from_case(case, motion="fixed")
    model = CoupledModel(case, fluid, bodies)
    volume = float(model.solid.body_volume()[0])
    for _ in range(steps):
        model.step(2e-3)
    return model.fluid_force[0], volume, fluid.max_speed()


def test_fully_submerged_thesis_grain_receives_rho_g_v_within_one_percent():
    """A thesis clump (1 : 0.75 : 0.55) at 16 cells per D, deep under water in a closed box."""
    text = CASE.format(cell=0.0025, fluid="", top="no_slip", shape="thesis", z=0.06)
    force, _, speed = _held_force(text)
    from coupler.grains import template_for_class

    case = loads_case(text)
    exact_volume = template_for_class(case.grains.classes[0], 2650.0).grain.volume
    expected = 1000.0 * G * exact_volume
    assert abs(force[2] / expected - 1.0) <= 0.01, force[2] / expected
    assert np.hypot(force[0], force[1]) <= 1e-4 * expected
    assert speed <= 1e-3  # the projection after the reset leaves sub-mm/s currents around the grain


def test_half_out_of_the_water_receives_about_half():
    """Sphere centre on the free surface (8 cells per D): half the buoyancy plus the air's, within 5 %."""
    text = CASE.format(
        cell=0.005, fluid="free_surface = true\nwater_depth = 0.06", top="atmosphere", shape="sphere", z=0.06
    )
    force, _, speed = _held_force(text, steps=5)
    volume = np.pi / 6.0 * D**3
    expected = 0.5 * (1000.0 + 1.204) * G * volume
    assert abs(force[2] / expected - 1.0) <= 0.05, force[2] / expected
    assert speed <= 1e-2  # spurious currents at the water surface next to the held grain
