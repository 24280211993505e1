"""OpenFOAM as a fluid participant (``coupler.foam.participant``), with the real OpenFOAM v1912.

- a held sphere in still water, interFoam with a free surface above it and pimpleFoam: the
  exchange force ``sum(reset_force) - g sum(alpha rho_f V)`` and the stress form
  ``sum(alpha f V)`` equal the buoyancy ``rho_f g V`` within 1 %, with the limit and the blend;
- the step the orchestrator sets (``Time::setDeltaT`` from the solid message) is the step taken;
- the lattice order: what is written in (i, j, k) order reaches the cell at that lattice point;
- a sphere towed at constant speed through still liquid: its drag within 5 % of the native
  fluid's at the same resolution (the solid reaches the pressure equation);
- 2 MPI ranks give the reset force of 1 rank;
- a killed (SIGKILL) or stopped (SIGSTOP) solver is one line within the timeout;
- a checkpoint (get_state / set_state) continues as the run that was not interrupted.
"""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from coupler.case import Case, loads_case
from coupler.coupling.participant import Lattice
from coupler.errors import ExternalCodeError
from coupler.foam.exchange import FoamGeometry
from coupler.foam.fields import read_field
from coupler.foam.participant import LATTICE_TOLERANCE, FoamParticipant, _lattice_order, box_lattice
from coupler.foam.setup import plugin_library_path
from tests.integration.foam_box_case import require_openfoam

pytestmark = pytest.mark.openfoam

RHO_WATER = 998.2  # kg/m3, the case default
G = 9.81  # m/s2
RADIUS = 0.02  # m: 8 cells per diameter at 5 mm cells
CENTRE = (0.04, 0.04, 0.04)  # m


@pytest.fixture(scope="module")
def plugin() -> Path:
    require_openfoam()
    return plugin_library_path()


def _case(*, free_surface: bool, ranks: int = 1, reset: str = "limit", timeout: float = 20.0,
          transport: str = "unix", extra: str = "") -> Case:
    """A closed 0.08 x 0.08 x 0.12 m box of 5 mm cells (16 x 16 x 24), water to 0.09 m or full."""
    fluid = 'free_surface = true\nwater_depth = 0.09\n' if free_surface else ""
    return loads_case(f"""
name = "held_sphere"
[domain]
lower = [0.0, 0.0, 0.0]
upper = [0.08, 0.08, 0.12]
cell_size = 0.005
[fluid]
{fluid}pressure_tolerance = 1e-9
[time]
end = 1.0
cfl = 0.5
[coupling]
fluid = "openfoam"
ranks = {ranks}
reset = "{reset}"
timeout = {timeout}
transport = "{transport}"
{extra}
""")


def _union_fraction(lattice: Lattice, centres: np.ndarray, radii: np.ndarray, n_sub: int = 10) -> np.ndarray:
    """alpha of a union of spheres on the lattice by n_sub^3 midpoint samples per cell (independent of
    the plugin and of the native kernels): a point counts once however many spheres cover it.

    At 8 cells per diameter, 10^3 samples put the sampled volume of a sphere within 0.1 % of
    4/3 pi r^3 (checked in the test), well inside the 1 % of the buoyancy tolerance.
    """
    centres = np.atleast_2d(centres)
    lo = (centres - radii[:, None]).min(axis=0)
    hi = (centres + radii[:, None]).max(axis=0)
    near = [np.flatnonzero((lattice.axis(a) > lo[a] - lattice.spacing[a])
                           & (lattice.axis(a) < hi[a] + lattice.spacing[a])) for a in range(3)]
    offsets = (np.arange(n_sub) + 0.5) / n_sub - 0.5
    sub = np.stack(np.meshgrid(offsets, offsets, offsets, indexing="ij"), axis=-1).reshape(-1, 3) * lattice.spacing
    ii, jj, kk = np.meshgrid(*near, indexing="ij")
    cells = np.stack([ii.ravel(), jj.ravel(), kk.ravel()], axis=1)
    points = (lattice.origin + cells * lattice.spacing)[:, None, :] + sub[None, :, :]
    inside = np.zeros(points.shape[:2], dtype=bool)
    for c, r in zip(centres, radii, strict=True):
        inside |= np.sum((points - c) ** 2, axis=2) < r * r
    alpha = np.zeros(lattice.shape)
    alpha[cells[:, 0], cells[:, 1], cells[:, 2]] = inside.mean(axis=1)
    return alpha


def _sphere_fraction(lattice: Lattice, centre: tuple[float, float, float], radius: float) -> np.ndarray:
    return _union_fraction(lattice, np.array([centre]), np.array([radius]))


def _hold_sphere(fluid: FoamParticipant) -> np.ndarray:
    lattice = fluid.cell_lattice()
    alpha = _sphere_fraction(lattice, CENTRE, RADIUS)
    fluid.write("solid_fraction", {"cell": alpha})
    fluid.write("solid_velocity", {"cell": np.zeros(lattice.shape + (3,))})
    fluid.write("solid_density", {"cell": np.where(alpha > 0, 2650.0, 0.0)})
    return alpha


@pytest.mark.parametrize("reset_mode", ["limit", "blend"])
@pytest.mark.parametrize("shape", ["sphere", "thesis_clump"])
@pytest.mark.parametrize("free_surface", [True, False], ids=["interFoam", "pimpleFoam"])
def test_held_grain_in_still_water_feels_its_buoyancy(plugin: Path, tmp_path: Path, free_surface: bool,
                                                      shape: str, reset_mode: str) -> None:
    """A held 40 mm sphere, or the thesis's 40 mm clump (9 spheres), in still water, 5 steps.

    Both forcings of the momentum matrix: the rows of the covered cells set to ``Us`` (limit) and
    relaxed towards it with the weight of Eq. (A.3.70) (blend).
    """
    from coupler.grains import thesis_classes

    case = _case(free_surface=free_surface, reset=reset_mode)
    if shape == "sphere":
        centres, radii = np.array([CENTRE]), np.array([RADIUS])
        volume = 4.0 / 3.0 * math.pi * RADIUS**3
    else:
        grain = thesis_classes()[0].grain  # D = 40 mm, body frame: centre of mass at the origin
        assert grain.bounding_radius < 0.035  # inside the box and 0.02 m below the surface
        centres, radii = grain.centres + np.array([0.04, 0.04, 0.045]), grain.radii
        volume = grain.volume  # the union's own quadrature (coupler.grains)
    with FoamParticipant(tmp_path, plugin=plugin) as fluid:
        fluid.initialize(case)
        assert fluid.foam_case is not None
        assert fluid.foam_case.solver == ("interFoam" if free_surface else "pimpleFoam")
        lattice = fluid.cell_lattice()
        alpha = _union_fraction(lattice, centres, radii)
        fluid.write("solid_fraction", {"cell": alpha})
        fluid.write("solid_velocity", {"cell": np.zeros(lattice.shape + (3,))})
        fluid.write("solid_density", {"cell": np.where(alpha > 0, 2650.0, 0.0)})
        sampled = float(alpha.sum()) * lattice.cell_volume
        assert abs(sampled / volume - 1.0) < 2e-3  # the sampling's own error (docstring)
        g = np.array(case.domain.gravity)
        for _ in range(5):
            fluid.advance(1e-3)
        reset = fluid.read("reset_force")["cell"]
        rho = fluid.read("fluid_density")["cell"]
        f = fluid.read("force_density")["cell"]
        V = lattice.cell_volume
        exchange = reset.reshape(-1, 3).sum(axis=0) - g * float(np.sum(alpha * rho) * V)
        stress = np.sum((alpha * V)[..., None] * f, axis=(0, 1, 2))
        buoyancy = RHO_WATER * G * volume
        print(f"\n{fluid.foam_case.solver} {shape} {reset_mode}: exchange force {exchange} N (/ rho_f g V = "
              f"{exchange[2] / buoyancy:.5f}), stress form {stress} N ({stress[2] / buoyancy:.5f})")
        # 1 %: the acceptance criterion; the sampled volume contributes at most 0.2 % of it
        assert abs(exchange[2] / buoyancy - 1.0) < 0.01
        assert np.max(np.abs(exchange[:2])) < 0.01 * buoyancy
        assert abs(stress[2] / buoyancy - 1.0) < 0.01
        # the fluid density the reset used is the water's in the (submerged) grain
        assert np.allclose(rho[alpha > 0], RHO_WATER, rtol=1e-6, atol=0.0)


@pytest.mark.parametrize("transport", ["unix", "tcp", "file"])
def test_the_orchestrator_sets_every_step(plugin: Path, tmp_path: Path, transport: str) -> None:
    case = _case(free_surface=True, transport=transport)
    with FoamParticipant(tmp_path, plugin=plugin) as fluid:
        fluid.initialize(case)
        _hold_sphere(fluid)
        expected = 0.0
        for dt in (1e-3, 2.5e-4, 7.3e-4):
            t = fluid.advance(dt)
            expected += dt
            assert fluid.state is not None and fluid.state.delta_t == dt  # the step taken is the one asked
            assert t == expected  # the same float sum as OpenFOAM's Time::operator++
        assert fluid.time == pytest.approx(1.98e-3, rel=1e-15, abs=0.0)
        # the Courant limit of the native rule: cfl / max(sum |u_a| / h_a), capped by sqrt(h / g)
        u = fluid.read("cell_velocity")
        rate = float(np.max(np.abs(u) @ (1.0 / fluid.cell_lattice().spacing)))
        limits = [math.sqrt(0.005 / G)] + ([1.0 / rate] if rate > 0 else [])
        assert fluid.stable_dt() == pytest.approx(0.5 * min(limits), rel=1e-12)


def test_lattice_order_round_trip(plugin: Path, tmp_path: Path) -> None:
    case = _case(free_surface=False)
    with FoamParticipant(tmp_path, plugin=plugin) as fluid:
        fluid.initialize(case)
        lattice = fluid.cell_lattice()
        assert fluid.lattices()["cell"] is lattice
        assert lattice.shape == (16, 16, 24) and lattice.component is None
        assert lattice.order is not None and fluid.geometry is not None
        # the lattice point of each OpenFOAM cell is that cell's centre, as OpenFOAM sent it
        ijk = np.stack(np.unravel_index(lattice.order, lattice.shape), axis=1)
        points = lattice.origin + ijk * lattice.spacing
        assert np.max(np.abs(points - fluid.geometry.centres) / lattice.spacing) <= LATTICE_TOLERANCE
        # a solid velocity that encodes (i, j, k), limit reset in a block: the cells read it back
        i, j, k = np.meshgrid(*(np.arange(n) for n in lattice.shape), indexing="ij")
        pattern = np.stack([i, j, k], axis=-1) * 1e-3
        block = (np.abs(i - 8) < 4) & (np.abs(j - 8) < 4) & (np.abs(k - 6) < 4)
        fluid.write("solid_fraction", {"cell": block.astype(float)})
        fluid.write("solid_velocity", {"cell": pattern})
        fluid.advance(1e-4)
        u = fluid.read("cell_velocity")
        assert u.shape == lattice.shape + (3,)
        assert np.max(np.abs(u[block] - pattern[block])) <= 1e-12
        # and OpenFOAM's own field file holds, cell by cell, the fraction written at its centre
        state = fluid.get_state()
        written = read_field(fluid.foam_case.path / state["time_folder"] / "alpha.solid")  # type: ignore[union-attr]
        foam_alpha = written.internal_values(lattice.size)
        assert np.array_equal(foam_alpha, block.reshape(-1)[lattice.order].astype(float))


def test_a_mesh_off_the_lattice_is_refused() -> None:
    case = _case(free_surface=False)
    lattice = box_lattice(case)
    ijk = np.stack(np.unravel_index(np.arange(lattice.size), lattice.shape), axis=1)
    centres = lattice.origin + ijk * lattice.spacing
    volumes = np.full(lattice.size, lattice.cell_volume)
    good = FoamGeometry(centres=centres, volumes=volumes, n_ranks=1, field_widths={}, pids=(0,))
    assert np.array_equal(_lattice_order(lattice, good, "box"), np.arange(lattice.size))
    shifted = centres.copy()
    shifted[7, 0] += 1e-6 * lattice.spacing[0]  # 1e-6 of a cell: far above the 1e-9 tolerance
    with pytest.raises(ExternalCodeError, match="not the case's box lattice"):
        _lattice_order(lattice, FoamGeometry(centres=shifted, volumes=volumes, n_ranks=1, field_widths={},
                                             pids=(0,)), "box")
    twice = centres.copy()
    twice[1] = twice[0]
    with pytest.raises(ExternalCodeError, match="share one lattice location"):
        _lattice_order(lattice, FoamGeometry(centres=twice, volumes=volumes, n_ranks=1, field_widths={},
                                             pids=(0,)), "box")


TOWED_D, TOWED_U, TOWED_NU = 0.02, 0.05, 1.0e-4  # m, m/s, m2/s: Re = U D / nu = 10
TOWED_CASE = f"""
name = "towed_sphere"
[domain]
upper = [{6 * TOWED_D}, {3 * TOWED_D}, {3 * TOWED_D}]
cell_size = {TOWED_D / 8}
[fluids.water]
density = 1000.0
viscosity = {TOWED_NU}
[fluid]
[grains]
density = 2650.0
placement = "explicit"
[[grains.classes]]
name = "ball"
diameter = {TOWED_D}
shape = "sphere"
[[grains.bodies]]
class = "ball"
position = [{1.5 * TOWED_D}, {1.5 * TOWED_D}, {1.5 * TOWED_D}]
[time]
end = 1.0
cfl = 0.5
[coupling]
timeout = 60.0
"""


def _towed_force(fluid: Any, steps: int, dt: float) -> np.ndarray:
    """Exchange force (N) per step on a sphere towed at TOWED_U along x from the first step."""
    from coupler.coupling.step import CoupledStep
    from coupler.native.participants import NativeDem
    from coupler.native.simulation import RigidBodies

    class Towed(RigidBodies):
        def _step(self, dt: float) -> None:
            self.position += dt * self.velocity

    case = loads_case(TOWED_CASE)
    bodies = Towed.from_case(case)
    bodies.velocity[:] = (TOWED_U, 0.0, 0.0)
    dem = NativeDem(bodies)
    dem.initialize(case)
    fluid.initialize(case)
    forces = []
    try:
        step = CoupledStep(case, fluid, dem)
        for _ in range(steps):
            step.step(dt)
            forces.append(step.fluid_force[0].copy())
    finally:
        fluid.finalize()
    return np.array(forces)


def test_towed_grain_drag_matches_the_native_fluid(plugin: Path, tmp_path: Path) -> None:
    """A sphere (D/dx = 8) towed at constant speed through still liquid (Re = 10): the drag of the
    exchange force on OpenFOAM against the native fluid at the same resolution and step.

    The solid must reach the pressure equation (the fvOption forces the momentum matrix, so HbyA
    is ``Us`` in the grain): with the former reset of the corrected U only, the flux passed
    through the grain and the drag was 0.70 of the native (0.00198 against 0.00284 N); with the
    matrix forced it is 1.03 (0.00293 N).
    """
    from coupler.native.participants import NativeFluid

    dt = 0.004  # s: CFL 0.08, 0.4 of the native's viscous limit dx^2 / (6 nu)
    steps = int(round(TOWED_D / TOWED_U / dt))  # one diameter of travel
    native = _towed_force(NativeFluid(), steps, dt)
    foam = _towed_force(FoamParticipant(tmp_path, plugin=plugin), steps, dt)
    # the mean over the second half: a staircase cell entering or leaving the grain moves one
    # step's force by up to 30 %, the mean over 50 steps by far less
    drag_native = float(native[steps // 2:, 0].mean())
    drag_foam = float(foam[steps // 2:, 0].mean())
    volume = math.pi / 6.0 * TOWED_D**3
    buoyancy = 1000.0 * G * volume
    print(f"\ntowed sphere drag: native {drag_native:.5g} N, OpenFOAM {drag_foam:.5g} N, "
          f"ratio {drag_foam / drag_native:.4f}; lift/buoyancy {foam[steps // 2:, 2].mean() / buoyancy:.5f}")
    assert drag_native < 0.0 and drag_foam < 0.0
    # 5 %: the collocated cells (Rhie-Chow, forced where a cell has alpha > 0) and the native's
    # staggered faces are two discretizations of the same forcing; measured 3 %, the former
    # scheme's 30 % deficit is six times outside
    assert abs(drag_foam / drag_native - 1.0) <= 0.05
    # the vertical force is the buoyancy alone, as in still water
    assert abs(foam[steps // 2:, 2].mean() / buoyancy - 1.0) < 0.01


def _moving_sphere_reset_force(plugin: Path, folder: Path, ranks: int) -> np.ndarray:
    case = _case(free_surface=True, ranks=ranks, reset="blend")
    with FoamParticipant(folder, plugin=plugin) as fluid:
        fluid.initialize(case)
        lattice = fluid.cell_lattice()
        alpha = _sphere_fraction(lattice, CENTRE, RADIUS)
        us = np.zeros(lattice.shape + (3,))
        us[alpha > 0] = (0.05, 0.0, 0.01)
        fluid.write("solid_fraction", {"cell": alpha})
        fluid.write("solid_velocity", {"cell": us})
        sums = []
        for _ in range(3):
            fluid.advance(1e-3)
            sums.append(fluid.read("reset_force")["cell"].reshape(-1, 3).sum(axis=0))
    return np.array(sums)


def test_two_ranks_give_the_reset_force_of_one(plugin: Path, tmp_path: Path) -> None:
    serial = _moving_sphere_reset_force(plugin, tmp_path / "serial", 1)
    parallel = _moving_sphere_reset_force(plugin, tmp_path / "parallel", 2)
    print(f"\nreset force, 1 rank: {serial[-1]} N, 2 ranks: {parallel[-1]} N")
    # the sphere moving through still water takes momentum out: rho_f (0 - u_s) V / dt order of magnitude
    assert np.all(serial[:, 0] < 0)
    # 1e-3 of the largest component: the ranks' GAMG solves stop at the same tolerance (1e-9 Pa
    # absolute, relTol 0.01 on the non-final correctors) from different iterates, as the
    # serial/parallel agreement of tests/integration/test_foam_cases.py
    scale = float(np.max(np.abs(serial)))
    assert np.max(np.abs(parallel - serial)) <= 1e-3 * scale


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGSTOP], ids=["SIGKILL", "SIGSTOP"])
def test_a_dead_or_silent_solver_is_one_line_within_the_timeout(plugin: Path, tmp_path: Path,
                                                                 how: signal.Signals) -> None:
    timeout = 3.0
    case = _case(free_surface=False, timeout=timeout)
    fluid = FoamParticipant(tmp_path, plugin=plugin)
    try:
        fluid.initialize(case)
        _hold_sphere(fluid)
        fluid.advance(1e-3)
        assert fluid.geometry is not None
        os.kill(fluid.geometry.pids[0], how)
        started = time.monotonic()
        with pytest.raises(ExternalCodeError) as info:
            fluid.advance(1e-3)
        elapsed = time.monotonic() - started
    finally:
        fluid.finalize()
    message = str(info.value)
    print(f"\n{how.name}: {elapsed:.2f} s: {message}")
    assert "\n" not in message
    # the stop is noticed by the 0.2 s polls of the exchange; the silence after the timeout
    assert elapsed < (1.0 if how == signal.SIGKILL else timeout + 1.0)
    assert ("SIGKILL" in message and "log" in message) if how == signal.SIGKILL else "silent" in message
    assert fluid._process is None  # finalize reaped the process group
    with pytest.raises(ProcessLookupError):
        os.kill(fluid.geometry.pids[0], 0)
    fluid.finalize()  # idempotent


@pytest.mark.parametrize("ranks", [1, 2])
def test_checkpoint_continues_as_the_uninterrupted_run(plugin: Path, tmp_path: Path, ranks: int) -> None:
    case = _case(free_surface=True, ranks=ranks, reset="blend")
    with FoamParticipant(tmp_path, plugin=plugin) as fluid:
        fluid.initialize(case)
        lattice = fluid.cell_lattice()
        alpha = _sphere_fraction(lattice, CENTRE, RADIUS)
        us = np.zeros(lattice.shape + (3,))
        us[alpha > 0] = (0.05, 0.0, 0.0)
        fluid.write("solid_fraction", {"cell": alpha})
        fluid.write("solid_velocity", {"cell": us})
        for _ in range(2):
            fluid.advance(1e-3)
        saved = fluid.get_state()
        assert saved["time"] == fluid.time
        first = []
        for dt in (1e-3, 5e-4):
            fluid.advance(dt)
            first.append((fluid.read("cell_velocity"), fluid.read("pressure"), fluid.read("reset_force")["cell"]))
        fluid.set_state(saved)
        assert fluid.time == saved["time"]
        again = []
        for dt in (1e-3, 5e-4):
            fluid.advance(dt)
            again.append((fluid.read("cell_velocity"), fluid.read("pressure"), fluid.read("reset_force")["cell"]))
    # a resumed run: a new participant in the same folder (initialize rewrites the case) and the
    # state through pickle, as the loop's checkpoint files carry it
    import pickle

    with FoamParticipant(tmp_path, plugin=plugin) as fresh:
        fresh.initialize(case)
        fresh.set_state(pickle.loads(pickle.dumps(saved)))
        resumed = []
        for dt in (1e-3, 5e-4):
            fresh.advance(dt)
            resumed.append((fresh.read("cell_velocity"), fresh.read("pressure"), fresh.read("reset_force")["cell"]))
    for (u1, p1, r1), (u2, p2, r2) in [*zip(first, again, strict=True), *zip(first, resumed, strict=True)]:
        du = np.max(np.abs(u1 - u2))
        dp = np.max(np.abs(p1 - p2))
        dr = np.max(np.abs(r1 - r2))
        print(f"\nranks {ranks}: restart differs by |U| {du:.3g} m/s, p {dp:.3g} Pa, reset force {dr:.3g} N")
        # The time folder is binary (bit-exact) and holds all of the solver's state (U, p_rgh,
        # alpha.water, phi, alphaPhi0): the restart repeats the same arithmetic, so nothing but
        # round-off may differ: 1e-12 of the largest velocity, pressure and force
        assert du <= 1e-12 * np.max(np.abs(u1))
        assert dp <= 1e-12 * np.max(np.abs(p1))
        assert dr <= 1e-12 * np.max(np.abs(r1))


def test_an_openfoam_fatal_error_is_one_line_with_the_log(plugin: Path, tmp_path: Path) -> None:
    """A malformed solid message (3 bytes) makes the plugin end OpenFOAM with a FatalError; coupler
    reports it as one line that quotes OpenFOAM's message and names the log."""
    from coupler.foam import exchange as wire

    case = _case(free_surface=False, timeout=10.0)
    with FoamParticipant(tmp_path, plugin=plugin) as fluid:
        fluid.initialize(case)
        fluid.advance(1e-3)
        assert fluid._exchange is not None
        for rank in fluid._exchange._ranks:
            fluid._exchange._send_message(rank, wire.SOLID, [b"xyz"])
        started = time.monotonic()
        with pytest.raises(ExternalCodeError) as info:
            fluid.state = None
            fluid._exchange.receive()
        elapsed = time.monotonic() - started
    message = str(info.value)
    print(f"\n{elapsed:.2f} s: {message}")
    assert "\n" not in message and elapsed < 10.0
    assert "does not hold a solid" in message and f"log {tmp_path / 'foam' / 'log.pimpleFoam'}" in message


def test_fluid_only_participant_keeps_the_staircase_bed(plugin: Path, tmp_path: Path) -> None:
    """coupled=False: the flat bed below 0.02 m is cut out of the mesh (a staircase of whole cells); the
    lattice still spans the box, its ``order`` names the cells above the bed, and those below read 0."""
    case = _case(free_surface=True, extra='[bed]\ntype = "flat"\nelevation = 0.02\n')
    with FoamParticipant(tmp_path, plugin=plugin, coupled=False) as fluid:
        fluid.initialize(case)
        lattice = fluid.cell_lattice()
        assert lattice.order is not None
        z = lattice.axis(2)[np.unravel_index(lattice.order, lattice.shape)[2]]
        assert np.all(z > 0.02) and lattice.order.size == 16 * 16 * 20  # 4 of 24 layers are bed
        for dt in (1e-3, 1e-3):
            fluid.advance(dt)
        assert fluid.time == 2e-3
        p = fluid.read("pressure")
        water = fluid.read("alpha_water")
        assert np.all(p[:, :, :4] == 0.0) and np.all(water[:, :, :4] == 0.0)
        # hydrostatic below the surface (0.09 m): p rises by rho g dz per layer, to 2 % (the first
        # steps' pressure waves in the 5 mm layers are small against rho g dz = 49 Pa)
        column = p[8, 8, 4:16]
        assert np.allclose(-np.diff(column), RHO_WATER * G * 0.005, rtol=0.02)
        assert fluid.read("reset_force")["cell"].shape == lattice.shape + (3,)
        assert "forceDensity" not in fluid.state.fields  # type: ignore[union-attr]
