"""The reset of the coupled step: limit (u = u_s wherever alpha > 0), blend (Eq. (A.3.70)), auto."""

from __future__ import annotations

import numpy as np
import pytest

from coupler.errors import CouplerError
from coupler.native.fluid import FluidModel
from coupler.native.scenes import closed_box_settling_case
from coupler.native.simulation import LIMIT_MIN_CELLS_PER_D, CoupledModel, RigidBodies


def model(cells_per_d: int, reset: str) -> CoupledModel:
    case = closed_box_settling_case(0.01, cells_per_d, (0.04, 0.04, 0.04), 2650.0, 1000.0, 1e-3, 0.02)
    fluid = FluidModel.from_case(case)
    bodies = RigidBodies.from_case(case, motion="free")
    bodies.velocity[0] = [0.0, 0.0, -0.1]
    fluid.w_ccf[...] = 0.05
    return CoupledModel(case, fluid, bodies, reset=reset)


@pytest.mark.parametrize(("cells_per_d", "expected"), [(4, False), (int(LIMIT_MIN_CELLS_PER_D), True), (8, True)])
def test_auto_uses_the_limit_for_resolved_grains_only(cells_per_d, expected):
    m = model(cells_per_d, "auto")
    assert bool(m.solid.limit_owner[0]) is expected
    assert not m.solid.limit_owner[-1]  # the fixed bed (absent here) is always blended


def test_limit_sets_every_covered_location_to_the_rigid_velocity():
    m = model(6, "limit")
    alpha = m.solid.alpha["ccf"]
    w = m.fluid.w_ccf
    covered = alpha > 0.0
    interior = covered.copy()
    interior[:, :, [0, -1]] = False  # wall faces keep the boundary condition
    free = ~covered
    free[:, :, [0, -1]] = False
    assert np.abs(w[interior] + 0.1).max() <= 1e-12
    assert np.abs(w[free] - 0.05).max() <= 1e-12


def test_blend_is_the_mass_weighted_mean():
    m = model(6, "blend")
    alpha = m.solid.alpha["ccf"]
    w = m.fluid.w_ccf
    part = (alpha > 0.0) & (alpha < 1.0)
    part[:, :, [0, -1]] = False
    a = alpha[part]
    expected = (2650.0 * a * -0.1 + 1000.0 * (1.0 - a) * 0.05) / (2650.0 * a + 1000.0 * (1.0 - a))
    assert np.abs(w[part] - expected).max() <= 1e-12


def test_unknown_reset_is_refused():
    with pytest.raises(CouplerError, match="reset 'sharp' unknown"):
        model(6, "sharp")
