"""``coupler report`` and ``coupler compare`` on real short native runs.

The flume is the gravel flume of the thesis's classes coarsened to 0.03 m cells and 0.6 m, 35 grains
placed at random, 0.3 s (its own case text below, so that it does not follow changes of the shipped
flume's start); about 5 s of stepping here once numba's cache is warm, about 60 s the first time (JIT).
The pair is the shipped head-on collision (DEM only, 0.04 s).
"""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest

from coupler.analysis.figures import coloured_fraction, pixel_variance
from coupler.analysis.report import ANALYSES
from coupler.case import load_case
from coupler.cli import main
from coupler.results import ResultsReader
from coupler.runner import run_case
from tests.flume_window import WINDOW, write_window_case

CASES = Path(__file__).resolve().parents[2] / "cases"
#: The coarse flume window of tests/flume_window.py, 0.3 s, with every field the report reads.
FLUME = (*WINDOW, "time.end=0.3", "output.interval=0.03", "output.vtk=false",
         'output.fields=["alpha_water", "velocity", "pressure", "solid_fraction", "nu_t"]')


@pytest.fixture(scope="module")
def flume_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("flume")
    out = folder / "run"
    run_case(load_case(write_window_case(folder), overrides=FLUME), out)
    return out


@pytest.fixture(scope="module")
def pair_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("pair")
    runs = {}
    for e in (0.5, 0.9):
        runs[e] = base / f"e{e}"
        run_case(
            load_case(CASES / "collision_pair.toml", overrides=(f"contact.restitution={e}", "output.vtk=false")),
            runs[e],
        )
    return runs


def _images(html: str) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {}
    for key, data in re.findall(r"alt='([a-z_]+): [^']*' src='data:image/png;base64,([^']+)'", html):
        out.setdefault(key, []).append(base64.b64decode(data))
    return out


def test_report_of_a_short_flume_run_has_every_figure_and_none_is_blank(flume_run, capsys):
    out = flume_run / "report.html"
    assert main(["report", str(flume_run), "--out", str(out)]) == 0
    html = out.read_text()
    numbers = json.loads((flume_run / "report.json").read_text())
    assert numbers["failed"] == {}
    # the coarse flume has grains, fluid with nu_t, contacts and D >= 90 mm grains: it supports every analysis
    assert numbers["skipped"] == {}
    images = _images(html)
    for key, _title, _figs in ANALYSES:
        assert key in numbers["analyses"], key
        assert images.get(key), f"no figure for {key}"
        for png in images[key]:
            assert pixel_variance(png) > 1e-3, key  # a blank image has 0
            assert coloured_fraction(png) > 2e-4, key  # data drawn, not only the black axes (an empty frame: 0)
    # every number of the JSON is in the HTML tables too (spot check)
    tau = numbers["analyses"]["bed_stress"]["tau_mean_Pa"]
    assert f"{tau:.6g}" in html
    assert numbers["analyses"]["bedload"]["shields_source"] == "Eq. (6.1) stress"


def test_report_window_and_dem_only_run_skips_the_fluid_analyses(pair_runs, tmp_path):
    out = tmp_path / "r.html"
    assert main(["report", str(pair_runs[0.5]), "--out", str(out), "--from", "0.01", "--to", "0.03"]) == 0
    numbers = json.loads((tmp_path / "report.json").read_text())
    assert numbers["window_s"] == pytest.approx([0.01, 0.03], abs=1e-4)
    for key in ("bed_stress", "velocity_profile"):
        assert "no fluid snapshots" in numbers["skipped"][key]
    assert "fewer than two grains of D >= 90 mm" in numbers["skipped"]["clusters"]
    assert "Not included" in out.read_text()


def test_compare_of_a_run_with_itself_flags_nothing(flume_run, tmp_path):
    out = tmp_path / "c.html"
    assert main(["compare", str(flume_run), str(flume_run), "--out", str(out)]) == 0
    result = json.loads((tmp_path / "c.json").read_text())
    assert not result["any_flagged"]
    assert len(result["differences"]) >= 10  # bodies, forces, three fluid fields, bedload, bed, surface
    assert all(d["value"] == 0.0 and not d["flagged"] for d in result["differences"])


def test_compare_of_runs_differing_in_restitution_flags_them(pair_runs, tmp_path):
    out = tmp_path / "c.html"
    code = main(["compare", str(pair_runs[0.5]), str(pair_runs[0.9]), "--out", str(out), "--tolerance", "0.05"])
    assert code == 1
    result = json.loads((tmp_path / "c.json").read_text())
    flagged = {d["quantity"] for d in result["differences"] if d["flagged"]}
    assert "velocity RMS (m/s)" in flagged  # rebound at 0.5 against 0.9 m/s
    # the grains separate at (0.9 - 0.5) m/s relative speed difference per grain after the contact
    vel = next(d for d in result["differences"] if d["quantity"] == "velocity max")
    assert vel["value"] == pytest.approx(0.4, rel=0.05)


def test_compare_with_a_measurement_csv_reports_the_error_per_point(pair_runs, tmp_path):
    run = pair_runs[0.5]
    with ResultsReader(run / "results.h5") as res:
        t = res.time
        x0 = res.bodies("position")[:, 0, 0]
    picks = [10, 200, 600]
    offsets = [0.0, 0.002, -0.01]  # m: the measurement minus the run
    csv = tmp_path / "m.csv"
    rows = ["t,quantity,value,uncertainty"]
    uncertainty = [0.001, 0.003, 0.003]
    rows += [
        f"{float(t[k])!r},body0.x,{float(x0[k]) + off!r},{u}"
        for k, off, u in zip(picks, offsets, uncertainty, strict=True)
    ]
    csv.write_text("\n".join(rows) + "\n")
    out = tmp_path / "c.html"
    code = main(["compare", str(run), "--measurements", str(csv), "--out", str(out), "--tolerance", "0.01"])
    result = json.loads((tmp_path / "c.json").read_text())
    errors = [m["error"] for m in result["measurements"]]
    np.testing.assert_allclose(errors, [-o for o in offsets], atol=1e-12)
    # flagged: relative error above 1 % and beyond the uncertainty: 2 mm is within its 3 mm, -10 mm is not
    assert [m["flagged"] for m in result["measurements"]] == [False, False, True]
    assert code == 1
    assert "Measurements" in out.read_text()
