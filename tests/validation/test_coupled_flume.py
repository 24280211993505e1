"""The shipped gravel flume, coarse: 1 s of simulated time through ``coupler.runner.run_case``."""

from __future__ import annotations

import numpy as np
import pytest

from coupler.case import load_case
from coupler.results import ResultsReader
from coupler.runner import run_case
from tests.flume_window import WINDOW, write_window_case

COARSE = (*WINDOW, "time.end=1.0", "output.interval=0.1", "output.vtk=false")


@pytest.mark.slow
def test_flume_runs_one_second_coarse(tmp_path):
    case = load_case(write_window_case(tmp_path), overrides=COARSE)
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


@pytest.mark.slow
def test_the_picture_of_a_flume_run_is_not_blank(tmp_path):
    """coupler.render (what `make demo` draws): grains coloured by speed and the water surface."""
    import matplotlib.image

    from coupler.render import bedload_counts, flow_over_bed, render_frame

    case = load_case(write_window_case(tmp_path), overrides=(*WINDOW, "time.end=0.2", "output.interval=0.1",
                                                               "output.vtk=false"))
    run_case(case, tmp_path / "run")
    png = render_frame(tmp_path / "run", tmp_path / "picture.png", size=(600, 300))
    image = matplotlib.image.imread(png)[..., :3]
    assert image.shape[:2] == (300, 600)
    # a blank (one-colour) image has no variance; the grains' colour map and the surface give plenty
    assert float(image.var()) > 1e-3
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 100
    counts = bedload_counts(tmp_path / "run")
    assert counts["exited"] >= 0 and counts["time_s"] == pytest.approx(0.2)
    assert 0 <= counts["moving_last"] <= counts["grains"] and np.isfinite(counts["section_q_s_m2_per_s"])
    flow = flow_over_bed(tmp_path / "run")
    assert flow is not None and flow["froude_inlet"] > 1.0  # the window's inflow: 2 m/s x 0.24 m, Fr 1.3
