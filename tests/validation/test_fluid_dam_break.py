"""Dam break (collapse of a water column of width a and height 2a) against Martin & Moyce (1952).

The criterion (issue 15, item 2; ``tests/dam_break_criterion.py``): the experiment's time axis has
no true zero, so the shape of the front is compared after one fitted shift dT in [0, 0.3] (max
error 5 %), its speed between Z = 2.3 and 4.1 needs no shift (7 %), the raw front is within 20 %,
and the fitted shift is a property of the model, not of the grid or step: CFL 0.5 against 0.25 and
40 against 80 cells across a change it by at most 0.05.
"""

from __future__ import annotations

import pytest

from tests.dam_break_criterion import native_front, score

#: largest change of the fitted shift under halving of dt or h (issue 15)
MAX_SHIFT_CHANGE = 0.05


@pytest.fixture(scope="module")
def runs() -> dict:
    return {}


def _run(runs: dict, cells: int, cfl: float) -> dict:
    if (cells, cfl) not in runs:
        runs[(cells, cfl)] = native_front(cells, cfl)
    return runs[(cells, cfl)]


@pytest.mark.slow
def test_dam_break_conserves_water_and_keeps_alpha_bounded(runs: dict) -> None:
    run = _run(runs, 40, 0.5)
    assert run["volume_change"] <= 1e-8
    assert run["alpha_min"] >= -1e-6
    assert run["alpha_max"] <= 1.0 + 1e-6


@pytest.mark.slow
def test_dam_break_front_matches_martin_moyce(runs: dict) -> None:
    """40 cells across a, CFL 0.5: shape after one shift, speed, raw sanity."""
    run = _run(runs, 40, 0.5)
    result = score(run["T"], run["Z"])
    print(f"native dam break, 40 cells across a, CFL 0.5: {result}")
    assert not result.failures(), (result.failures(), str(result))


@pytest.mark.slow
@pytest.mark.parametrize("cells, cfl", [(40, 0.25), pytest.param(80, 0.5, marks=pytest.mark.heavy)])
def test_dam_break_shift_is_independent_of_step_and_grid(runs: dict, cells: int, cfl: float) -> None:
    reference = score(**_front(_run(runs, 40, 0.5)))
    other = score(**_front(_run(runs, cells, cfl)))
    print(f"native dam break, {cells} cells across a, CFL {cfl}: {other}")
    assert abs(other.shift - reference.shift) <= MAX_SHIFT_CHANGE, (reference.shift, other.shift)
    assert not other.failures(), other.failures()


def _front(run: dict) -> dict:
    return {"t_sim": run["T"], "z_sim": run["Z"]}
