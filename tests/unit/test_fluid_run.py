"""run_fluid through coupler.runner: shipped cases smoke-run, outputs, refusals, blow-up handling."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from coupler.case import load_case
from coupler.errors import CaseError, CouplerError
from coupler.native.fluid import FluidModel
from coupler.native.fluid_run import sphere_solid_fraction
from coupler.native.grid import Grid
from coupler.runner import run_case

CASES = Path(__file__).resolve().parents[2] / "cases"


@pytest.mark.parametrize(
    "name,overrides",
    [
        ("dam_break", ["time.end=0.004", "output.interval=0.002"]),
        ("open_channel", ["time.end=0.004", "output.interval=0.002", "domain.upper=[0.3, 0.1, 0.2]"]),
        ("channel_flow", ["time.end=0.2", "output.interval=0.1"]),
    ],
)
def test_shipped_fluid_cases_run_a_few_steps(tmp_path: Path, name: str, overrides: list[str]) -> None:
    case = load_case(CASES / f"{name}.toml", overrides=overrides)
    summary = run_case(case, tmp_path / name)
    assert summary["steps"] >= 2
    assert summary["end_time"] == pytest.approx(case.time.end, rel=1e-9)
    assert summary["pressure_residual_max"] <= case.fluid.pressure_tolerance
    assert summary["inner_pressure_residual_max"] <= max(case.fluid.pressure_tolerance, 1e-5)
    with h5py.File(tmp_path / name / "results.h5", "r") as f:
        assert f["fluid/time"].shape[0] == 3
        for field in case.output.fields:
            assert f[f"fluid/{field}"].shape[0] == 3
            assert np.all(np.isfinite(f[f"fluid/{field}"][...]))
        assert f["fluid/x"].shape[0] == case.domain.shape[0]
    assert (tmp_path / name / "vtk" / "fluid.pvd").is_file() == case.output.vtk
    if case.fluid.free_surface:
        if name == "dam_break":  # closed for water (the open top only exchanges air)
            assert abs(summary["water_volume_change"]) < 1e-8
        assert summary["alpha_min"] >= -1e-6 and summary["alpha_max"] <= 1.0 + 1e-6


def test_channel_flow_uses_fft_and_dam_break_multigrid(tmp_path: Path) -> None:
    channel = FluidModel.from_case(load_case(CASES / "channel_flow.toml"))
    dam = FluidModel.from_case(load_case(CASES / "dam_break.toml"))
    channel.step(1e-3)
    dam.step(1e-4)
    assert {r.solver for r in channel.pressure_reports} == {"fft"}
    assert {r.solver for r in dam.pressure_reports} == {"multigrid"}
    assert [r.stage for r in dam.pressure_reports] == ["inner", "final"]
    assert dam.pressure_reports[-1].residual <= 1e-8


def test_fixed_step_above_the_limit_is_refused_with_both_numbers(tmp_path: Path) -> None:
    case = load_case(CASES / "dam_break.toml", overrides=["time.dt=0.5"])
    with pytest.raises(CouplerError, match=r"time\.dt: the fixed step 0\.5 s exceeds the stable limit [0-9.e-]+ s"):
        run_case(case, tmp_path / "refused")
    assert not (tmp_path / "refused").exists()  # refused before the run folder is made (preflight)


def test_blow_up_stops_with_a_message_and_keeps_earlier_snapshots(tmp_path: Path) -> None:
    case = load_case(
        CASES / "dam_break.toml", overrides=["fluid.max_velocity=0.5", "time.end=0.2", "output.interval=0.005"]
    )
    with pytest.raises(CouplerError, match=r"blow-up at t = .* exceeds fluid.max_velocity = 0.5 m/s"):
        run_case(case, tmp_path / "blow")
    with h5py.File(tmp_path / "blow" / "results.h5", "r") as f:
        assert f["fluid/time"].shape[0] >= 2
        assert np.all(np.diff(f["fluid/time"][...]) > 0)


def test_fft_solver_on_a_free_surface_case_is_refused() -> None:
    case = load_case(CASES / "dam_break.toml", overrides=['fluid.pressure_solver="fft"'])
    with pytest.raises(CaseError, match="'fft' needs a uniform density"):
        FluidModel.from_case(case)


def test_sphere_solid_fraction_matches_the_sphere_volume() -> None:
    grid = Grid((0.0, 0.0, 0.0), (10, 10, 10), (0.01, 0.01, 0.01))
    radius = 0.031
    fraction = sphere_solid_fraction(grid, np.array([[0.05, 0.05, 0.05]]), np.array([radius]), samples=8)
    volume = fraction.sum() * grid.cell_volume
    assert abs(volume - 4.0 / 3.0 * np.pi * radius**3) <= 0.02 * 4.0 / 3.0 * np.pi * radius**3
