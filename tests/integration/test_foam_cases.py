"""The shipped free-surface cases written as OpenFOAM cases and run for 20 steps, serial and on
2 MPI ranks, through the whole fluid-only external path (``coupler.runner.run_case``: the one
loop with the OpenFOAM participant on its own clock, one exchange per output interval): case
writer, blockMesh (+ topoSet/subsetMesh for the fixed bed), interFoam, decomposePar /
reconstructPar, results.h5 written frame by frame.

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
from coupler.foam.run import prepare_mesh
from coupler.foam.runner import run_foam_program
from coupler.results import ResultsReader
from coupler.runner import run_case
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
            out[(name, ranks)] = (run_case(_case(name, ranks), run_dir), run_dir)
    return out


@pytest.mark.parametrize("ranks", [1, 2])
@pytest.mark.parametrize("name", list(SETTINGS))
def test_case_runs_twenty_steps(runs: dict, name: str, ranks: int) -> None:
    summary, run_dir = runs[(name, ranks)]
    dt, dx = SETTINGS[name]
    assert summary["solver"] == "interFoam" and summary["ranks"] == ranks
    # OpenFOAM took the 20 fixed steps on its own clock; the loop exchanged once per output interval
    assert summary["solver_steps"] == STEPS and summary["steps"] == 2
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
    # dt = 0.02 s: the gravity limit of the native rule on 0.02 m cells is 0.5 sqrt(0.02 / 9.81) = 0.0226 s
    # (0.05 s, the step this test took on the old loop, is refused as natively)
    a, dt = 0.001, 0.02
    case = load_case(CASES / "channel_flow.toml", overrides=(
        "domain.cell_size=0.02", f"time.dt={dt}", f"time.end={STEPS * dt}", f"output.interval={STEPS // 2 * dt}",
        "coupling.backend=external", "output.vtk=false", f"fluid.driving_acceleration=[{a}, 0.0, 0.0]"))
    summary = run_case(case, tmp_path / "cf")
    assert summary["solver"] == "pimpleFoam" and summary["solver_steps"] == STEPS
    with ResultsReader(tmp_path / "cf" / "results.h5") as reader:
        t = reader.fluid_time
        mean_u = reader.fluid("velocity")[..., 0].mean(axis=(1, 2, 3))
    assert mean_u[0] == 0.0
    # walls of a 0.08 m gap with nu = 1e-5 m2/s remove a few percent of a t in 1 s
    assert np.all(mean_u[1:] <= a * t[1:] * (1 + 1e-6))
    assert np.all(mean_u[1:] > 0.95 * a * t[1:])


DAM_BREAK_SLAB = """
name = "dam_break_slab"
description = "The native dam-break slab of tests/validation/test_fluid_dam_break.py on interFoam."
[domain]
upper = [{lx}, {h}, {lz}]
cell_size = {h}
[fluid]
free_surface = true
water_region = {{ lower = [0.0, 0.0, 0.0], upper = [{a}, {h}, {col}] }}
[boundaries]
y_min = {{ type = "free_slip" }}
y_max = {{ type = "free_slip" }}
z_max = {{ type = "atmosphere" }}
[time]
end = {t_end}
cfl = 0.5
[output]
interval = {interval}
fields = ["alpha_water"]
vtk = false
[coupling]
backend = "external"
"""


@pytest.mark.heavy
def test_dam_break_front_against_martin_moyce_and_native(tmp_path: Path) -> None:
    """The native dam-break slab (a = 0.05715 m, 40 cells across a, tank 4.25 a x 2.25 a, no-slip
    walls, open top, CFL 0.5, T <= 3.4) on interFoam, judged by the criterion of the native test
    (``tests/dam_break_criterion.py``: one shift dT in [0, 0.3], shifted error <= 5 %, front speed
    within 7 %, raw error <= 20 %), and code to code: interFoam's shift within 0.1 of native's and
    the two shifted fronts within 5 % of each other at the data times."""
    require_openfoam()
    from tests.dam_break_criterion import FIT_WINDOW, MARTIN_MOYCE_T, front_position, native_front, score

    a, cells = 0.05715, 40
    h = a / cells
    scale = np.sqrt(2.0 * 9.81 / a)
    t_end = 3.4 / scale
    text = DAM_BREAK_SLAB.format(
        lx=repr(float(170 * h)), lz=repr(float(90 * h)), h=repr(float(h)), a=repr(a), col=repr(2.0 * a),
        t_end=repr(float(t_end)),
        interval=repr(float(t_end / 68)),
    )
    run_case(loads_case(text, source="dam_break_slab.toml"), tmp_path / "db")
    with ResultsReader(tmp_path / "db" / "results.h5") as reader:
        t = np.asarray(reader.fluid_time)
        x = np.asarray(reader.fluid_coordinates[0])
        bottom = np.asarray(reader.fluid("alpha_water"))[:, :, :, 0].mean(axis=2)  # floor row, over y
    faces = np.append(x - 0.5 * h, x[-1] + 0.5 * h)
    foam = score(t * scale, np.array([front_position(row, faces) for row in bottom]) / a)
    native_run = native_front(cells, 0.5)
    native = score(native_run["T"], native_run["Z"])
    print(f"interFoam dam break, 40 cells across a: {foam}")
    print(f"native dam break, 40 cells across a: {native}")
    assert not foam.failures(), (foam.failures(), str(foam))
    assert abs(foam.shift - native.shift) <= 0.1, (foam.shift, native.shift)
    times = MARTIN_MOYCE_T[(FIT_WINDOW[0] <= MARTIN_MOYCE_T) & (FIT_WINDOW[1] >= MARTIN_MOYCE_T)]
    z_foam = np.interp(times - foam.shift, t * scale, np.array([front_position(r, faces) for r in bottom]) / a)
    z_native = np.interp(times - native.shift, native_run["T"], native_run["Z"])
    print(f"interFoam against native, both shifted: largest difference {np.max(np.abs(z_foam / z_native - 1.0)):.4f}")
    assert np.max(np.abs(z_foam / z_native - 1.0)) <= 0.05, (z_foam, z_native)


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
    summary = run_case(loads_case(text, source="hydro.toml"), tmp_path / "h")
    assert summary["solver_steps"] == 10
    for t, q in ((0.01, 0.002), (0.02, 0.003)):
        phi = read_field(tmp_path / "h" / "foam" / f"{t:g}" / "phi")
        inflow = -float(np.sum(phi.boundary["x_min"]["value"]))
        assert abs(inflow - q) < 1e-9 * q, (t, inflow, q)


def _solver_pid(case_dir: Path) -> int | None:
    """The pid of the interFoam that runs ``case_dir`` (from /proc, by its own command line)."""
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if argv and argv[0].endswith(b"interFoam") and str(case_dir).encode() in argv:
            return int(proc.name)
    return None


def test_killed_interfoam_leaves_the_frames_written(tmp_path: Path) -> None:
    """issue 16: results.h5 is written frame by frame as output times pass, so a SIGKILL of interFoam
    mid-run ends ``coupler run`` with exit 3 and one line, and results.h5 (closed: plain h5py opens
    it) holds a frame for each time folder OpenFOAM wrote before it died (the last one may be lost
    between its write and its exchange)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import h5py

    require_openfoam()
    run_dir = tmp_path / "killed"
    cmd = [sys.executable, "-m", "coupler", "run", str(CASES / "dam_break.toml"), "--out", str(run_dir),
           "--set", "coupling.backend=external", "--set", "domain.cell_size=0.005", "--set", "time.end=1.0",
           "--set", "output.interval=0.005", "--set", "output.vtk=false"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    case_dir = (run_dir / "foam").resolve()
    deadline = time.monotonic() + 120.0
    written: list[float] = []
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if case_dir.is_dir():
                written = sorted(float(p.name) for p in case_dir.iterdir()
                                 if p.name[0].isdigit() and (p / "U").is_file())
                if len(written) >= 5:
                    break
            time.sleep(0.05)
        assert len(written) >= 5, "OpenFOAM wrote no time folders"
        pid = _solver_pid(case_dir)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    lines = [line for line in err.splitlines() if line.strip()]
    assert proc.returncode == 3, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "interFoam" in lines[0] and "frames up to the failure" in lines[0], lines[0]
    with h5py.File(run_dir / "results.h5", "r") as f:  # closed cleanly: no SWMR flag, no repair needed
        times = np.asarray(f["fluid/time"][...])
    assert times.size >= len(written) - 1 >= 4, (times, written)
    folders = np.array(sorted(float(p.name) for p in case_dir.iterdir() if p.name[0].isdigit()))
    # every frame is an output time OpenFOAM wrote a folder for
    assert np.all(np.min(np.abs(times[:, None] - folders[None, :]), axis=1) < 1e-9), (times, folders)


def test_stopped_interfoam_between_exchanges_is_reported_within_the_timeout(tmp_path: Path) -> None:
    """issue 16: OpenFOAM-only runs exchange once per output interval, so the wait spans many
    solver steps; a solver log that stops growing is silence. SIGSTOP of interFoam mid-interval
    (output interval 1 s: no exchange in sight) ends ``coupler run`` with exit 3 and one line
    within the 3 s timeout (plus start-up and clean-up), and no interFoam is left behind."""
    import os
    import signal
    import subprocess
    import sys
    import time

    require_openfoam()
    run_dir = tmp_path / "stopped"
    cmd = [sys.executable, "-m", "coupler", "run", str(CASES / "dam_break.toml"), "--out", str(run_dir),
           "--set", "coupling.backend=external", "--set", "domain.cell_size=0.005", "--set", "time.end=2.0",
           "--set", "output.interval=1.0", "--set", "output.vtk=false", "--set", "coupling.timeout=3.0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    case_dir = (run_dir / "foam").resolve()
    log = case_dir / "log.interFoam"
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and proc.poll() is None:
            if log.is_file() and log.read_bytes().count(b"\nTime = ") >= 20:
                break
            time.sleep(0.05)
        pid = _solver_pid(case_dir)
        assert pid is not None, "interFoam did not start"
        os.kill(pid, signal.SIGSTOP)
        stopped = time.monotonic()
        out, err = proc.communicate(timeout=60)
        waited = time.monotonic() - stopped
    finally:
        if proc.poll() is None:
            proc.kill()
    lines = [line for line in err.splitlines() if line.strip()]
    assert proc.returncode == 3, err
    assert len(lines) == 1 and "silent for 3 s" in lines[0], err
    assert waited < 3.0 + 10.0, waited
    assert not Path(f"/proc/{pid}").exists() or b"zombie" in Path(f"/proc/{pid}/status").read_bytes().lower()


def test_a_live_solver_may_step_longer_than_the_timeout_between_exchanges(tmp_path: Path) -> None:
    """The other side of the log watch: one output interval of 0.1 s takes interFoam seconds
    of wall time (hundreds of its own steps), longer than ``coupling.timeout = 1``; its growing log
    keeps the wait alive and the run ends normally."""
    require_openfoam()
    case = load_case(CASES / "dam_break.toml", overrides=(
        "coupling.backend=external", "domain.cell_size=0.005", "time.end=0.1", "output.interval=0.1",
        "output.vtk=false", "coupling.timeout=1.0"))
    summary = run_case(case, tmp_path / "live")
    assert summary["steps"] == 1 and summary["frames"] == 2
    assert summary["solver_steps"] > 50
    assert summary["loop_wall_s"] > 1.0  # the one wait outlasted the timeout
