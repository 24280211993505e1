"""Native DEM runs of the shipped cases (a few steps) and refusal of bad input."""

from pathlib import Path

import numpy as np
import pytest

from coupler.case import load_case, loads_case
from coupler.errors import CaseError
from coupler.native.dem import ContactLaw, DemModel
from coupler.native.dem.run import run_dem
from coupler.results import ResultsReader

CASES = Path(__file__).resolve().parents[2] / "cases"


def test_collision_pair_runs_and_writes_results(tmp_path):
    case = load_case(CASES / "collision_pair.toml", ["time.end=0.002"])
    summary = run_dem(case, tmp_path)
    assert summary["bodies"] == 2
    assert summary["frames"] == 41
    with ResultsReader(tmp_path / "results.h5") as r:
        t = r.time
        assert len(t) == 41
        pos = r.bodies("position")
        assert pos.shape == (41, 2, 3)
        # before contact the spheres fly at 1 m/s: x(t) = x0 + t
        np.testing.assert_allclose(pos[:, 0, 0], 0.15 + t, rtol=0, atol=1e-12)
    pvd = (tmp_path / "vtk" / "grains.pvd").read_text()
    assert pvd.count("<DataSet") == 41
    assert (tmp_path / "vtk" / "grains_00040.vtp").exists()


def test_bed_pour_case_smoke(tmp_path):
    case = load_case(CASES / "bed_pour.toml", ["time.end=0.002", "output.interval=0.001"])
    summary = run_dem(case, tmp_path)
    assert summary["bodies"] == 1000
    assert summary["spheres"] > 5000
    assert summary["exited"] == 0
    with ResultsReader(tmp_path / "results.h5") as r:
        assert r.bodies("velocity").shape == (3, 1000, 3)
        # falling freely at first: vz = -g t for every body
        np.testing.assert_allclose(r.bodies("velocity")[2, :, 2], -9.81 * r.time[2], rtol=0, atol=1e-9)


def test_overlapping_grains_are_refused():
    case = load_case(CASES / "collision_pair.toml", ["grains.bodies[1].position=[0.17, 0.1, 0.1]"])
    with pytest.raises(CaseError, match=r"overlap at start beyond 0.01 of a radius .*\(0, 1\)"):
        DemModel.from_case(case)


def test_grains_outside_are_refused():
    case = load_case(CASES / "collision_pair.toml", ["grains.bodies[1].position=[0.39, 0.1, 0.1]"])
    with pytest.raises(CaseError, match="outside the domain"):
        DemModel.from_case(case)


def test_time_step_above_limit_is_refused(tmp_path):
    case = load_case(CASES / "collision_pair.toml", ["time.dem_dt=1e-3"])
    with pytest.raises(CaseError, match=r"time.dem_dt: 0.001 s exceeds the stable DEM step t_c/20 = 4.\d+e-05 s"):
        run_dem(case, tmp_path)


def test_non_positive_stiffness_is_refused():
    with pytest.raises(CaseError, match="stiffness must be > 0"):
        ContactLaw(kn=0.0)
    with pytest.raises(CaseError, match="stiffness must be > 0"):
        ContactLaw(kn=1e5, kt=-1.0)
    text = (CASES / "collision_pair.toml").read_text().replace("normal_stiffness = 1.0e6", "normal_stiffness = -1.0")
    with pytest.raises(CaseError, match="normal_stiffness"):
        loads_case(text, source="neg.toml")


def test_state_round_trip_and_held_external_force():
    case = load_case(CASES / "bed_pour.toml", ["grains.count=20", "grains.region.upper=[1.0, 0.5, 0.4]"])
    model = DemModel.from_case(case)
    dt = model.stable_dt()
    model.step(dt, 2000)  # some contacts with history
    state = model.get_state()
    model.step(dt, 300)
    after = np.array(model.position)
    model.set_state(state)
    model.step(dt, 300)
    np.testing.assert_array_equal(model.position, after)  # bitwise: checkpoints restore everything
    # a held external force on a free body adds F/m to its acceleration
    free = DemModel.from_case(load_case(CASES / "collision_pair.toml"))
    force = np.array([[0.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    free.set_external(force, np.zeros((2, 3)))
    dt = free.stable_dt()
    free.step(dt, 100)
    expected = 2.0 / free.mass[0] * 100 * dt
    assert abs(free.velocity[0, 1] - expected) <= 1e-12 * expected
    assert free.velocity[1, 1] == 0.0
