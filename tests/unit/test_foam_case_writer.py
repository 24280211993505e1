"""OpenFOAM case writer (coupler.foam.case_writer): solver choice, fields, boundaries, dictionaries."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coupler.case import loads_case
from coupler.errors import CaseError
from coupler.foam.case_writer import (
    bed_cells,
    box_overlap_fraction,
    initial_water_fraction,
    seal_open_faces_below_bed,
    smagorinsky_ck,
    write_coupling,
    write_foam_case,
)
from coupler.foam.dictionary import read_foam_file
from coupler.foam.fields import read_field
from coupler.foam.mesh import BoxGrid

CHANNEL = """
name = "channel"
[domain]
upper = [0.4, 0.1, 0.2]
cell_size = [0.05, 0.05, 0.025]
[fluid]
free_surface = {free_surface}
water_depth = 0.0625
water_region = {{ lower = [0.1, 0.0, 0.0], upper = [0.23, 0.1, 0.13] }}
[boundaries]
x_min = {inflow}
x_max = {{ type = "outflow" }}
y_min = {{ type = "free_slip" }}
y_max = {{ type = "free_slip" }}
z_max = {{ type = "{top}" }}
[turbulence]
model = "smagorinsky"
smagorinsky_constant = 0.12
[time]
end = 0.5
"""


def _case(free_surface: bool = True, inflow: str = '{ type = "inflow", discharge = 0.002, depth = 0.0625 }',
          top: str = "atmosphere", overrides: tuple[str, ...] = ()):
    if not free_surface:
        inflow = inflow.replace(", depth = 0.0625", "")
    text = CHANNEL.format(free_surface=str(free_surface).lower(), inflow=inflow, top=top)
    return loads_case(text, source="channel.toml", overrides=overrides)


def test_overlap_fraction_matches_point_sampling() -> None:
    rng = np.random.default_rng(3)
    lower = rng.uniform(0, 1, size=(20, 3))
    upper = lower + rng.uniform(0.1, 0.5, size=(20, 3))
    box_lo, box_hi = np.array([0.3, 0.2, 0.5]), np.array([0.9, 1.1, 1.2])
    exact = box_overlap_fraction(lower, upper, box_lo, box_hi)
    # oracle: midpoint sampling with 40^3 points per cell (error <= 3 / 40 per axis fraction)
    s = (np.arange(40) + 0.5) / 40
    gx, gy, gz = np.meshgrid(s, s, s, indexing="ij")
    unit = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    for i in range(20):
        pts = lower[i] + unit * (upper[i] - lower[i])
        inside = np.all((pts >= box_lo) & (pts <= box_hi), axis=1).mean()
        assert abs(inside - exact[i]) < 0.08


def test_initial_water_is_the_union_of_layer_and_region() -> None:
    case = _case()
    grid = BoxGrid.from_domain(case.domain)
    alpha = initial_water_fraction(case, grid)
    # layer 0.4 x 0.1 x 0.0625 plus the part of the region above it: 0.13 x 0.1 x (0.13 - 0.0625)
    expected = 0.4 * 0.1 * 0.0625 + 0.13 * 0.1 * (0.13 - 0.0625)
    assert abs(alpha.sum() * grid.cell_volume - expected) < 1e-15
    assert alpha.min() == 0.0 and alpha.max() == 1.0
    # the cell straddling the layer top (z in [0.05, 0.075]) is half full outside the region
    cells = grid.from_foam_order(alpha)
    assert cells[7, 0, 2] == pytest.approx(0.5, abs=1e-12)


def test_free_surface_case_files(tmp_path: Path) -> None:
    fc = write_foam_case(_case(), tmp_path / "c", write_format="ascii")
    assert fc.solver == "interFoam" and fc.pressure == "p_rgh"
    assert set(fc.fields) == {"U", "p_rgh", "alpha.water", "nut"}
    control = read_foam_file(fc.path / "system" / "controlDict").body
    assert control["application"] == "interFoam" and control["adjustTimeStep"] == "yes"
    assert control["maxCo"] == 0.5 and control["maxAlphaCo"] == 0.5 and control["writeFormat"] == "ascii"
    assert control["writeControl"] == "adjustable" and control["endTime"] == 0.5
    U = read_field(fc.path / "0" / "U")
    assert U.boundary["x_min"]["type"] == "variableHeightFlowRateInletVelocity"
    assert U.boundary["x_min"]["flowRate"] == ("constant", 0.002)
    assert U.boundary["x_max"]["type"] == "inletOutlet"
    assert U.boundary["y_min"]["type"] == "slip" and U.boundary["z_min"]["type"] == "noSlip"
    assert U.boundary["z_max"]["type"] == "pressureInletOutletVelocity"
    p = read_field(fc.path / "0" / "p_rgh")
    assert p.boundary["z_max"]["type"] == "totalPressure" and p.boundary["z_max"]["p0"] == 0
    assert p.boundary["x_max"]["type"] == "zeroGradient"  # the atmosphere fixes the level
    assert p.boundary["z_min"]["type"] == "fixedFluxPressure"
    alpha = read_field(fc.path / "0" / "alpha.water")
    assert alpha.boundary["z_max"]["type"] == "inletOutlet"
    # inlet wet fraction: depth 0.0625 over cells of 0.025 -> 1, 1, 0.5, 0, ... per face row
    wet = np.asarray(alpha.boundary["x_min"]["value"]).reshape(8, 2)[:, 0]
    np.testing.assert_allclose(wet, [1.0, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0], rtol=0, atol=1e-15)
    transport = read_foam_file(fc.path / "constant" / "transportProperties").body
    assert transport["phases"] == ["water", "air"] and transport["water"]["rho"] == 998.2
    les = read_foam_file(fc.path / "constant" / "turbulenceProperties").body["LES"]
    assert les["LESModel"] == "Smagorinsky" and les["SmagorinskyCoeffs"]["Ck"] == smagorinsky_ck(0.12)
    g = read_foam_file(fc.path / "constant" / "g").body
    assert g["value"] == [0, 0, -9.81]


def test_single_fluid_case_uses_pimplefoam(tmp_path: Path) -> None:
    case = _case(free_surface=False, top="no_slip",
                 inflow='{ type = "inflow", hydrograph = [[0.0, 0.001], [1.0, 0.003]] }',
                 overrides=("time.dt=0.001", "fluid.advection=central"))
    fc = write_foam_case(case, tmp_path / "c")
    assert fc.solver == "pimpleFoam" and fc.pressure == "p" and "alpha.water" not in fc.fields
    U = read_field(fc.path / "0" / "U")
    assert U.boundary["x_min"]["type"] == "flowRateInletVelocity"
    assert U.boundary["x_min"]["volumetricFlowRate"] == ("table", [[0, 0.001], [1, 0.003]])
    p = read_field(fc.path / "0" / "p")
    assert p.dimensions.exponents == (0, 2, -2, 0, 0, 0, 0)
    assert p.boundary["x_max"] == {"type": "fixedValue", "value": 0}
    control = read_foam_file(fc.path / "system" / "controlDict").body
    assert control["adjustTimeStep"] == "no" and control["deltaT"] == 0.001 and control["writeControl"] == "runTime"
    schemes = read_foam_file(fc.path / "system" / "fvSchemes").body
    assert schemes["divSchemes"]["div(phi,U)"] == ("Gauss", "linear")


def test_velocity_inflow_is_carried_by_the_wet_part(tmp_path: Path) -> None:
    fc = write_foam_case(_case(inflow='{ type = "inflow", velocity = 0.8, depth = 0.0625 }'), tmp_path / "c",
                         write_format="ascii")
    U = np.asarray(read_field(fc.path / "0" / "U").boundary["x_min"]["value"]).reshape(8, 2, 3)
    np.testing.assert_allclose(U[:, 0, 0], [0.8, 0.8, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0], rtol=0, atol=1e-15)
    assert np.all(U[..., 1:] == 0.0)


def test_initial_velocity_above_leaves_the_water_below_at_rest(tmp_path: Path) -> None:
    """``fluid.initial_velocity_above``: the internal U field moves above the elevation only."""
    case = _case(overrides=("fluid.initial_velocity=[0.5, 0.0, 0.0]", "fluid.initial_velocity_above=0.05"))
    fc = write_foam_case(case, tmp_path / "c", write_format="ascii")
    U = read_field(fc.path / "0" / "U").internal_values(BoxGrid.from_domain(case.domain).n_cells).reshape(-1, 3)
    grid = BoxGrid.from_domain(case.domain)
    z = grid.cell_centres()[:, 2]
    assert np.all(U[z < 0.05, 0] == 0.0) and np.all(U[z > 0.05, 0] == 0.5)


def test_periodic_driving_force(tmp_path: Path) -> None:
    periodic = ("boundaries.x_min.type=periodic", "boundaries.x_max.type=periodic",
                "fluid.driving_acceleration=[0.05, 0.0, 0.0]")
    inflow = '{ type = "periodic" }'
    with pytest.raises(CaseError, match="channel.toml: fluid.driving_acceleration: stock interFoam"):
        write_foam_case(_case(inflow=inflow, overrides=periodic), tmp_path / "a")
    fc = write_foam_case(_case(free_surface=False, inflow=inflow, top="no_slip", overrides=periodic), tmp_path / "b")
    options = read_foam_file(fc.path / "constant" / "fvOptions").body["drivingAcceleration"]
    assert options["type"] == "vectorSemiImplicitSource" and options["volumeMode"] == "specific"
    assert options["injectionRateSuSp"]["U"] == [[0.05, 0, 0], 0]
    assert read_field(fc.path / "0" / "U").boundary["x_min"] == {"type": "cyclic"}


def test_refusals(tmp_path: Path) -> None:
    write_foam_case(_case(), tmp_path / "c")
    with pytest.raises(CaseError, match="OpenFOAM case folder exists"):
        write_foam_case(_case(), tmp_path / "c")
    dem = loads_case('name = "d"\n[domain]\nupper = [1.0, 1.0, 1.0]\ncell_size = 0.5\n[grains]\ncount = 1\n'
                     '[[grains.classes]]\nname = "a"\ndiameter = 0.1\n[time]\nend = 1.0\n', source="d.toml")
    with pytest.raises(CaseError, match="d.toml: fluid: OpenFOAM needs a"):
        write_foam_case(dem, tmp_path / "d")
    # fastest scale: free fall of the 0.13 m water column, sqrt(2 g 0.13) = 1.597 m/s (the inflow is 0.8 m/s);
    # on 0.025 m cells dt = 0.05 s is a Courant number of 3.19; the stable step is cfl 0.5 x 0.025 / 1.5971 = 7.827 ms
    # (the gravity limit 0.5 sqrt(0.025 / 9.81) = 25 ms does not bind)
    fast = _case(inflow='{ type = "inflow", velocity = 0.8, depth = 0.0625 }', overrides=("time.dt=0.05",))
    with pytest.raises(CaseError, match=r"channel.toml: time.dt: the fixed step 0.05 s exceeds the stable limit "
                       r"0.007827 s \(time.cfl 0.5 x the advective limit for 1.6 m/s \(free fall of the 0.13 m "
                       r"water column\) on 0.025 m cells\); its Courant number is 3.19 \(limit 0.5\)"):
        write_foam_case(fast, tmp_path / "e")
    # either side of the limit: Courant 0.498 is written, 0.505 refused
    inflow = '{ type = "inflow", velocity = 0.8, depth = 0.0625 }'
    write_foam_case(_case(inflow=inflow, overrides=("time.dt=0.0078",)), tmp_path / "e2")
    with pytest.raises(CaseError, match=r"Courant number is 0.505 \(limit 0.5\)"):
        write_foam_case(_case(inflow=inflow, overrides=("time.dt=0.0079",)), tmp_path / "e3")
    with pytest.raises(CaseError, match="surface_tension: needs a free surface"):
        write_foam_case(_case(free_surface=False, top="no_slip", overrides=("fluid.surface_tension=0.07",)),
                        tmp_path / "f")


def test_smagorinsky_constant_mapping() -> None:
    # Cs^2 = Ck sqrt(Ck / Ce); OpenFOAM's defaults Ck = 0.094, Ce = 1.048 give Cs = 0.1678
    for cs in (0.1, 0.17, 0.2):
        ck = smagorinsky_ck(cs)
        assert abs(ck * np.sqrt(ck / 1.048) - cs * cs) < 1e-15
    assert abs(np.sqrt(0.094 * np.sqrt(0.094 / 1.048)) - 0.1678) < 1e-4
    assert abs(smagorinsky_ck(0.16784) - 0.094) < 1e-4


def test_bed_cells_flat_and_grains() -> None:
    flat = _case(overrides=('bed.type=flat', "bed.elevation=0.05"))
    grid = BoxGrid.from_domain(flat.domain)
    cells = bed_cells(flat, grid)
    assert np.all(grid.cell_centres()[cells, 2] < 0.05) and len(cells) == 8 * 2 * 2
    grains = _case(overrides=('bed.type=grains', "bed.grain_diameter=0.05", "bed.arrangement=hexagonal"))
    cells = bed_cells(grains, grid)
    z = grid.cell_centres()[cells, 2]
    assert len(cells) > 0 and z.max() < 0.05
    sealed = seal_open_faces_below_bed(grains, grid, cells)
    top = z.max() + 0.5 * grid.spacing[2]
    for face in ("x_min", "x_max"):  # the inflow and the outflow face
        next_to = grid.face_cells(face)
        below = next_to[grid.cell_centres()[next_to, 2] < top]
        assert np.all(np.isin(below, sealed)) and not np.all(np.isin(below, cells))
    assert np.all(np.isin(cells, sealed))


def test_coupling_wiring_merges_the_reset_with_the_driving_force(tmp_path: Path) -> None:
    periodic = ("boundaries.x_min.type=periodic", "boundaries.x_max.type=periodic",
                "fluid.driving_acceleration=[0.05, 0.0, 0.0]", "bed.type=flat", "bed.elevation=0.05")
    case = _case(free_surface=False, inflow='{ type = "periodic" }', top="no_slip", overrides=periodic)
    fc = write_foam_case(case, tmp_path / "c", cut_bed=False)
    assert fc.bed_cells is None and fc.mesh_steps == (("blockMesh", ()),)  # the bed stays in the mesh
    entry = {"type": "couplerExchange", "transport": "unix", "token": "kabc"}
    write_coupling(fc, case, plugin=tmp_path / "libcouplerFoam.so", function_object=entry, reset="field")
    control = read_foam_file(fc.path / "system" / "controlDict").body
    assert control["libs"] == [str((tmp_path / "libcouplerFoam.so").resolve())]
    assert control["functions"]["coupler"]["token"] == "kabc"
    assert control["adjustTimeStep"] == "no" and control["writeControl"] == "timeStep"
    assert (fc.path / "system" / "controlDict").stat().st_mode & 0o077 == 0  # the token: owner only
    options = read_foam_file(fc.path / "constant" / "fvOptions").body
    assert options["drivingAcceleration"]["type"] == "vectorSemiImplicitSource"
    reset = options["solidReset"]
    assert reset["type"] == "couplerSolidReset" and reset["reset"] == "field" and reset["rhoFluid"] == 998.2
    for name in ("alpha.solid", "Us", "rho.solid", "limit.solid"):
        field = read_field(fc.path / "0" / name)
        assert field.boundary["x_min"] == {"type": "cyclic"} and field.boundary["z_min"] == {"type": "zeroGradient"}
        assert np.all(np.asarray(field.internal_values(fc.grid.n_cells)) == 0.0)
    with pytest.raises(CaseError, match="coupling.reset: 'sharp' unknown"):
        write_coupling(fc, case, plugin=tmp_path / "x.so", function_object=entry, reset="sharp")
