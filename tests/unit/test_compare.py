"""``coupler.analysis.compare`` on constructed runs: fluid fields on different grids, flags, measurement quantities."""

from __future__ import annotations

import numpy as np
import pytest

from coupler.analysis import open_run
from coupler.analysis.compare import compare_runs, measurement_value
from coupler.errors import CouplerError
from tests.unit.analysis_runs import write_run

BOX = (0.2, 0.1, 0.1)


def _linear_fluid_run(folder, h, pressure_scale=1.0):
    x, y, z = (h * (np.arange(round(L / h)) + 0.5) for L in BOX)
    X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
    times = [0.0, 0.1]
    p = np.stack([pressure_scale * (1000.0 + 300.0 * X - 9810.0 * Z + 50.0 * Y * (1 + t)) for t in times])
    vel = np.stack([np.stack([2.0 * Z + t, 0.5 * X, 0.1 * Y], axis=-1) for t in times])
    aw = np.stack([0.2 + 5.0 * Z for _ in times])
    fluid = {"pressure": p, "velocity": vel, "alpha_water": aw}
    pos = np.array([[[0.1, 0.05, 0.05]], [[0.11, 0.05, 0.05]]])
    return write_run(
        folder,
        times=times,
        diameter=[0.02],
        class_index=[0],
        class_names=["D20"],
        series={"position": pos},
        fluid=fluid,
        coords=(x, y, z),
        upper=BOX,
        summary={"wall_time_s": 2.0},
    )


def test_fields_on_different_grids_are_compared_on_the_common_grid(tmp_path):
    a = _linear_fluid_run(tmp_path / "coarse", 0.02)
    b = _linear_fluid_run(tmp_path / "fine", 0.01)
    cmp = compare_runs([a, b], tolerance=1e-3)
    fluid = {d.name: d for d in cmp.differences if d.name.startswith("fluid")}
    assert set(fluid) == {"fluid velocity L2", "fluid alpha_water L2", "fluid pressure L2"}
    # linear fields: trilinear interpolation of the fine grid onto the coarse centres is exact
    assert fluid["fluid pressure L2"].relative < 1e-12
    assert fluid["fluid velocity L2"].relative < 1e-6  # float32 storage
    assert "interpolated" in fluid["fluid pressure L2"].detail
    assert not cmp.any_flagged
    assert cmp.cost[str(a)] == pytest.approx(20.0)  # 2 s of wall time over 0.1 s simulated


def test_a_field_difference_above_the_tolerance_is_flagged(tmp_path):
    a = _linear_fluid_run(tmp_path / "a", 0.02)
    b = _linear_fluid_run(tmp_path / "b", 0.02, pressure_scale=1.1)
    cmp = compare_runs([a, b], tolerance=0.05)
    p = next(d for d in cmp.differences if d.name == "fluid pressure L2")
    assert p.relative == pytest.approx(0.1, rel=1e-12)
    assert p.flagged and cmp.any_flagged
    assert [d.name for d in cmp.flagged] == ["fluid pressure L2"]
    assert compare_runs([a, b], tolerance=0.11).any_flagged is False


def test_measurement_quantities(tmp_path):
    times = np.linspace(0.0, 1.0, 11)
    n = 5
    pos = np.zeros((11, n, 3))
    pos[:, :, 0] = 0.5
    pos[:, 0, 2] = 0.1 + 0.2 * times  # body 0 rises at 0.2 m/s
    pos[-1, 1:, 0] = 1.05
    vel = np.zeros((11, n, 3))
    vel[:, 0, 2] = 0.2
    exit_t = [np.nan, 0.2, 0.4, 0.6, 0.8]  # four D50 grains out, one every 0.2 s
    run = write_run(
        tmp_path / "r",
        times=times,
        diameter=[0.05] * n,
        class_index=[0] * n,
        class_names=["D50"],
        series={"position": pos, "velocity": vel},
        exit_time=exit_t,
    )
    v = np.pi * 0.05**3 / 6 / 0.3
    with open_run(run) as r:
        assert measurement_value(r, "body0.z", 0.55) == pytest.approx(0.21, rel=1e-12)
        assert measurement_value(r, "body0.speed", 0.3) == pytest.approx(0.2, rel=1e-12)
        assert measurement_value(r, "bedload_volume", 0.5) == pytest.approx(2 * v, rel=1e-12)
        assert measurement_value(r, "bedload_rate", 0.5) == pytest.approx(v / 0.2, rel=1e-12)
        with pytest.raises(CouplerError, match="unknown"):
            measurement_value(r, "discharge", 0.5)
        with pytest.raises(CouplerError, match="stores no alpha_water"):
            measurement_value(r, "front", 0.5)
