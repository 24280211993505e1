"""No case string reaches LIGGGHTS's input: injections through names, descriptions and class
names, in Case objects, ``--set``-style overrides and the CLI, run on the real LIGGGHTS.

LIGGGHTS executes ``shell`` lines with ``system()``, reads ``include`` files and expands
``$x`` / ``${x}`` variables anywhere in a line, so a case string pasted into ``in.clumps``
(a comment included: a newline ends it) could run commands. The writer keeps every case
string out of the input; these tests try it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from conftest import CASES, REPO, require_liggghts

from coupler.case import loads_case
from coupler.errors import CaseError
from coupler.liggghts.participant import LiggghtsParticipant
from coupler.liggghts.writer import write_input

pytestmark = pytest.mark.liggghts

SCENE = """
name = {name}
description = {description}
[domain]
upper = [0.3, 0.3, 0.5]
cell_size = 0.05
[grains]
placement = "explicit"
[[grains.classes]]
name = {cls}
diameter = 0.04
[[grains.bodies]]
class = {cls}
position = [0.15, 0.15, 0.3]
[time]
end = 0.01
dem_dt = 1.0e-5
"""


def _payloads(marker: str) -> list[str]:
    return [
        f"x\nshell touch {marker}",
        f"shell touch {marker}",
        f"x\r\nshell touch {marker}",
        f"x\n#include evil\ninclude {marker}.in",
        "x ${foo} $x $(v_y) $$",
        "quote\" 'single' \"\"\"",
        f"x & \nshell touch {marker}",
    ]


def _assert_clean(text: str, marker: str, payloads: list[str]) -> None:
    lines = [line.strip() for line in text.splitlines()]
    assert not [line for line in lines if line.startswith(("shell", "include"))]
    assert "$" not in text and marker not in text and "touch" not in text
    assert "foo" not in text and "evil" not in text and "quote" not in text
    for payload in payloads:
        for part in payload.splitlines():
            if len(part.strip()) > 3:
                assert part.strip() not in text, part


def test_case_strings_never_reach_the_input_and_run_nothing(tmp_path):
    require_liggghts()
    marker = str(tmp_path / "PWNED")
    payloads = _payloads(marker)
    cases = []
    refused = 0
    for k, payload in enumerate(payloads):
        quoted = json.dumps(payload)  # a TOML basic string
        plain = SCENE.format(name='"plain"', description='""', cls='"D40"')
        for text, overrides in ((SCENE.format(name=quoted, description=quoted, cls=quoted), []),
                                # the same through --set overrides (a value that is no TOML stays the raw string)
                                (plain, [f"name={payload}", f"description={quoted}"])):
            try:
                cases.append(loads_case(text, source=f"case{k}.toml", overrides=overrides))
            except CaseError as exc:  # a validation that refuses such strings is safe too: one line
                assert "\n" not in str(exc)
                refused += 1
    print(f"{len(cases)} cases accepted, {refused} refused by validation")
    for k, case in enumerate(cases):
        text = write_input(case, tmp_path / f"w{k}").text
        _assert_clean(text, marker, payloads)
    # and LIGGGHTS runs the inputs of newline + shell payloads, in every field: nothing executed
    shell_cases = [k for k, case in enumerate(cases) if "\nshell" in case.name or "\nshell" in case.description]
    assert shell_cases or refused
    for k in shell_cases[:4]:
        dem = LiggghtsParticipant(tmp_path / f"run{k}", timeout=60.0)
        dem.initialize(cases[k])
        try:
            dem.advance(10 * dem.substep_dt())
        finally:
            dem.finalize()
        _assert_clean((tmp_path / f"run{k}" / "in.clumps").read_text(), marker, payloads)
        assert "shell" not in (tmp_path / f"run{k}" / "log.liggghts").read_text()
    assert not os.path.exists(marker)
    assert not list(tmp_path.glob("PWNED*"))


def test_cli_set_name_with_newline_and_shell_runs_nothing(tmp_path):
    require_liggghts()
    marker = tmp_path / "PWNED"
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "coupler", "run", str(CASES / "collision_pair.toml"), "--out", str(out),
         "--set", "coupling.backend=external", "--set", "time.end=0.005", "--set", "output.vtk=false",
         "--set", f"name=pair\nshell touch {marker}"],
        capture_output=True, text=True, cwd=REPO, timeout=300,
    )
    print(result.stdout[-400:], result.stderr[-400:])
    assert not marker.exists()
    script = out / "liggghts" / "in.clumps"
    if result.returncode == 0:
        _assert_clean(script.read_text(), str(marker), _payloads(str(marker)))
    else:  # refused by validation: one line, and LIGGGHTS never saw it
        assert len([line for line in result.stderr.splitlines() if line.strip()]) == 1
        assert not script.exists() or "touch" not in script.read_text()
