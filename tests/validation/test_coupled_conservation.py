"""Closed box with grains settling through a free surface: water volume, grain mass, alpha bound."""

from __future__ import annotations

import numpy as np

from coupler.case import loads_case
from coupler.native.dem.model import DemModel
from coupler.native.fluid import FluidModel
from coupler.native.simulation import CoupledModel

CASE = """
name = "closed_box_settling"
[domain]
upper = [0.1, 0.1, 0.15]
cell_size = 0.00625
[fluid]
free_surface = true
water_depth = 0.09
[boundaries]
z_max = { type = "no_slip" }
[grains]
density = 2650.0
count = 3
seed = 3
placement = "random"
region = { lower = [0.0, 0.0, 0.07], upper = [0.1, 0.1, 0.145] }
[[grains.classes]]
name = "D30"
diameter = 0.03
[contact]
normal_stiffness = 1.0e4
restitution = 0.3
friction = 0.5
[time]
end = 1.0
cfl = 0.4
"""


def test_closed_box_conserves_water_and_grain_mass_and_bounds_alpha():
    case = loads_case(CASE)
    fluid = FluidModel.from_case(case)
    dem = DemModel.from_case(case)
    model = CoupledModel(case, fluid, dem)
    water0 = fluid.water_volume()
    mass0 = np.array(dem.mass, copy=True)
    exact_volume = mass0 / 2650.0
    z0 = np.array(dem.position[:, 2], copy=True)
    for _ in range(40):
        model.step(min(fluid.stable_dt(), 2e-3))
        for alpha in model.solid.alpha.values():
            assert alpha.max() <= 1.0 + 1e-12
        seen = model.solid.body_volume()
        # each grain keeps its volume on the grid (sampling error at 4.8 cells per D: 3 %)
        assert np.all(np.abs(seen / exact_volume - 1.0) <= 0.03), seen / exact_volume
    assert abs(fluid.water_volume() / water0 - 1.0) <= 1e-8
    assert np.array_equal(np.asarray(dem.mass), mass0)
    assert np.all(np.asarray(dem.position[:, 2]) < z0)  # every grain went down
    assert np.all(np.isfinite(model.fluid_force))
