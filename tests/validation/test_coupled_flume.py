"""The shipped gravel flume, coarse: 1 s of simulated time through ``coupler.runner.run_case``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coupler.case import load_case
from coupler.results import ResultsReader
from coupler.runner import run_case

CASE = Path(__file__).resolve().parents[2] / "cases" / "gravel_flume.toml"
COARSE = (
    "domain.cell_size=0.03",
    "domain.upper=[0.6, 0.3, 0.36]",
    "grains.region.upper=[0.6, 0.3, 0.33]",
    "grains.packing_height=0.03",
    "contact.normal_stiffness=2.0e4",
    "time.end=1.0",
    "output.interval=0.1",
    "output.vtk=false",
)


@pytest.mark.slow
def test_flume_runs_one_second_coarse(tmp_path):
    case = load_case(CASE, overrides=COARSE)
    summary = run_case(case, tmp_path / "run")
    with ResultsReader(tmp_path / "run" / "results.h5") as res:
        t = res.time
        pos = res.bodies("position")
        vel = res.bodies("velocity")
        force = res.bodies("fluid_force")
        exit_time = res.bodies("exit_time")
        snapshot = res.fluid("velocity", -1)
    assert abs(t[-1] - 1.0) <= 1e-9
    for arr in (pos, vel, force, snapshot):
        assert np.all(np.isfinite(arr))
    speed = np.linalg.norm(vel, axis=2)
    assert int(np.max(np.sum(speed > 0.3, axis=1))) >= 1  # some grains move faster than 0.3 m/s
    # every body is inside, or was counted out (exit time) beyond the outlet or the open top
    lo = np.array(case.domain.lower)
    hi = np.array(case.domain.upper)
    inside = np.all((pos[-1] >= lo - 1e-9) & (pos[-1] <= hi + 1e-9), axis=1)
    out = np.isfinite(exit_time)
    assert np.all(inside | out)
    left = pos[-1][out]
    assert np.all((left[:, 0] >= hi[0] - 1e-9) | (left[:, 2] >= hi[2] - 1e-9))
    assert summary["steps"] > 0
