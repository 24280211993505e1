"""The shipped free-surface cases written as OpenFOAM cases and run for 20 steps, serial and on
2 MPI ranks, through the whole fluid-only external path (coupler.foam.run.run_foam): case
writer, blockMesh (+ topoSet/subsetMesh for the fixed bed), interFoam, decomposePar /
reconstructPar, results.h5.

The grids are coarsened with ``--set domain.cell_size`` (the CI budget); the boundary
conditions, bed and initial water are those of the case files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coupler.case import load_case, loads_case
from coupler.errors import ExternalCodeError
from coupler.foam.case_writer import write_foam_case
from coupler.foam.fields import read_field
from coupler.foam.run import prepare_mesh, run_foam
from coupler.foam.runner import run_foam_program
from coupler.results import ResultsReader
from tests.conftest import CASES, require_openfoam

pytestmark = [pytest.mark.openfoam, pytest.mark.slow]

STEPS = 20
# case, fixed dt (s) inside the CFL limit of the coarse grid, coarse cell size (m)
SETTINGS = {"open_channel": (2e-3, 0.02), "dam_break": (5e-4, 0.005)}


def _case(name: str, ranks: int):
    dt, dx = SETTINGS[name]
    return load_case(CASES / f"{name}.toml", overrides=(
        f"time.dt={dt}", f"time.end={STEPS * dt}", f"output.interval={STEPS // 2 * dt}",
        f"domain.cell_size={dx}", f"coupling.ranks={ranks}", "coupling.backend=external", "output.vtk=false",
    ))


def _water_volume(reader: ResultsReader, snapshot: int, cell_volume: float) -> float:
    return float(reader.fluid("alpha_water", snapshot).sum()) * cell_volume


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], tuple[dict, Path]]:
    require_openfoam()
    out: dict[tuple[str, int], tuple[dict, Path]] = {}
    root = tmp_path_factory.mktemp("foam_cases")
    for name in SETTINGS:
        for ranks in (1, 2):
            run_dir = root / f"{name}_{ranks}"
            out[(name, ranks)] = (run_foam(_case(name, ranks), run_dir), run_dir)
    return out


@pytest.mark.parametrize("ranks", [1, 2])
@pytest.mark.parametrize("name", list(SETTINGS))
def test_case_runs_twenty_steps(runs: dict, name: str, ranks: int) -> None:
    summary, run_dir = runs[(name, ranks)]
    dt, dx = SETTINGS[name]
    assert summary["solver"] == "interFoam" and summary["ranks"] == ranks
    assert summary["steps"] == STEPS
    assert (run_dir / "foam" / "log.interFoam").is_file()
    if ranks == 2:
        assert (run_dir / "foam" / "processor1").is_dir() and (run_dir / "foam" / "log.reconstructPar").is_file()
    case = _case(name, ranks)
    with ResultsReader(run_dir / "results.h5") as reader:
        np.testing.assert_allclose(reader.fluid_time, [0.0, STEPS // 2 * dt, STEPS * dt], rtol=1e-9, atol=0)
        alpha = reader.fluid("alpha_water")
        assert alpha.shape[1:] == case.domain.shape
        assert alpha.min() >= 0.0 and alpha.max() <= 1.0
        u = reader.fluid("velocity")
        assert np.all(np.isfinite(u)) and 0.0 < summary["max_speed"] < case.fluid.max_velocity
        volume = dx**3 if name == "open_channel" else dx * dx * 0.005
        v0, v1 = _water_volume(reader, 0, volume), _water_volume(reader, 2, volume)
    if name == "dam_break":
        # closed tank (the water does not reach the open top in 10 ms): MULES conserves the water
        assert abs(v1 - v0) < 1e-6 * v0
        assert abs(v0 - 0.1 * 0.005 * 0.2) < 1e-12
    else:
        # inflow 1.4 m/s over the wet inlet against the outflow: the volume changes by a few percent at most
        assert abs(v1 - v0) < 0.05 * v0
        # no jets through the bed's pores at the inlet and outlet: 1.73 m/s sealed, 3.03 m/s unsealed
        assert summary["max_speed"] < 1.5 * 1.4


@pytest.mark.parametrize("name", list(SETTINGS))
def test_serial_and_parallel_agree(runs: dict, name: str) -> None:
    serial, parallel = runs[(name, 1)][1], runs[(name, 2)][1]
    with ResultsReader(serial / "results.h5") as a, ResultsReader(parallel / "results.h5") as b:
        ua, ub = a.fluid("velocity", 2), b.fluid("velocity", 2)
        aa, ab = a.fluid("alpha_water", 2), b.fluid("alpha_water", 2)
    # the same equations on the same mesh; only the decomposed linear solves differ (tolerance 1e-7)
    scale = float(np.max(np.abs(ua)))
    assert float(np.max(np.abs(ua - ub))) < 1e-3 * scale
    assert float(np.max(np.abs(aa - ab))) < 1e-3


def test_fixed_bed_cells_are_cut_out_in_order(tmp_path: Path) -> None:
    require_openfoam()
    fc = write_foam_case(_case("open_channel", 1), tmp_path / "oc")
    prepare_mesh(fc)
    assert fc.bed_cells is not None and len(fc.bed_cells) > 0
    run_foam_program("postProcess", fc.path, ["-func", "writeCellCentres", "-time", "0"])
    centres = read_field(fc.path / "0" / "C").internal
    # subsetMesh keeps the fluid cells in ascending order: OpenFOAM cell k is grid cell fluid_cells[k]
    np.testing.assert_allclose(centres, fc.grid.cell_centres()[fc.fluid_cells], rtol=0, atol=1e-12)
    log = run_foam_program("checkMesh", fc.path).read_text()
    # one connected fluid region: the writer gives enclosed pockets to the bed
    assert "Mesh OK." in log and "Number of regions: 1 (OK)." in log


def test_openfoam_failure_is_one_line(tmp_path: Path) -> None:
    require_openfoam()
    fc = write_foam_case(_case("dam_break", 1), tmp_path / "db")
    prepare_mesh(fc)
    # a boundary condition that OpenFOAM does not know: FOAM FATAL IO ERROR
    (fc.path / "0" / "p_rgh").write_text("FoamFile { version 2.0; format ascii; class volScalarField; object p_rgh; }\n"
                                        "dimensions [1 -1 -2 0 0 0 0];\ninternalField uniform 0;\n"
                                        "boundaryField { \".*\" { type noSuchCondition; } }\n")
    with pytest.raises(ExternalCodeError) as err:
        run_foam_program("interFoam", fc.path)
    message = str(err.value)
    assert "\n" not in message and message.startswith("interFoam: ")
    assert "Unknown patchField type noSuchCondition" in message and "log.interFoam" in message


def test_channel_flow_body_force_on_pimplefoam(tmp_path: Path) -> None:
    """cases/channel_flow.toml (periodic, single fluid): the driving acceleration a accelerates the
    fluid from rest; the mean velocity after t is a t less the wall friction of the no-slip z faces."""
    require_openfoam()
    a, dt = 0.001, 0.05
    case = load_case(CASES / "channel_flow.toml", overrides=(
        "domain.cell_size=0.02", f"time.dt={dt}", f"time.end={STEPS * dt}", f"output.interval={STEPS // 2 * dt}",
        "coupling.backend=external", "output.vtk=false", f"fluid.driving_acceleration=[{a}, 0.0, 0.0]"))
    summary = run_foam(case, tmp_path / "cf")
    assert summary["solver"] == "pimpleFoam" and summary["steps"] == STEPS
    with ResultsReader(tmp_path / "cf" / "results.h5") as reader:
        t = reader.fluid_time
        mean_u = reader.fluid("velocity")[..., 0].mean(axis=(1, 2, 3))
    assert mean_u[0] == 0.0
    # walls of a 0.08 m gap with nu = 1e-5 m2/s remove a few percent of a t in 1 s
    assert np.all(mean_u[1:] <= a * t[1:] * (1 + 1e-6))
    assert np.all(mean_u[1:] > 0.95 * a * t[1:])


# Martin & Moyce (1952), Phil. Trans. R. Soc. A 244, Fig. 3: surge front of a collapsing column of
# width a and height 2a, Z = z/a against T = t sqrt(2 g / a); the a = 2.25 in (0.05715 m) series, as
# tabulated in /work/shared/reference/dam_break_martin_moyce_1952.csv (copied here, the tests do not
# read /work/shared).
MARTIN_MOYCE = np.array([
    [0.832, 1.217], [1.219, 1.474], [1.997, 2.292], [2.547, 2.995], [3.345, 4.134], [4.034, 4.944],
])


def test_dam_break_front_against_martin_moyce(tmp_path: Path) -> None:
    """cases/dam_break.toml (a = 0.1 m) on interFoam at 0.005 m cells (a / dx = 20), adaptive dt.

    The front speed dZ/dT between T = 1.4 and 2.8 (t = 0.1 and 0.2 s) matches the experiment to
    10 %; the simulated front leads the measured one by less than 0.45 a, the known lag of the
    experiment's release (simulations of this test typically lead by 0.2-0.4 a).
    """
    require_openfoam()
    a, dx = 0.1, 0.005
    case = load_case(CASES / "dam_break.toml", overrides=(
        f"domain.cell_size={dx}", "time.end=0.2", "output.interval=0.1", "coupling.backend=external",
        "output.vtk=false"))
    run_foam(case, tmp_path / "mm")
    with ResultsReader(tmp_path / "mm" / "results.h5") as reader:
        t = reader.fluid_time
        x = reader.fluid_coordinates[0]
        bottom = reader.fluid("alpha_water")[:, :, 0, 0]  # the row of cells on the floor
    front = np.array([x[np.flatnonzero(row > 0.5).max()] + 0.5 * dx for row in bottom]) / a
    T = t * np.sqrt(2 * 9.81 / a)
    np.testing.assert_allclose(T, [0.0, 1.4007, 2.8014], rtol=1e-4, atol=0)
    assert front[0] == 1.0
    measured = np.interp(T[1:], MARTIN_MOYCE[:, 0], MARTIN_MOYCE[:, 1])
    speed_sim = (front[2] - front[1]) / (T[2] - T[1])
    speed_exp = (measured[1] - measured[0]) / (T[2] - T[1])
    assert abs(speed_sim / speed_exp - 1.0) < 0.10
    lead = front[1:] - measured
    assert np.all(lead > 0.0) and np.all(lead < 0.45)


HYDRO = """
name = "hydro"
[domain]
upper = [0.4, 0.1, 0.2]
cell_size = 0.025
[fluid]
free_surface = {free_surface}
water_depth = 0.075
[boundaries]
x_min = {{ type = "inflow", hydrograph = [[0.0, 0.001], [0.02, 0.003]]{depth} }}
x_max = {{ type = "outflow" }}
y_min = {{ type = "free_slip" }}
y_max = {{ type = "free_slip" }}
z_max = {{ type = "{top}" }}
[time]
end = 0.02
dt = 0.002
[output]
interval = 0.01
vtk = false
[coupling]
backend = "external"
"""


@pytest.mark.parametrize("free_surface", [True, False])
def test_inflow_discharge_follows_the_hydrograph(tmp_path: Path, free_surface: bool) -> None:
    """The volume flux OpenFOAM puts through the inlet (phi on x_min) is the hydrograph's Q(t):
    a table Function1 of variableHeightFlowRateInletVelocity (interFoam, carried by the water)
    or flowRateInletVelocity (pimpleFoam)."""
    require_openfoam()
    text = HYDRO.format(free_surface=str(free_surface).lower(), depth=", depth = 0.075" if free_surface else "",
                        top="atmosphere" if free_surface else "no_slip")
    summary = run_foam(loads_case(text, source="hydro.toml"), tmp_path / "h")
    assert summary["steps"] == 10
    for t, q in ((0.01, 0.002), (0.02, 0.003)):
        phi = read_field(tmp_path / "h" / "foam" / f"{t:g}" / "phi")
        inflow = -float(np.sum(phi.boundary["x_min"]["value"]))
        assert abs(inflow - q) < 1e-9 * q, (t, inflow, q)
