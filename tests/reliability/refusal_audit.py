"""Audit of the refusals: every ``raise <CouplerError family>(...)`` in coupler/ and whether a test names it.

Run as ``python -m tests.reliability.refusal_audit`` (``-v`` lists every site, ``-u`` only the untested
user-reachable ones). Not collected by pytest (no ``test_`` prefix). For each raise site it prints
``file:line``, the function, the literal fragments of its message (string constants and the constant
parts of f-strings, at least ``MIN_FRAGMENT`` characters after stripping) and whether some file under
tests/ holds one of those fragments, or some string literal of a test (a needle) lies inside one of
them (``MIN_NEEDLE`` characters at least, with a space). The match is textual, so "tested" means "some test names the
message", a heuristic that can be fooled by a common phrase; "untested" is the useful list.

Untested sites are then split into user-reachable ones (a case file, a ``--set`` or a CLI argument
can trigger them: these need a reliability input), internal ones, listed in ``INTERNAL`` with the
reason a user cannot reach them (misuse of a Python API, a value the schema or an earlier check refuses
first), and failures of an external code, the installation or the OS, listed in ``ENVIRONMENT`` (user
visible, but no bad input triggers them). A site in neither list counts as user-reachable.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGE = REPO / "coupler"
TESTS = REPO / "tests"
MIN_FRAGMENT = 8
# a test's string literal counts as naming a message only from this length and if it holds a space (a phrase,
# not a bare key name): shorter needles ("OpenFOAM", "must be > 0") and key names ("boundaries.z_min") occur in
# many messages and would mark untested sites as tested
MIN_NEEDLE = 12
BASE = "CouplerError"

# Keys: "file:function" (every untested site of that function) or "file:function:text" (only the sites whose
# message fragments contain text). The value is the short reason.

# why a user cannot reach the raise from a case file, a --set or a CLI argument (misuse of a Python API,
# or a value the case schema or an earlier check already refuses, with the refusing check named)
SCHEMA = "the case schema refuses it first"
INTERNAL: dict[str, str] = {
    "coupler/analysis/compare.py:compare_runs:at least one": "argparse (nargs='+') demands a run folder",
    "coupler/contact_law.py:check_dem_step": f"time.dem_dt <= 0: {SCHEMA} (PositiveFloat)",
    "coupler/contact_law.py:__post_init__": f"contact.* stiffness, restitution, friction: {SCHEMA} (> 0, <= 1, >= 0)",
    "coupler/coupling/participant.py:check_name": "field names come from the loop, not from a case",
    "coupler/coupling/participant.py:set_substep_dt": "loop protocol (the DEM step is set before initialize)",
    "coupler/coupling/solid_map.py": "SolidMap is built by the loop from valid ids and the fluid's locations",
    "coupler/coupling/step.py:__init__": f"coupling.force_model and coupling.reset are Literal keys: {SCHEMA}",
    "coupler/foam/case_writer.py:select_solver": "the OpenFOAM writer runs only for a scene with a fluid",
    "coupler/foam/case_writer.py:write_foam_case:write_format": "a Python argument (the runner passes binary)",
    "coupler/foam/dictionary.py": "dictionary writer API: its values come from coupler's own case writer; case "
                                  "strings reach it only after the name/path checks (tested by the injection tests)",
    "coupler/foam/exchange.py:__init__:transport": f"coupling.transport is a Literal key: {SCHEMA}",
    "coupler/foam/exchange.py:__init__:socket path": "the OpenFOAM participant moves the exchange to a short "
                                                     "private folder when the run folder's path is too long",
    "coupler/foam/exchange.py:send_solid": "exchange API: the loop sends alpha and density it computed",
    "coupler/foam/exchange.py:_require_geometry": "exchange API call order",
    "coupler/foam/fields.py": "field file API: coupler reads and writes its own and OpenFOAM's files",
    "coupler/foam/mesh.py": "mesh API: shapes from coupler's own grid; boundary types are Literal keys",
    "coupler/foam/participant.py:cell_lattice": "participant API call order",
    "coupler/foam/participant.py:advance:initialize": "participant API call order",
    "coupler/foam/participant.py:advance:dt must be": "the loop's step, checked finite and > 0 by the schema",
    "coupler/foam/participant.py:write": "participant API: the loop writes fractions and densities it computed",
    "coupler/foam/participant.py:advance:solid_density": "participant API: the loop's own solid fields",
    "coupler/foam/participant.py:get_state": "participant API call order",
    "coupler/foam/participant.py:set_state:openfoam": "checkpoint state written by get_state (resume checks "
                                                       "the checkpoint's format and keys first)",
    "coupler/foam/participant.py:set_state:no written time folder": "checkpoint written by get_state",
    "coupler/foam/participant.py:initialize:needs a [fluid]": "the runner makes an OpenFOAM fluid only with a fluid",
    "coupler/foam/runner.py:run_solver": "coupling.ranks >= 1: the schema refuses 0",
    "coupler/grains.py": "Grain API; the schema refuses bad classes (shape, axes order, diameter, density) "
                         "before templates are built",
    "coupler/liggghts/participant.py:initialize": "the runner makes a DEM only for a scene with grains",
    "coupler/liggghts/participant.py:_dem": "participant API call order",
    "coupler/liggghts/participant.py:_require": "participant API call order",
    "coupler/liggghts/participant.py:set_substep_dt": "the loop only shortens the DEM step",
    "coupler/liggghts/participant.py:set_state": "checkpoint of the same case (resume refuses a changed case)",
    "coupler/liggghts/run.py": "Python entry point run_liggghts; the CLI runs through Simulation",
    "coupler/liggghts/session.py:exchange": "session API call order",
    "coupler/liggghts/session.py:set_timestep": "the loop's DEM step, > 0 by the schema",
    "coupler/liggghts/writer.py:write_input:mass_properties": "a Python argument, not a case key",
    "coupler/liggghts/writer.py:write_input:exceeds": "dt is passed by the participant from the case's DEM step "
                                                      "(a too large time.dem_dt is refused by the preflight)",
    "coupler/native/dem/model.py:__init__:upper must exceed": f"domain.upper <= lower: {SCHEMA} (box-inverted)",
    "coupler/native/dem/model.py:from_case": f"contact.normal_stiffness <= 0: {SCHEMA} (PositiveFloat)",
    "coupler/native/participants.py:_force_density": "participant API: the loop keeps the stress it asks for",
    "coupler/native/fluid.py:__init__": "fluid API: grid and boundaries are built from one case",
    "coupler/native/fluid.py:from_case": "the runner makes a fluid only for a scene with a fluid",
    "coupler/native/grid.py": "grid API: built from a validated domain",
    "coupler/native/pressure.py:_dispatch": f"fluid.pressure_solver is a Literal key: {SCHEMA}",
    "coupler/native/simulation.py:__post_init__": "RigidBodies API: motion is set by coupler",
    "coupler/native/simulation.py:run_coupled": "Python entry point; the CLI runs through Simulation",
    "coupler/native/solid.py": "solid-fraction API: ids, sub-steps and arrays come from the loop",
    "coupler/native/turbulence.py": f"turbulence.model and smagorinsky_constant: {SCHEMA} (must be one of, <= 0.5)",
    "coupler/runner.py:engine_for": "unreachable: ENGINES holds every pairing and validation refuses a scene "
                                    "with neither fluid nor grains",
    "coupler/simulation.py:make_dem": f"coupling.dem is a Literal key: {SCHEMA}",
    "coupler/simulation.py:make_fluid": f"coupling.fluid is a Literal key: {SCHEMA}",
}

# failures of an external code, of the installation or of the operating system: user-visible (exit 2 or 3),
# but not caused by a case, a --set or an argument, so no bad input can trigger them here
ENVIRONMENT: dict[str, str] = {
    "coupler/foam/case_writer.py:_template": "a broken installation (template file missing)",
    "coupler/foam/exchange.py:_check_process": "an OpenFOAM rank died",
    "coupler/foam/exchange.py:_recv_exact": "OpenFOAM closed the connection",
    "coupler/foam/exchange.py:_send_message": "OpenFOAM closed the connection",
    "coupler/foam/exchange.py:_receive_message": "a malformed or truncated frame (loopback bullet of issue 16)",
    "coupler/foam/exchange.py:accept": "a forged HELLO, a rank that does not connect, a decomposition mismatch",
    "coupler/foam/exchange.py:_protocol": "OpenFOAM sent an unexpected message",
    "coupler/foam/exchange.py:request_write": "a malformed reply of OpenFOAM",
    "coupler/foam/exchange.py:request_fields": "a malformed reply of OpenFOAM",
    "coupler/foam/exchange.py:receive": "a malformed state message of OpenFOAM",
    "coupler/foam/participant.py:_lattice_order": "OpenFOAM's mesh is not the box lattice",
    "coupler/foam/participant.py:initialize": "plugin missing or OpenFOAM's cell count differs",
    "coupler/foam/participant.py:_start_solver": "solver missing from the installation",
    "coupler/foam/participant.py:_advance_own_clock": "OpenFOAM ignored the requested step",
    "coupler/foam/participant.py:advance:OpenFOAM reached": "OpenFOAM did not apply the requested deltaT",
    "coupler/foam/participant.py:set_state:restarted": "OpenFOAM restarted at another time",
    "coupler/foam/runner.py": "OpenFOAM environment, mpirun or a program missing, or a program failed",
    "coupler/foam/setup.py": "`coupler setup` build steps (apt sources, wmake)",
    "coupler/liggghts/library.py": "LIGGGHTS library or its input failed",
    "coupler/liggghts/session.py:__init__": "LIGGGHTS inserted other bodies than asked",
    "coupler/liggghts/session.py:fill": "LIGGGHTS failed to fill the region",
    "coupler/liggghts/writer.py:write_input:template": "a broken installation (input template missing)",
    "coupler/rundir.py:create_run_dir:cannot remove": "the OS refuses to remove a folder (root in CI removes all)",
}

# sites whose message holds no literal fragment: "file:function" -> the reliability inputs that hit them
COVERED_BY: dict[str, tuple[str, ...]] = {
    "coupler/analysis/compare.py:read_measurements": ("measurements-not-a-number", "measurements-missing"),
}


@dataclass
class Site:
    path: str
    line: int
    function: str
    error: str
    fragments: list[str]
    tested: bool = False

    @property
    def where(self) -> str:
        return f"{self.path}:{self.line}"

    @property
    def key(self) -> str:
        return f"{self.path}:{self.function}"


def _reason(site: Site, table: dict[str, str]) -> str | None:
    """The reason ``table`` gives for ``site``: by file, by file:function, or by file:function:text."""
    for key, reason in table.items():
        parts = key.split(":", 2)
        if parts[0] != site.path or (len(parts) > 1 and parts[1] != site.function):
            continue
        if len(parts) == 3 and not any(parts[2] in f for f in site.fragments):
            continue
        return reason
    return None


def _error_classes(files: list[Path]) -> set[str]:
    """The names of CouplerError and of every class in coupler/ deriving from it (transitively)."""
    bases: dict[str, set[str]] = {}
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                bases[node.name] = {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in node.bases}
    family = {BASE}
    grew = True
    while grew:
        grew = False
        for name, parents in bases.items():
            if name not in family and parents & family:
                family.add(name)
                grew = True
    return family


def _fragments(node: ast.AST) -> list[str]:
    found: list[str] = []
    for sub in ast.walk(node):
        if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
            text = sub.value.strip(" :;,.'\"()[]")
            if len(text) >= MIN_FRAGMENT:
                found.append(text)
    return found


def _sites(path: Path, family: set[str]) -> list[Site]:
    tree = ast.parse(path.read_text())
    rel = str(path.relative_to(REPO))
    sites: list[Site] = []
    local_messages: dict[str, list[str]] = {}

    def visit(node: ast.AST, function: str) -> None:
        for child in ast.iter_child_nodes(node):
            name = function
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = child.name if function == "<module>" else f"{function}.{child.name}"
            if isinstance(child, ast.Assign) and len(child.targets) == 1 and isinstance(child.targets[0], ast.Name):
                local_messages[child.targets[0].id] = _fragments(child.value)
            if isinstance(child, ast.Raise) and isinstance(child.exc, ast.Call):
                func = child.exc.func
                error = func.id if isinstance(func, ast.Name) else getattr(func, "attr", "")
                if error in family:
                    fragments = [f for arg in child.exc.args for f in _fragments(arg)]
                    for arg in child.exc.args:  # a message built in a variable just before the raise
                        if isinstance(arg, ast.Name):
                            fragments += local_messages.get(arg.id, [])
                    sites.append(Site(rel, child.lineno, function, error, fragments))
            visit(child, name)

    visit(tree, "<module>")
    return sites


def audit() -> list[Site]:
    files = sorted(PACKAGE.rglob("*.py"))
    family = _error_classes(files)
    sites = [site for path in files for site in _sites(path, family)]
    test_files = [p for p in sorted(TESTS.rglob("*.py")) if p.name != Path(__file__).name]
    test_text = "\n".join(p.read_text(errors="replace") for p in test_files)
    literals = (f for p in test_files for f in _fragments(ast.parse(p.read_text(errors="replace"))))
    needles = {f for f in literals if len(f) >= MIN_NEEDLE and " " in f}
    for site in sites:
        if not site.fragments and site.key in COVERED_BY:
            site.tested = all(f'"{name}"' in test_text for name in COVERED_BY[site.key])
            continue
        # a message fragment quoted by a test, or a test's needle (a string literal) found in the message
        site.tested = any(fragment in test_text for fragment in site.fragments) or any(
            needle in fragment for fragment in site.fragments for needle in needles)
    return sites


def main(argv: list[str]) -> int:
    sites = audit()
    tested = [s for s in sites if s.tested]
    untested = [s for s in sites if not s.tested]
    internal = [s for s in untested if _reason(s, INTERNAL)]
    environment = [s for s in untested if not _reason(s, INTERNAL) and _reason(s, ENVIRONMENT)]
    reachable = [s for s in untested if s not in internal and s not in environment]
    no_literal = [s for s in sites if not s.fragments]

    def mark(s: Site) -> str:
        if s.tested:
            return "tested"
        return "internal" if s in internal else ("environ" if s in environment else "UNTESTED")

    for s in sites:
        shown = mark(s)
        wanted = "-v" in argv or (shown == "UNTESTED" and "-u" in argv)
        if wanted or (shown in ("internal", "environ") and "-i" in argv):
            why = _reason(s, INTERNAL) or _reason(s, ENVIRONMENT) or ""
            print(f"{shown:9s} {s.where} {s.function} {s.error} {s.fragments[:2]} {why}")
    stale = [k for k in (*INTERNAL, *ENVIRONMENT) if not any(_reason(s, {k: "x"}) for s in sites)]
    print(f"raise sites of the CouplerError family in coupler/: {len(sites)}")
    print(f"  with no literal message fragment: {len(no_literal)} (matched through COVERED_BY where listed)")
    print(f"  tested (a test names a fragment of the message): {len(tested)}")
    print(f"  untested: {len(untested)}")
    print(f"    internal (misuse of a Python API, or refused earlier; reason in INTERNAL): {len(internal)}")
    print(f"    external code, installation or OS failure (reason in ENVIRONMENT): {len(environment)}")
    print(f"    user-reachable from a case, a --set or an argument, no test: {len(reachable)}")
    if stale:
        print(f"classification keys matching no site: {stale}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
