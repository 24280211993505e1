"""Native inflow and outflow of the flume, quantitatively (issue 15, item 4).

* Mass: once steady, the water discharge ``Q(x) = sum alpha_f u dy dz`` through every
  cross-section of an open channel equals the inflow ``U d W`` written into the case, to 0.5 %.
* Hydrograph: the volume flux through the inflow face follows the case's Q(t) table at every step,
  as OpenFOAM's inlet does (``tests/integration/test_foam_cases.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

from coupler.case import loads_case
from coupler.native.fluid import FluidModel

CHANNEL = """
name = "slab_channel"
[domain]
upper = [1.0, 0.01, 0.2]
cell_size = 0.01
[fluid]
free_surface = true
water_depth = 0.1
initial_velocity = [{u0}, 0.0, 0.0]
[boundaries]
x_min = {{ type = "inflow", {inflow}, depth = 0.1 }}
x_max = {{ type = "outflow" }}
y_min = {{ type = "periodic" }}
y_max = {{ type = "periodic" }}
z_max = {{ type = "atmosphere" }}
[time]
end = 1.0
cfl = 0.5
"""

SPEED, DEPTH, WIDTH = 1.4, 0.1, 0.01  # the shipped open_channel's inlet (m/s, m), a one-cell slab (m)


def _water_discharge(model: FluidModel) -> np.ndarray:
    """Water volume flux (m3/s) through each x-face: face water fraction (two-cell mean) times u."""
    _, dy, dz = model.grid.spacing
    return (model._face_average(model.alpha_ccc, 0) * model.u_fcc).sum(axis=(1, 2)) * dy * dz


@pytest.mark.slow
def test_steady_channel_carries_the_inflow_through_every_cross_section() -> None:
    """Supercritical slab (Fr = 1.41) over a no-slip floor: 2 s (2.8 flow-throughs); the mean of
    the last 0.5 s through each of the 101 x-faces within 0.5 % of U d W."""
    case = loads_case(CHANNEL.format(u0=SPEED, inflow=f"velocity = {SPEED}"), source="channel.toml")
    model = FluidModel.from_case(case)
    volume_flux = []
    while model.time < 2.0:
        model.step(min(model.stable_dt(), 2.0 - model.time))
        if model.time > 1.5:
            volume_flux.append(_water_discharge(model))
    q = np.mean(volume_flux, axis=0)
    q_in = SPEED * DEPTH * WIDTH
    error = np.abs(q / q_in - 1.0)
    print(f"steady channel: max |Q(x) / Q_in - 1| = {error.max():.2e} over {q.size} cross-sections")
    assert error.max() <= 5e-3, error.max()
    # and it is steady: the last sample within 0.5 % of the mean
    assert np.max(np.abs(volume_flux[-1] / q - 1.0)) <= 5e-3


def test_inflow_face_follows_the_hydrograph() -> None:
    """Q(t) from 0.001 to 0.003 m3/s over 0.1 s: the inflow face carries Q(t) at every step."""
    table = [[0.0, 0.001], [0.1, 0.003]]
    case = loads_case(CHANNEL.format(u0=0.0, inflow=f"hydrograph = {table}"), source="hydro.toml")
    model = FluidModel.from_case(case)
    _, dy, dz = model.grid.spacing
    checked = 0
    while model.time < 0.1:
        model.step(min(model.stable_dt(), 0.1 - model.time))
        expected = float(np.interp(model.time, *np.array(table).T))
        inflow = float(model.u_fcc[0].sum()) * dy * dz
        assert abs(inflow - expected) <= 1e-12 * expected, (model.time, inflow, expected)
        checked += 1
    assert checked >= 10


@pytest.mark.slow
def test_shipped_open_channel_runs_at_its_design_froude_number(tmp_path) -> None:
    """cases/open_channel.toml (inflow 1.4 m/s, 0.1 m deep: Fr = U / sqrt(g d) = 1.414; rough bed of
    30 mm spheres, LES) run natively for 1.2 s (1.7 flow-throughs). Over the mid reach
    x in [0.4, 0.7] m, averaged over t in [0.8, 1.2] s, the Froude number ``q / sqrt(g d^3)`` of the
    water discharge per width ``q`` and the water depth ``d`` (water volume per bed area, pores of
    the bed included) is the design's within 5 %, and the flow is supercritical in every
    cross-section. The shipped 2 s run measured the mid-reach Froude number at 0.994, 1.001, 0.996,
    0.992 and 0.989 of the design over t in [0.5, 1], [0.8, 1.2], [1, 1.5], [1.2, 1.6] and [1.5, 2] s:
    steady from half a flow-through on, so the shorter run sees the same flow."""
    from coupler.case import load_case
    from coupler.results import ResultsReader
    from coupler.runner import run_case
    from tests.conftest import CASES

    case = load_case(CASES / "open_channel.toml", overrides=("output.vtk=false", "time.end=1.2"))
    summary = run_case(case, tmp_path / "oc")
    # the default C_s = 0.1 is stable over the whole run (the bound of the C_s = 0.2 test below)
    assert summary["max_speed"] <= 3.0 * SPEED, summary["max_speed"]
    with ResultsReader(tmp_path / "oc" / "results.h5") as reader:
        t = np.asarray(reader.fluid_time)
        x, _, z = (np.asarray(c) for c in reader.fluid_coordinates)
        late = t >= 0.8 - 1e-9
        water = np.asarray(reader.fluid("alpha_water"))[late] * (1.0 - np.asarray(reader.fluid("solid_fraction"))[late])
        u = np.asarray(reader.fluid("velocity"))[late][..., 0]
    dz = float(z[1] - z[0])
    q = (water * u).sum(axis=3).mean(axis=(0, 2)) * dz
    d = water.sum(axis=3).mean(axis=(0, 2)) * dz
    froude = q / np.sqrt(9.81 * d**3)
    design = SPEED / np.sqrt(9.81 * DEPTH)
    reach = (x >= 0.4) & (x <= 0.7)
    print(f"open channel: Fr(x) = {np.round(froude[::10], 3).tolist()}, mid reach {froude[reach].mean():.3f}, "
          f"design {design:.3f}; q / q_in over the reach {np.round(q[reach] / (SPEED * DEPTH), 4).tolist()}")
    assert abs(froude[reach].mean() / design - 1.0) <= 0.05
    assert np.all(froude > 1.0)


@pytest.mark.slow
@pytest.mark.parametrize("constant", [0.2])
def test_shipped_open_channel_is_stable_over_the_validated_smagorinsky_range(tmp_path, constant: float) -> None:
    """cases/open_channel.toml for 0.25 s (0.35 flow-throughs, ~70 steps) at C_s = 0.2, the top of the
    validated range (the default C_s = 0.1 is held to the same bound over the whole 1.2 s run of the Froude
    test above): no blow-up, and the fastest face stays below 3 U = 4.2 m/s (a stability bound, not a
    tolerance: the 2 s run at C_s = 0.1 peaks at 2.7 m/s, the blow-ups reached 64-95 m/s; before the
    sub-grid stress was made kinematic per face, C_s = 0.14 and 0.2 blew up at steps 2 and 1 with
    |u| = 64 and 95 m/s at the water surface)."""
    from coupler.case import load_case
    from coupler.runner import run_case
    from tests.conftest import CASES

    case = load_case(CASES / "open_channel.toml", overrides=(
        f"turbulence.smagorinsky_constant={constant}", "time.end=0.25", "output.interval=0.25", "output.vtk=false"))
    summary = run_case(case, tmp_path / "oc")
    print(f"open channel, C_s = {constant}: {summary['steps']} steps, max speed {summary['max_speed']:.3f} m/s")
    assert summary["max_speed"] <= 3.0 * SPEED
