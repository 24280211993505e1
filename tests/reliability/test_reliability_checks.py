"""The shared checks: finite state, the memory estimate, and --set strings kept as valid TOML."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from reliability_helpers import CASES, run_cli

from coupler.case import _toml_string, load_case, loads_case
from coupler.checks import NonFiniteStateError, check_finite, estimate_memory
from coupler.errors import CaseError

PAIR = "cases/collision_pair.toml"


def test_check_finite_names_quantity_time_step_and_index() -> None:
    state = np.zeros((4, 3))
    check_finite("grain velocity", state, 0.5, 10)  # finite: nothing
    state[2, 1] = np.inf
    state[3, 0] = np.nan
    with pytest.raises(NonFiniteStateError) as err:
        check_finite("grain velocity", state, 0.0125, 480)
    message = str(err.value)
    assert message == ("non-finite grain velocity at t = 0.0125 s (step 480): 2 of 12 values are NaN or inf "
                       "(first at index (2, 1)); the frames written before are kept")
    check_finite("body ids", np.array([1, 2, 3]), 0.0, 0)  # integers are never non-finite


def test_memory_estimate_counts_cells_spheres_and_refuses_with_both_numbers(monkeypatch) -> None:
    case = load_case(CASES / "bed_pour.toml")
    est = estimate_memory(case)
    assert est.bodies == 1000 and est.spheres == 30_000 and est.cells == 20 * 10 * 48
    assert est.bytes == pytest.approx(30_000 * 1024.0 + 1000 * 512.0, rel=1e-12)  # DEM only: no fluid term
    monkeypatch.setenv("COUPLER_MEMORY_LIMIT", "10M")
    with pytest.raises(CaseError, match=r"grains.count: the case needs about 29.8 MB \(9600 cells, 3e\+04 spheres\) "
                                        r"but this machine allows 10 MB"):
        loads_case(case.source_text, source="pour.toml")
    assert loads_case(case.source_text, check_resources=False).grains.count == 1000


@pytest.mark.parametrize("text", ["line one\nline two", 'quote " and \\ backslash', "tab\tbell\x07del\x7f",
                                  "unicode é ü 水", "\r\n\b\f", ""])
def test_toml_strings_round_trip(text: str) -> None:
    assert tomllib.loads(f"v = {_toml_string(text)}")["v"] == text


def test_set_strings_are_escaped_in_the_kept_case_toml(work: Path, capsys) -> None:
    description = 'pair "A" \\ C:\\runs é'
    result = run_cli(["run", PAIR, "--out", "runs/s", "--set", f"description={_toml_string(description)}",
                      "--set", "time.end=0.002", "--set", "output.vtk=false"], capsys)
    assert result.code == 0, result.err
    kept = (work / "runs/s/case.toml").read_text()
    assert tomllib.loads(kept)["description"] == description
    assert load_case(work / "runs/s/case.toml").description == description


def test_newline_strings_survive_the_resolved_text_of_any_override() -> None:
    text = (CASES / "collision_pair.toml").read_text()
    # A string that validation refuses (name) still leaves well-formed TOML behind in the override step.
    from coupler.case import _dump_toml, apply_overrides

    data = apply_overrides(tomllib.loads(text), ['name="a\\nb"', "odd key=1"])
    assert tomllib.loads(_dump_toml(data))["name"] == "a\nb"
    assert tomllib.loads(_dump_toml(data))["odd key"] == 1
