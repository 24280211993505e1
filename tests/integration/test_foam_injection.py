"""No case string and no run-folder path reaches an OpenFOAM dictionary as a directive.

OpenFOAM reads ``#include "file"``, ``#calc "..."`` and ``#codeStream { code #{ ... #}; }``
(which compiles and runs C++) and expands ``$macro`` anywhere an entry may start, and it keeps a
backslash inside a quoted string, so a string written as ``"...\\"; #calc ..."`` ends early and
the rest becomes entries. The strings that could reach the case OpenFOAM reads: the case's name,
description and class names (kept out of every dictionary), the fixed patch names (``x_min``
...), and the run folder's path (the exchange address in ``controlDict``: quoted, a quote
escaped, a backslash or a control character refused before the run folder exists).

Each written dictionary is read back by OpenFOAM itself (``foamDictionary -expand``, which
expands every directive and macro) and compared with the same case written from harmless
strings.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from conftest import require_openfoam

from coupler.case import loads_case
from coupler.errors import CaseError, CouplerError
from coupler.foam.case_writer import write_coupling, write_foam_case
from coupler.foam.dictionary import FoamFile, Quoted, dumps_foam, quote
from coupler.foam.exchange import FoamExchange
from coupler.foam.runner import foam_environment

pytestmark = pytest.mark.openfoam

SCENE = """
name = {name}
description = {description}
[domain]
upper = [0.08, 0.04, 0.08]
cell_size = 0.02
[fluid]
free_surface = true
water_region = {{ lower = [0.0, 0.0, 0.0], upper = [0.08, 0.04, 0.04] }}
[boundaries]
z_max = {{ type = "atmosphere" }}
[grains]
placement = "explicit"
[[grains.classes]]
name = {cls}
diameter = 0.01
[[grains.bodies]]
class = {cls}
position = [0.04, 0.02, 0.06]
[time]
end = 0.01
"""


def _payloads(marker: Path) -> list[str]:
    return [
        f'x\n#include "{marker}"',
        f"x\n#includeEtc \"{marker}\"",
        '#calc "1 + 1"',
        f'x";\n#codeStream {{ code #{{ system("touch {marker}"); #}}; }};',
        "${FOAM_CASE} $HOME $x",
        'quote " \' "" end',
        'x\\"; #calc "2*3"; y \\',
        "x; evil 1; {b} (c)",
    ]


def _foam_dictionary(path: Path, env: dict[str, str]) -> str:
    """The dictionary as OpenFOAM reads it, every directive and macro expanded."""
    done = subprocess.run(["foamDictionary", "-expand", str(path)], env=env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, f"{path}: OpenFOAM cannot read it: {done.stdout[-800:]}{done.stderr[-400:]}"
    return done.stdout


def _normal(text: str) -> str:
    """The text with what differs between two writes of one case taken out: the exchange's
    address (the run folder), its token and the writer's pid."""
    text = re.sub(r'address\s+"[^"\n]*";', "address <address>;", text)
    text = re.sub(r"token\s+\S+;", "token <token>;", text)
    return re.sub(r"peerPid\s+\d+;", "peerPid <pid>;", text)


def _written(case, folder: Path, address_dir: Path) -> dict[str, str]:
    """Every dictionary of the case OpenFOAM would read: system/, constant/ and 0/, coupling included."""
    foam_case = write_foam_case(case, folder, write_format="ascii", overwrite=True)
    with FoamExchange("unix", address_dir, timeout=5.0, fields=("U",), shared_memory=False) as exchange:
        entry = exchange.function_object(folder.parent / "libcouplerFoam.so")
        address = exchange.address
    write_coupling(foam_case, case, plugin=folder.parent / "libcouplerFoam.so", function_object=entry, reset="field")
    files = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file() and path.parent.name in ("system", "constant", "0") and path.name not in ("polyMesh",):
            files[str(path.relative_to(folder))] = path.read_bytes().decode("utf-8", "replace")
    files["<address>"] = address
    return files


def test_case_strings_never_reach_an_openfoam_dictionary(tmp_path: Path) -> None:
    require_openfoam()
    env = foam_environment()
    marker = tmp_path / "PWNED"
    payloads = _payloads(marker)
    plain = loads_case(SCENE.format(name='"plain"', description='""', cls='"D10"'), source="plain.toml")
    reference = _written(plain, tmp_path / "plain", tmp_path / "xp")
    dictionaries = [name for name in reference if name.startswith(("system/", "constant/"))]
    expanded = {name: _normal(_foam_dictionary(tmp_path / "plain" / name, env).replace(str(tmp_path / "plain"), ""))
                for name in dictionaries}
    accepted, refused = 0, 0
    for k, payload in enumerate(payloads):
        quoted = json.dumps(payload)  # a TOML basic string
        for label, text, overrides in (
            ("all", SCENE.format(name=quoted, description=quoted, cls=quoted), []),
            ("description", SCENE.format(name='"plain"', description=quoted, cls='"D10"'), []),
            ("class", SCENE.format(name='"plain"', description='""', cls=quoted), []),
            # --set: a value that is no TOML stays the raw string
            ("set", SCENE.format(name='"plain"', description='""', cls='"D10"'),
             [f"name={payload}", f"description={quoted}"]),
        ):
            try:
                case = loads_case(text, source=f"case{k}.toml", overrides=overrides)
            except CaseError as exc:  # refused by validation: one line, nothing written
                assert "\n" not in str(exc)
                refused += 1
                continue
            accepted += 1
            assert case.description == payload
            folder = tmp_path / f"c{k}{label}"
            files = _written(case, folder, tmp_path / f"x{k}{label}")
            for name, body in files.items():
                if name != "<address>":  # byte for byte the harmless case's dictionaries: no case string got in
                    assert _normal(body) == _normal(reference[name]), name
            for name in dictionaries:
                assert _normal(_foam_dictionary(folder / name, env).replace(str(folder), "")) == expanded[name], name
    print(f"{accepted} cases accepted (a description without a newline), {refused} refused by validation")
    # names and class names hold letters, digits and _ . + - only: every payload refused there (3
    # ways per payload); a description is one line of free text, written to no dictionary
    newline = sum("\n" in p for p in payloads)
    assert refused == 3 * len(payloads) + newline and accepted == len(payloads) - newline
    assert not marker.exists()


@pytest.mark.parametrize("folder", ['run "a"; #calc "1+1"; $HOME', "run {x}; evil 1; #include", "run ${FOAM_CASE} ("])
def test_a_run_folder_path_is_one_quoted_string_to_openfoam(tmp_path: Path, folder: str, request) -> None:
    """The exchange address (the run folder's path) with quotes, ``;``, braces, ``#`` and ``$``:
    OpenFOAM reads it back as exactly that string, and ``functions/coupler`` has only its own keys."""
    require_openfoam()
    env = foam_environment()
    plain = loads_case(SCENE.format(name='"plain"', description='""', cls='"D10"'), source="plain.toml")
    short = Path(tempfile.mkdtemp(prefix="cf"))  # a socket path fits in 100 characters
    address_dir = short / folder
    request.addfinalizer(lambda: shutil.rmtree(short, ignore_errors=True))
    files = _written(plain, tmp_path / "case", address_dir)
    control = tmp_path / "case" / "system" / "controlDict"
    address = subprocess.run(["foamDictionary", "-entry", "functions/coupler/address", "-value", str(control)],
                             env=env, capture_output=True, text=True, timeout=60)
    assert address.returncode == 0, address.stdout[-600:]
    assert address.stdout.strip() == quote(files["<address>"])
    assert files["<address>"] == str(address_dir / "coupler.sock")
    keys = subprocess.run(["foamDictionary", "-entry", "functions/coupler", "-keywords", str(control)],
                          env=env, capture_output=True, text=True, timeout=60)
    assert keys.returncode == 0, keys.stdout[-600:]
    assert set(keys.stdout.split()) == {"type", "libs", "transport", "address", "port", "timeout", "peerPid", "fields",
                                        "token"}
    top = subprocess.run(["foamDictionary", "-keywords", str(control)], env=env, capture_output=True, text=True,
                         timeout=60)
    assert "evil" not in top.stdout and "#" not in top.stdout and "$" not in top.stdout


@pytest.mark.parametrize("text", ['a\\"; #calc "1+1"; b', "ends in a backslash \\", "two\nlines", "tab\there", "\x7f"])
def test_strings_openfoam_cannot_hold_are_refused_by_the_writer(text: str) -> None:
    """A backslash would escape the closing quote (the rest read as entries); a newline is an
    OpenFOAM error: both are refused with one line, never written."""
    with pytest.raises(CouplerError) as info:
        dumps_foam(FoamFile({"object": "d"}, {"address": Quoted(text)}))
    assert "\n" not in str(info.value) and "cannot be written into an OpenFOAM dictionary" in str(info.value)
    with pytest.raises(CouplerError, match="not an OpenFOAM word"):
        dumps_foam(FoamFile({"object": "d"}, {"solver": "GAMG; #calc 1"}))


def test_a_backslash_or_newline_in_out_is_refused_before_the_run_folder(tmp_path: Path, capsys,
                                                                         monkeypatch) -> None:
    require_openfoam()
    from coupler.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "case.toml").write_text(SCENE.format(name='"plain"', description='""', cls='"D10"'))
    for out in ('runs/a\\"; #calc "1+1"; b', "runs/two\nlines"):
        capsys.readouterr()
        code = main(["run", "case.toml", "--out", out, "--set", 'coupling.fluid="openfoam"', "--set",
                     'coupling.dem="native"'])
        err = capsys.readouterr().err
        assert code == 2, err
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert "--out" in err and "backslash or a control character" in err
        assert sorted(os.listdir(tmp_path)) == ["case.toml"], "nothing may be left behind"
