"""``grains.initial``: start a scene from the grains of a frame of an earlier run (pour, then flow)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coupler.case import load_case, loads_case
from coupler.errors import CaseError
from coupler.placement import initial_bodies
from coupler.results import ResultsReader
from coupler.runner import run_case

CASES = Path(__file__).resolve().parents[2] / "cases"
POUR = ("grains.count=12", "grains.region.upper=[1.0, 0.5, 0.4]", "domain.upper=[1.0, 0.5, 0.6]",
        "time.end=0.3", "output.interval=0.1", "output.vtk=false")


@pytest.fixture(scope="module")
def pour(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pour") / "run"
    run_case(load_case(CASES / "bed_pour.toml", POUR), out)
    return out


def _flow_case(run: Path, extra: str = "", upper: str = "[1.0, 0.5, 0.6]", classes: str | None = None) -> str:
    text = (CASES / "bed_pour.toml").read_text()
    text = text.replace("count = 1000\n", "").replace("upper = [1.0, 0.5, 2.4]", f"upper = {upper}", 1)
    text = text.replace('placement = "random"\n', f'placement = "random"\ninitial = {{ run = "{run}"{extra} }}\n')
    if classes is not None:
        text = text.replace('name = "D120"\ndiameter = 0.120', classes)
    return text


def test_grains_start_from_the_chosen_frame_of_the_run(pour):
    case = loads_case(_flow_case(pour, ", frame = -2"))
    init = initial_bodies(case)
    with ResultsReader(pour / "results.h5") as r:
        np.testing.assert_array_equal(init.position, r.bodies("position")[-2])
        np.testing.assert_array_equal(init.quaternion, r.bodies("quaternion")[-2])
        np.testing.assert_array_equal(init.velocity, r.bodies("velocity")[-2])
        np.testing.assert_array_equal(init.class_index, r.bodies("class"))
    assert np.any(init.velocity != 0.0)  # still falling at 0.2 s
    rest = initial_bodies(loads_case(_flow_case(pour, ', velocity = "rest"')))
    assert not rest.velocity.any() and not rest.omega.any()


def test_a_relative_run_path_is_taken_from_the_case_folder(pour, tmp_path):
    case_file = pour.parent / "flow.toml"
    case_file.write_text(_flow_case(Path(pour.name)))
    assert initial_bodies(load_case(case_file)).count == 12


@pytest.mark.parametrize(
    ("extra", "upper", "classes", "message"),
    [
        (", frame = 7", "[1.0, 0.5, 0.6]", None, r"grains.initial.frame: 7 is outside the run's 4 frames"),
        ("", "[0.4, 0.5, 0.6]", None, r"grains.initial: the run's grains do not fit this domain"),
        ("", "[1.0, 0.5, 0.6]", 'name = "D120"\ndiameter = 0.110', r"class 'D120' differs from the run's"),
        ("", "[1.0, 0.5, 0.6]", 'name = "D125"\ndiameter = 0.120', r"the run's class 'D120' is not a class of"),
    ],
)
def test_a_run_that_does_not_fit_the_case_is_refused_in_one_line(pour, extra, upper, classes, message):
    with pytest.raises(CaseError, match=message) as info:
        initial_bodies(loads_case(_flow_case(pour, extra, upper, classes)))
    assert "\n" not in str(info.value)


def test_a_missing_run_is_refused(tmp_path):
    with pytest.raises(CaseError, match=r"grains.initial.run: .*nowhere does not exist"):
        initial_bodies(loads_case(_flow_case(tmp_path / "nowhere")))


def test_a_coupled_flow_runs_from_the_poured_grains(pour, tmp_path):
    text = _flow_case(pour, ', velocity = "rest"').replace(
        "[boundaries]", "[fluid]\nfree_surface = true\nwater_depth = 0.3\n\n[boundaries]"
    ).replace("end = 4.0", "end = 0.01").replace("interval = 0.05", "interval = 0.005")
    case = loads_case(text)
    run_case(case, tmp_path / "flow")
    with ResultsReader(tmp_path / "flow" / "results.h5") as flow, ResultsReader(pour / "results.h5") as poured:
        np.testing.assert_array_equal(flow.bodies("position")[0], poured.bodies("position")[-1])
        assert not flow.bodies("velocity")[0].any()
        assert flow.n_frames == 3 and np.all(np.isfinite(flow.bodies("position")))
