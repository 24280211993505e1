"""Case files: shipped cases validate; bad input gives one line with file, key and reason, exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coupler.case import load_case, loads_case, parse_override
from coupler.cli import main
from coupler.errors import CaseError

CASES = Path(__file__).resolve().parents[2] / "cases"
SHIPPED = sorted(CASES.glob("*.toml"))


def test_cases_are_shipped():
    names = {p.stem for p in SHIPPED}
    for expected in (
        "collision_pair",
        "bed_pour",
        "dam_break",
        "open_channel",
        "channel_flow",
        "settling_sphere",
        "gravel_flume",
    ):
        assert expected in names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_case_validates(path):
    case = load_case(path)
    assert case.name == path.stem
    assert all(n >= 1 for n in case.domain.shape)


def test_validate_cli_exit_zero(capsys):
    assert main(["validate", *map(str, SHIPPED)]) == 0
    assert capsys.readouterr().out.count(": ok (") == len(SHIPPED)


def _bad_copy(tmp_path, old, new, name="bad.toml"):
    text = (CASES / "bed_pour.toml").read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "key", "reason"),
    [
        ("restitution = 0.3", "restitusion = 0.3", "contact.restitusion", "unknown key"),
        ("diameter = 0.040", "diameter = -0.040", "grains.classes[0].diameter", "must be > 0"),
        ("friction = 0.5", 'friction = "high"', "contact.friction", "must be a number"),
    ],
    ids=["misspelled", "negative", "string"],
)
def test_bad_case_one_line_exit_2(tmp_path, old, new, key, reason):
    path = _bad_copy(tmp_path, old, new)
    proc = subprocess.run(
        [sys.executable, "-m", "coupler", "validate", str(path)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    line = lines[0]
    assert str(path) in line and key in line and reason in line
    assert "Traceback" not in proc.stderr + proc.stdout
    # The line number points at the offending line of the file.
    lineno = int(line.split(str(path) + ":", 1)[1].split(":", 1)[0])
    assert new.split("=")[0].strip() in path.read_text().splitlines()[lineno - 1]


def test_unknown_key_lists_allowed_keys():
    text = (CASES / "collision_pair.toml").read_text().replace("[time]\n", "[time]\nstep = 1\n")
    with pytest.raises(CaseError, match=r"time\.step: unknown key \(allowed here: end, dt, cfl"):
        loads_case(text, source="x.toml")


def test_overrides_are_validated_like_the_file():
    case = load_case(
        CASES / "bed_pour.toml", ["grains.count=200", "contact.friction=0.3", "grains.classes[1].diameter=0.055"]
    )
    assert case.grains.count == 200
    assert case.contact.friction == 0.3
    assert case.grains.classes[1].diameter == 0.055
    assert "count = 200" in case.source_text
    assert loads_case(case.source_text).grains.count == 200
    with pytest.raises(CaseError, match=r"\(--set\): contact\.restitution: must be <= 1"):
        load_case(CASES / "bed_pour.toml", ["contact.restitution=1.5"])
    with pytest.raises(CaseError, match="expected KEY=VALUE"):
        parse_override("contact.friction")


def test_defaults_and_derived_values():
    case = load_case(CASES / "dam_break.toml")
    assert case.domain.cell_size == (0.0025, 0.0025, 0.0025)
    assert case.domain.shape == (160, 2, 96)
    assert case.fluids.water.density == 998.2
    assert case.turbulence.smagorinsky_constant == 0.1
    assert case.coupling.backend == "native"
    assert case.output_interval == 0.01
    contact = load_case(CASES / "collision_pair.toml").contact
    e = 0.5
    assert contact.damping_ratio == pytest.approx(0.2154537, rel=1e-6)
    assert contact.kt == pytest.approx(1e6 * 2 * 0.75 / 1.75, rel=1e-12)
    assert e == contact.restitution


def test_scene_rules_are_enforced():
    base = (CASES / "channel_flow.toml").read_text()
    with pytest.raises(CaseError, match="x_min and x_max must both be periodic"):
        loads_case(base.replace('x_max = { type = "periodic" }', 'x_max = { type = "outflow" }'))
    with pytest.raises(CaseError, match="not a whole number of cells"):
        loads_case(base.replace("cell_size = 0.005", "cell_size = 0.007"))
    with pytest.raises(CaseError, match="inflow needs exactly one of"):
        loads_case(
            base.replace('x_min = { type = "periodic" }', 'x_min = { type = "inflow" }').replace(
                'x_max = { type = "periodic" }', 'x_max = { type = "outflow" }'
            )
        )


def test_hydrograph_interpolates():
    text = (
        (CASES / "open_channel.toml")
        .read_text()
        .replace(
            'x_min = { type = "inflow", velocity = 1.4, depth = 0.1 }',
            'x_min = { type = "inflow", hydrograph = [[0.0, 0.01], [10.0, 0.03]], depth = 0.1 }',
        )
    )
    face = loads_case(text).boundaries.x_min
    assert face.discharge_at(5.0) == pytest.approx(0.02, rel=1e-12)
    assert face.discharge_at(20.0) == pytest.approx(0.03, rel=1e-12)


def test_case_objects_are_immutable():
    case = load_case(CASES / "collision_pair.toml")
    with pytest.raises(Exception, match="frozen"):
        case.contact.friction = 0.1


def test_missing_file_is_one_line(tmp_path, capsys):
    assert main(["validate", str(tmp_path / "nope.toml")]) == 2
    assert "no such case file" in capsys.readouterr().err


def test_new_copies_a_shipped_case(tmp_path, capsys):
    assert main(["new", "dam_break", str(tmp_path / "run1")]) == 0
    assert (tmp_path / "run1" / "case.toml").read_text() == (CASES / "dam_break.toml").read_text()
    assert main(["new", "no_such_case", str(tmp_path / "run2")]) == 2
    assert "unknown template" in capsys.readouterr().err


def test_readme_case_reference_is_in_sync():
    from coupler.case import case_reference

    readme = (CASES.parent / "README.md").read_text()
    block = readme.split("<!-- case-reference:start -->\n", 1)[1].split("<!-- case-reference:end -->", 1)[0]
    assert block == case_reference()


def test_domain_slope_tilts_gravity_along_the_bed():
    import math

    from coupler.case import load_case

    case = load_case(CASES / "gravel_flume.toml", ["domain.slope=0.02"])
    g = np.asarray(case.domain.gravity)
    assert np.linalg.norm(g) == pytest.approx(9.81, rel=1e-12)
    assert g[0] / -g[2] == pytest.approx(0.02, rel=1e-12) and g[1] == 0.0
    assert math.degrees(math.atan2(g[0], -g[2])) == pytest.approx(1.1457628, rel=1e-6)
    with pytest.raises(CaseError, match="domain.slope tilts a vertical gravity"):
        load_case(CASES / "gravel_flume.toml", ["domain.slope=0.02", "domain.gravity=[0.1, 0.0, -9.8]"])
