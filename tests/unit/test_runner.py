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
    ("name", "target"),
    [
        ("collision_pair", ENGINES[("native", False, True)]),
        ("dam_break", ENGINES[("native", True, False)]),
        ("settling_sphere", ENGINES[("native", True, True)]),
    ],
)
def test_scene_picks_the_engine(name, target):
    case = load_case(CASES / f"{name}.toml")
    engine = engine_for(case)
    module, function = target.split(":")
    assert engine.__module__ == module and engine.__name__ == function


def test_external_coupled_scene_is_refused_with_reason():
    case = load_case(CASES / "settling_sphere.toml", ['coupling.backend="external"'])
    with pytest.raises(CouplerError, match="external backend does not yet run coupled"):
        engine_for(case)
