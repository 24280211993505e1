"""The native fluid's reset at the covered locations only, against the dense masks it replaced."""

from __future__ import annotations

import numpy as np
import pytest

from coupler.case import loads_case
from coupler.native.participants import FACES, NativeFluid
from coupler.native.solid import blend_solid_velocity

CASE = """
name = "reset_window"
[domain]
upper = [0.12, 0.06, 0.08]
cell_size = 0.01
[fluid]
free_surface = {free_surface}
water_depth = 0.05
initial_velocity = [0.5, 0.0, 0.0]
[boundaries]
x_min = {{ type = "inflow", velocity = 0.5, depth = 0.05 }}
x_max = {{ type = "outflow" }}
y_min = {{ type = "no_slip" }}
y_max = {{ type = "free_slip" }}
z_max = {{ type = "{top}" }}
[time]
end = 0.01
dt = 1e-3
"""


def dense_reset(fluid: NativeFluid, dt: float) -> dict[str, np.ndarray]:
    """The reset as it was written on whole arrays (boolean masks): the reference."""
    model, grid = fluid.model, fluid.grid
    alpha, us = fluid._solid["solid_fraction"], fluid._solid["solid_velocity"]
    rho_s, limit = fluid._solid["solid_density"], fluid._solid["solid_limit"]
    density = fluid._fluid_density()
    before = {}
    for name, loc in FACES:
        u = getattr(model, name)
        before[loc] = u.copy()
        a = alpha[loc]
        covered = a > 0.0
        full = covered & (limit[loc] > 0.5)
        part = covered & ~full
        u[full] = us[loc][full]
        u[part] = blend_solid_velocity(u[part], us[loc][part], a[part], rho_s[loc][part], density[loc][part])
    model.boundaries.apply_to_velocity(grid, model.u_fcc, model.v_cfc, model.w_ccf, model.time)
    return {loc: density[loc] * (before[loc] - getattr(model, name)) / dt * grid.cell_volume for name, loc in FACES}


@pytest.mark.parametrize(("free_surface", "top"), [("true", "atmosphere"), ("false", "no_slip")])
def test_covered_reset_equals_the_dense_masks_bit_for_bit(free_surface, top):
    case = loads_case(CASE.format(free_surface=free_surface, top=top), source="reset_window")
    fluid = NativeFluid()
    fluid.initialize(case)
    rng = np.random.default_rng(4)
    fields: dict[str, dict[str, np.ndarray]] = {k: {} for k in
                                                 ("solid_fraction", "solid_velocity", "solid_density", "solid_limit")}
    for name, loc in FACES:
        shape = getattr(fluid.model, name).shape
        # a third uncovered, some fully solid, the rest partial; grains touch the outflow plane
        a = rng.uniform(0.0, 1.0, shape)
        a[rng.uniform(size=shape) < 0.33] = 0.0
        a[rng.uniform(size=shape) < 0.1] = 1.0
        fields["solid_fraction"][loc] = a
        fields["solid_velocity"][loc] = np.where(a > 0.0, rng.normal(size=shape), 0.0)
        fields["solid_density"][loc] = np.where(a > 0.0, rng.choice([1500.0, 2650.0], size=shape), 0.0)
        fields["solid_limit"][loc] = np.where(a > 0.0, rng.integers(0, 2, size=shape), 0).astype(np.float64)
        getattr(fluid.model, name)[...] = rng.normal(size=shape)
    fluid._started = True  # hold the fields without the reset at t = 0
    for key, values in fields.items():
        fluid.write(key, values)
    start = {name: getattr(fluid.model, name).copy() for name, _ in FACES}
    dt = 1e-3
    reference_force = dense_reset(fluid, dt)
    reference_u = {name: getattr(fluid.model, name).copy() for name, _ in FACES}
    for name, _ in FACES:
        getattr(fluid.model, name)[...] = start[name]
    fluid._reset(dt)
    force = fluid.read("reset_force")
    for name, loc in FACES:
        assert np.array_equal(getattr(fluid.model, name), reference_u[name]), name
        assert np.array_equal(force[loc], reference_force[loc]), loc
    # the boundary planes carry momentum too (the outflow follows the reset interior)
    assert np.any(force["fcc"][-1] != 0.0)
