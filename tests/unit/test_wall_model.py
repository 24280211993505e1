"""The log-law wall model (``boundaries.<face>.wall_function``) against the textbook wall laws.

The references are the smooth and rough laws of the wall as usually written (Nikuradse; Schlichting,
Boundary-Layer Theory, ch. 17-18), solved here for u* by bisection:

    smooth  U / u* = (1 / kappa) ln(y u* / nu) + B,      B = 5.0 .. 5.5
    rough   U / u* = (1 / kappa) ln(y / k_s) + B_r,      B_r = 8.5 +- 0.5 (kappa = 0.40 .. 0.41)

The tolerance is the spread of u* over that range of the constants (the references' own uncertainty),
computed in the test, not a margin on today's result.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupler.native.fluid import FluidModel, Phase
from coupler.native.fluid_boundaries import FluidBoundaries, FluidBoundary
from coupler.native.grid import Grid
from coupler.native.turbulence import Smagorinsky
from coupler.native.wall_model import friction_velocity

NU = 1.004e-6


def _bisect(f, lo: float, hi: float) -> float:
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(lo) * f(mid) <= 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def _textbook(u: float, y: float, ks: float, kappa: float, b: float) -> float:
    if ks == 0.0:
        return _bisect(lambda s: u / s - (math.log(y * s / NU) / kappa + b), 1e-5, u)
    return u / (math.log(y / ks) / kappa + b)


def _range(u: float, y: float, ks: float) -> tuple[float, float]:
    constants = [(k, b) for k in (0.40, 0.41) for b in ((5.0, 5.5) if ks == 0.0 else (8.0, 9.0))]
    values = [_textbook(u, y, ks, k, b) for k, b in constants]
    return min(values), max(values)


@pytest.mark.parametrize(("u", "y", "ks"), [(3.0, 0.01, 0.0), (0.5, 0.005, 0.0), (3.0, 0.01, 0.002),
                                            (1.0, 0.02, 0.004)])
def test_friction_velocity_follows_the_law_of_the_wall(u: float, y: float, ks: float) -> None:
    lo, hi = _range(u, y, ks)
    got = float(friction_velocity(np.array([u]), y, NU, ks)[0])
    print(f"U {u} m/s, y {y} m, k_s {ks} m: u* {got:.5f} m/s, textbook {lo:.5f}..{hi:.5f}")
    assert lo * (1.0 - 1e-9) <= got <= hi * (1.0 + 1e-9)


def test_viscous_sublayer_below_y_plus_11() -> None:
    u, y = 1e-3, 1e-3  # y+ about 1: U = u*^2 y / nu exactly
    got = float(friction_velocity(np.array([u]), y, NU, 0.0)[0])
    assert got == pytest.approx(math.sqrt(NU * u / y), rel=1e-12)


def _stream(wall: FluidBoundary) -> FluidModel:
    """A uniform stream along x past one wall (y_max) on a coarse grid: periodic x, free-slip elsewhere."""
    h = 0.02
    grid = Grid((0.0, 0.0, 0.0), (6, 5, 4), (h, h, h), (True, False, False))
    sides = {s: FluidBoundary("free_slip") for s in ("y_min", "z_min", "z_max")}
    sides.update(x_min=FluidBoundary("periodic"), x_max=FluidBoundary("periodic"), y_max=wall)
    model = FluidModel(grid, FluidBoundaries(sides), water=Phase(998.2, NU), gravity=(0.0, 0.0, 0.0),
                       turbulence=Smagorinsky(0.1))
    model.set_uniform_velocity((3.0, 0.0, 0.0))
    return model


def test_wall_function_wall_brakes_the_first_cell_by_the_log_law_stress() -> None:
    """The first momentum cell at a wall-function wall decelerates by u*^2 / h; a resolved no-slip
    wall on the same 2 cm grid brakes it ten times harder (the side-wall loss of the coarse flume)."""
    h, u = 0.02, 3.0
    lo, hi = _range(u, 0.5 * h, 0.0)
    model = _stream(FluidBoundary("no_slip", wall_function=True))
    fu, _, _ = model.tendency(model.u_fcc, model.v_cfc, model.w_ccf)
    first = -fu[:, -1, :]
    assert np.ptp(first) <= 1e-9 * np.abs(first).max()
    stress = float(first.mean()) * h  # u*^2 (m2/s2)
    print(f"wall function: u* = {math.sqrt(stress):.4f} m/s (textbook {lo:.4f}..{hi:.4f})")
    assert lo**2 * (1.0 - 1e-9) <= stress <= hi**2 * (1.0 + 1e-9)
    assert np.abs(fu[:, :-1, :]).max() <= 1e-9 * stress / h  # nothing else acts on a uniform stream
    resolved = _stream(FluidBoundary("no_slip"))
    fu_resolved, _, _ = resolved.tendency(resolved.u_fcc, resolved.v_cfc, resolved.w_ccf)
    ratio = float(-fu_resolved[:, -1, :].mean()) * h / hi**2
    print(f"resolved no-slip wall: {ratio:.1f} times the log-law stress")
    assert ratio > 5.0


@pytest.mark.parametrize(("override", "needle"), [
    ('boundaries.y_max={type="free_slip",wall_function=true}', "wall_function and roughness apply to a no_slip wall"),
    ('boundaries.y_max={type="no_slip",roughness=0.01}', "roughness needs wall_function = true"),
])
def test_bad_wall_functions_are_refused_in_one_line(override: str, needle: str) -> None:
    from coupler.case import load_case
    from coupler.errors import CaseError

    with pytest.raises(CaseError) as err:
        load_case("cases/gravel_flume.toml", [override])
    assert "gravel_flume.toml" in str(err.value) and needle in str(err.value) and "\n" not in str(err.value)


def test_openfoam_wall_functions_need_the_les() -> None:
    from coupler.case import load_case
    from coupler.errors import CaseError
    from coupler.foam.case_writer import BoxGrid, _boundary_conditions, bed_cells, check_foam_case

    case = load_case("cases/gravel_flume.toml", ['coupling.backend="external"', "domain.cell_size=0.02",
                                                 'boundaries.y_max={type="no_slip",wall_function=true,roughness=0.002}'])
    check_foam_case(case)
    grid = BoxGrid.from_domain(case.domain)
    nut = _boundary_conditions(case, grid, "interFoam", bed_cells(case, grid))["nut"]
    assert nut["y_min"] == {"type": "nutUSpaldingWallFunction", "value": 0.0}
    assert nut["y_max"]["type"] == "nutURoughWallFunction" and nut["y_max"]["roughnessHeight"] == 0.002
    with pytest.raises(CaseError, match=r"boundaries\.y_min\.wall_function: OpenFOAM's wall functions act through nut"):
        check_foam_case(case.with_overrides(['turbulence.model="none"']))
