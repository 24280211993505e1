"""The one simulation loop and the coupled step, driven by working fakes of a fluid and a DEM.

The fakes implement the participant interface with trivial physics (a fluid at rest whose reset
takes no momentum; bodies in free fall under gravity and the fluid force), so the orchestrator's
own rules can be checked exactly: the fluid step is a whole number of DEM steps, frames fall on
the output times, a fixed step above a limit is refused with both numbers, the order of the
explicit step, and the buoyancy of the exchange force. The real engines are tested in
tests/integration and tests/validation.
"""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from coupler.case import loads_case
from coupler.coupling.participant import DemParticipant, FluidParticipant, Lattice
from coupler.coupling.solid_map import SolidMap, native_lattices
from coupler.coupling.step import CoupledStep
from coupler.errors import CaseError
from coupler.placement import initial_bodies
from coupler.simulation import Simulation

RHO_F = 1000.0
G = 9.81

CASE = """
name = "fake"
[domain]
upper = [0.08, 0.08, 0.16]
cell_size = 0.005
[fluids.water]
density = 1000.0
viscosity = 1.0e-3
[fluid]
[grains]
density = 2650.0
placement = "explicit"
[[grains.classes]]
name = "sphere"
diameter = 0.04
shape = "sphere"
[[grains.bodies]]
class = "sphere"
position = [0.04, 0.04, 0.1]
[time]
end = 0.01
{time}
[output]
interval = 0.0025
fields = ["velocity", "pressure", "solid_fraction"]
"""


class FakeFluid(FluidParticipant):
    """Still fluid on the cell-centre lattice: the reset takes no momentum; records every call."""

    engine = "fake"

    def __init__(self, limit: float = 1e-3) -> None:
        self.limit = limit
        self.calls: list[tuple[str, float]] = []
        self.written: dict[str, dict[str, np.ndarray]] = {}

    def initialize(self, case) -> None:
        lo = np.asarray(case.domain.lower, dtype=float)
        h = np.asarray(case.domain.cell_size, dtype=float)
        self.lattice = Lattice(lo + 0.5 * h, h, tuple(case.domain.shape))
        self.time = 0.0

    def lattices(self):
        return {"cell": self.lattice}

    def cell_lattice(self):
        return self.lattice

    def advance(self, dt):
        self.calls.append(("fluid", dt))
        self.time += dt
        return self.time

    def write(self, name, values):
        self.check_name(name, writing=True)
        self.calls.append((f"write {name}", self.time))
        self.written[name] = values

    def read(self, name):
        self.check_name(name)
        shape = self.lattice.shape
        if name == "reset_force":
            return {"cell": np.zeros((*shape, 3))}
        if name == "fluid_density":
            return {"cell": np.full(shape, RHO_F)}
        if name == "cell_velocity":
            return np.zeros((*shape, 3))
        return np.ones(shape) if name == "alpha_water" else np.zeros(shape)

    def stable_dt(self):
        return self.limit

    def get_state(self):
        return {"time": self.time}

    def set_state(self, state):
        self.time = state["time"]


class FakeDem(DemParticipant):
    """Rigid bodies in free fall (semi-implicit Euler) with a fixed DEM step ``h``."""

    engine = "fakedem"

    def __init__(self, h: float = 2e-4) -> None:
        self.h = h
        self.advances: list[float] = []
        self.loads_at_advance: list[np.ndarray] = []

    def initialize(self, case):
        init = initial_bodies(case)
        self.init = init
        self.n_bodies = init.count
        self.x = init.position.copy()
        self.v = init.velocity.copy()
        self.force = np.zeros((self.n_bodies, 3))
        self.g = np.asarray(case.domain.gravity, dtype=float)
        self.time = 0.0

    def substep_dt(self):
        return self.h

    def set_substep_dt(self, dt):
        assert dt <= self.h
        self.h = dt

    def advance(self, dt):
        n = dt / self.h
        self.advances.append(n)
        self.loads_at_advance.append(self.force.copy())
        for _ in range(int(round(n))):
            self.v += self.h * (self.g + self.force / self.init.mass[:, None])
            self.x += self.h * self.v
        self.time += dt
        return self.time

    def read(self, name):
        self.check_name(name)
        n = self.n_bodies
        t = self.init.templates
        if name == "position":
            return self.x.copy()
        if name == "velocity":
            return self.v.copy()
        if name == "quaternion":
            return np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        if name in ("omega", "contact_force"):
            return np.zeros((n, 3))
        if name == "mass":
            return self.init.mass.copy()
        if name == "inertia":
            return np.array([t[k].principal_moments for k in self.init.class_index])
        if name == "exit_time":
            return np.full(n, np.inf)
        if name == "active":
            return np.ones(n, dtype=bool)
        if name == "sphere_position":
            return np.concatenate([self.x[b] + t[k].spheres_body.centres for b, k in enumerate(self.init.class_index)])
        if name == "sphere_radius":
            return np.concatenate([t[k].spheres_body.radii for k in self.init.class_index])
        if name == "sphere_body":
            index = self.init.class_index
            return np.concatenate([np.full(len(t[k].spheres_body.radii), b) for b, k in enumerate(index)])
        if name == "contacts":
            return np.zeros((0, 2), np.int64), np.zeros((0, 3)), np.zeros((0, 3))
        raise KeyError(name)

    def write(self, name, values):
        self.check_name(name, writing=True)
        if name == "fluid_force":
            self.force = np.asarray(values, dtype=float).copy()

    def get_state(self):
        return {"x": self.x.copy(), "v": self.v.copy(), "time": self.time}

    def set_state(self, state):
        self.x, self.v, self.time = state["x"].copy(), state["v"].copy(), state["time"]


def run_fake(tmp_path, time_keys: str = "", limit: float = 1e-3, h: float = 2e-4):
    case = loads_case(CASE.format(time=time_keys))
    fluid, dem = FakeFluid(limit), FakeDem(h)
    summary = Simulation(case, tmp_path, fluid=fluid, dem=dem, progress=False).run()
    return case, fluid, dem, summary


def test_the_coupled_step_is_a_whole_number_of_dem_steps_and_frames_fall_on_output_times(tmp_path):
    # DEM step 3e-4 s shortened to 2.5e-3 / 9 s (a whole number per output interval); fluid limit
    # 1e-3 s: k = 3 DEM steps per fluid step, fewer where an output time comes first
    case, fluid, dem, summary = run_fake(tmp_path, h=3e-4)
    assert dem.h == pytest.approx(0.0025 / 9, rel=1e-12)
    ks = np.array(dem.advances)
    assert np.all(np.abs(ks - np.round(ks)) < 1e-9), ks
    assert ks.max() == pytest.approx(3.0) and ks.min() >= 1.0 - 1e-9
    with h5py.File(tmp_path / "results.h5", "r") as f:
        times = f["time"][...]
        assert f.attrs["backend"] == "fake+fakedem"
        assert f["fluid/time"].shape[0] == len(times)
    # frames on the output times
    np.testing.assert_allclose(times, [0.0, 0.0025, 0.005, 0.0075, 0.01], rtol=0, atol=1e-15)
    assert summary["steps"] == len(ks)


def test_the_explicit_order_fluid_then_loads_then_dem_then_solid(tmp_path):
    case = loads_case(CASE.format(time=""))
    fluid, dem = FakeFluid(), FakeDem()
    fluid.initialize(case)
    dem.initialize(case)
    step = CoupledStep(case, fluid, dem)
    fluid.calls.clear()
    step.step(1e-3)
    names = [c[0] for c in fluid.calls]
    solid = ("solid_fraction", "solid_velocity", "solid_density", "solid_limit")
    assert names[0] == "fluid" and set(names[1:]) == {f"write {n}" for n in solid}
    # the DEM saw the fluid force of this step (the buoyancy), not the zero it started with
    assert dem.loads_at_advance[0][0, 2] > 0.0


def test_exchange_force_of_a_grain_at_rest_in_still_fluid_is_its_buoyancy(tmp_path):
    """No reset momentum, no acceleration: F = -g sum alpha rho_f V = rho_f g V_alpha (upwards)."""
    case = loads_case(CASE.format(time=""))
    fluid, dem = FakeFluid(), FakeDem()
    fluid.initialize(case)
    dem.initialize(case)
    step = CoupledStep(case, fluid, dem)
    step.step(1e-4)
    volume = float(step.map.body_volume()[0])
    # the sampled volume (its accuracy is tested in tests/unit/test_solid_fraction.py)
    assert 0.9 < volume / (math.pi / 6 * 0.04**3) < 1.1
    assert step.fluid_force[0, 2] == pytest.approx(RHO_F * G * volume, rel=1e-12)
    assert abs(step.fluid_force[0, 0]) < 1e-12 * RHO_F * G * volume


def test_a_fixed_fluid_step_above_the_limit_is_refused_with_both_numbers(tmp_path):
    with pytest.raises(CaseError, match=r"time.dt: the fixed step 0.002 s exceeds the stable limit 0.001 s"):
        run_fake(tmp_path, "dt = 0.002")
    assert not (tmp_path / "results.h5").exists()


def test_dem_substeps_fix_the_ratio_and_are_checked_against_the_fluid_limit(tmp_path):
    _, _, dem, _ = run_fake(tmp_path / "ok", "dem_substeps = 2", h=2.5e-4)
    assert set(np.round(dem.advances, 9)) == {2.0}
    with pytest.raises(CaseError, match=r"time.dem_substeps: 8 DEM steps of 0.00025 s = 0.002 s exceed"):
        run_fake(tmp_path / "refused", "dem_substeps = 8", h=2.5e-4)
    assert not (tmp_path / "refused" / "results.h5").exists()  # refused before anything was written


def test_solid_fraction_on_a_collocated_lattice_equals_the_native_cell_centres():
    """The external path maps poses onto OpenFOAM's cell centres with the same kernels as native."""
    case = loads_case(CASE.format(time=""))
    init = initial_bodies(case)
    dem = FakeDem()
    dem.initialize(case)
    lo, shape, h = case.domain.lower, tuple(case.domain.shape), case.domain.cell_size
    native = SolidMap(native_lattices(lo, shape, h, (False,) * 3), dem.read("sphere_radius"),
                      dem.read("sphere_body"), np.full(init.count, 2650.0))
    cell = Lattice(np.asarray(lo) + 0.5 * np.asarray(h), np.asarray(h, dtype=float), shape)
    external = SolidMap({"cell": cell}, dem.read("sphere_radius"), dem.read("sphere_body"), np.full(init.count, 2650.0))
    for m in (native, external):
        m.update(dem.read("sphere_position") + np.array([0.0013, -0.0007, 0.0021]))
    assert np.abs(native.alpha["ccc"] - external.alpha["cell"]).max() <= 1e-12
    assert native.alpha["ccc"].sum() > 0.0


class NanFluid(FakeFluid):
    """A fluid engine whose velocity turns NaN after ``t_bad`` (as a blown-up OpenFOAM would send it)."""

    def __init__(self, t_bad: float) -> None:
        super().__init__()
        self.t_bad = t_bad

    def read(self, name):
        values = super().read(name)
        if name == "cell_velocity" and self.time > self.t_bad:
            values = values.copy()
            values[1, 2, 3, 0] = np.nan
        return values


class InfDem(FakeDem):
    """A DEM engine whose positions turn inf after ``t_bad`` (as LIGGGHTS's would after a blow-up)."""

    def __init__(self, t_bad: float) -> None:
        super().__init__()
        self.t_bad = t_bad

    def read(self, name):
        values = super().read(name)
        if name == "position" and self.time > self.t_bad:
            values = values.copy()
            values[0, 2] = np.inf
        return values


@pytest.mark.parametrize("bad", ["fluid", "dem"])
def test_non_finite_state_of_any_engine_ends_the_run_and_keeps_the_frames(tmp_path, bad):
    """Whatever the engine, one line naming the quantity and the time: a fluid state by the loop's
    check at output times (with the step), a grain position already by the coupled step (the
    solid map turns it into a non-finite fluid force); the frames before stay in results.h5 and
    no summary says ok."""
    from coupler.errors import CouplerError

    case = loads_case(CASE.format(time=""))
    fluid = NanFluid(0.004) if bad == "fluid" else FakeFluid()
    dem = InfDem(0.004) if bad == "dem" else FakeDem()
    with pytest.raises(CouplerError) as info:
        Simulation(case, tmp_path, fluid=fluid, dem=dem, progress=False).run()
    message = str(info.value)
    assert "\n" not in message
    if bad == "fluid":
        assert message.startswith("non-finite fluid velocity at t = 0.005 s (step ")
    else:  # inf after 0.004 s: the first step past it
        assert message.startswith("coupled run: the fluid force became NaN/inf at t = 0.00")
        assert "2 frames up to the failure" in message
    with h5py.File(tmp_path / "results.h5", "r") as f:  # closed on the way out: plain h5py
        np.testing.assert_allclose(f["time"][...], [0.0, 0.0025], rtol=0, atol=1e-15)
        assert np.isfinite(f["bodies/position"][...]).all()
    assert not (tmp_path / "summary.json").exists()


def test_a_stop_condition_ends_the_run_early_with_a_last_frame(tmp_path):
    """``stop`` is asked after every step; the run ends at the first True with a frame at that time."""
    case = loads_case(CASE.format(time=""))
    fluid, dem = FakeFluid(), FakeDem()
    asked = []

    def stop(sim):
        asked.append(sim.time)
        return sim.time >= 0.0061

    summary = Simulation(case, tmp_path, fluid=fluid, dem=dem, progress=False, stop=stop).run()
    with h5py.File(tmp_path / "results.h5", "r") as f:
        times = f["time"][...]
    assert len(asked) == summary["steps"]  # once per step
    assert asked[-1] >= 0.0061 and all(t < 0.0061 for t in asked[:-1])
    # the frames on the output times before the stop, then one at the stop (not past it)
    np.testing.assert_allclose(times[:-1], [0.0, 0.0025, 0.005], rtol=0, atol=1e-15)
    assert times[-1] == pytest.approx(asked[-1], abs=1e-15) and times[-1] < 0.0075
