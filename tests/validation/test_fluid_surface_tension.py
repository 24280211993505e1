"""Surface tension (continuum surface force) of the native fluid: the static drop.

A circular water column (2-D slab: a cylinder) of radius R in air, without gravity, is at rest
with the Young-Laplace pressure jump ``P_in - P_out = sigma / R`` (one principal curvature).
The discrete model holds it only approximately: the curvature from a volume fraction has errors,
and they drive *spurious currents*, whose size is measured by the capillary number
``Ca = mu_w max|u| / sigma``.

Tolerances: the jump within 5 % (issue 15); ``Ca <= 1e-3``, the level that CSF with a smoothed
fraction reaches in the static-drop comparisons of Francois et al. (2006), J. Comput. Phys. 213,
141-173 (parasitic currents of CSF models do not vanish with refinement; the unsmoothed curvature
of this code's first version gave Ca = 7e-3 and a jump 14 % high on this drop).
"""

from __future__ import annotations

import numpy as np
import pytest

from coupler.native.fluid import FluidModel, Phase
from coupler.native.fluid_boundaries import FluidBoundaries
from coupler.native.grid import Grid

SIGMA = 0.07  # N/m, water-air
H = 5e-4  # m
N = 40  # cells per side
RADIUS_CELLS = 10


def _disc_fraction(radius: float, length: float, sub: int = 16) -> np.ndarray:
    """Area fraction of each cell inside the disc (sub-sampled sub x sub per cell)."""
    xs = (np.arange(N * sub) + 0.5) * H / sub
    x, z = np.meshgrid(xs, xs, indexing="ij")
    inside = ((x - length / 2) ** 2 + (z - length / 2) ** 2 < radius * radius).astype(float)
    return inside.reshape(N, sub, N, sub).mean(axis=(1, 3))[:, None, :]


@pytest.fixture(scope="module")
def drop() -> dict:
    radius, length = RADIUS_CELLS * H, N * H
    grid = Grid((0.0, 0.0, 0.0), (N, 1, N), (H, H, H), (False, True, False))
    bounds = FluidBoundaries.uniform("no_slip", y_min="periodic", y_max="periodic")
    water = Phase(998.2, 1.004e-6)
    model = FluidModel(
        grid, bounds, alpha_ccc=_disc_fraction(radius, length), water=water, air=Phase(1.204, 1.516e-5),
        gravity=(0.0, 0.0, 0.0), surface_tension=SIGMA, cfl=0.5,
    )
    # about two capillary times sqrt(rho R^3 / sigma) = 0.042 s
    t_end = 2.0 * np.sqrt(water.density * radius**3 / SIGMA)
    peak = 0.0
    while model.time < t_end:
        model.step(min(model.stable_dt(), t_end - model.time))
        peak = max(peak, model.max_speed())
    x, _, z = grid.mesh_ccc()
    r = np.hypot(x - length / 2, z - length / 2)
    p = model.p_ccc
    jump = float(p[r < 0.5 * radius].mean() - p[r > radius + 4 * H].mean())
    return {"jump": jump, "laplace": SIGMA / radius, "ca": water.density * water.viscosity * peak / SIGMA}


@pytest.mark.slow
def test_static_drop_holds_the_laplace_pressure_jump(drop: dict) -> None:
    ratio = drop["jump"] / drop["laplace"]
    print(f"static drop: (P_in - P_out) / (sigma / R) = {ratio:.4f}, peak Ca = {drop['ca']:.2e}")
    assert abs(ratio - 1.0) <= 0.05, ratio


@pytest.mark.slow
def test_static_drop_spurious_currents_stay_bounded(drop: dict) -> None:
    assert drop["ca"] <= 1e-3, drop["ca"]
