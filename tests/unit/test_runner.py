"""Run folders: never overwritten silently; the scene picks the engine."""

from __future__ import annotations

from pathlib import Path

import pytest

from coupler.case import load_case
from coupler.cli import main
from coupler.errors import CouplerError
from coupler.runner import ENGINES, engine_for, prepare_run_dir

CASES = Path(__file__).resolve().parents[2] / "cases"


def test_existing_run_folder_is_refused_unless_forced(tmp_path):
    out = tmp_path / "run"
    prepare_run_dir(out)
    (out / "results.h5").write_text("earlier run")
    with pytest.raises(CouplerError, match="exists and is not empty; choose another --out or pass --force"):
        prepare_run_dir(out)
    assert (out / "results.h5").read_text() == "earlier run"
    prepare_run_dir(out, force=True)
    assert not any(out.iterdir())


def test_cli_run_refuses_existing_folder_without_traceback(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert main(["run", str(CASES / "collision_pair.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pass --force" in err
    assert (out / "keep.txt").read_text() == "x"


@pytest.mark.parametrize(
    ("name", "overrides", "pair"),
    [
        ("collision_pair", [], (None, "native")),
        ("dam_break", [], ("native", None)),
        ("settling_sphere", [], ("native", "native")),
        ("settling_sphere", ['coupling.backend="external"'], ("openfoam", "liggghts")),
        ("settling_sphere", ['coupling.backend="external"', 'coupling.dem="native"'], ("openfoam", "native")),
        ("settling_sphere", ['coupling.fluid="native"', 'coupling.dem="liggghts"'], ("native", "liggghts")),
    ],
)
def test_scene_and_engine_keys_pick_the_pairing_and_every_pairing_runs_through_the_one_loop(name, overrides, pair):
    case = load_case(CASES / f"{name}.toml", overrides)
    fluid = case.coupling.fluid_engine if case.has_fluid else None
    dem = case.coupling.dem_engine if case.has_grains else None
    assert (fluid, dem) == pair
    engine = engine_for(case)
    assert (engine.__module__, engine.__name__) == ("coupler.simulation", "run")
    assert ENGINES[pair] == "coupler.simulation:run"
