"""Audit of the refusals: every ``raise <CouplerError family>(...)`` in coupler/ and whether a test names it.

Run as ``python -m tests.reliability.refusal_audit`` (``-v`` lists every site, ``-u`` only the untested
user-reachable ones). Not collected by pytest (no ``test_`` prefix). For each raise site it prints
``file:line``, the function, the literal fragments of its message (string constants and the constant
parts of f-strings, at least ``MIN_FRAGMENT`` characters after stripping) and whether some file under
tests/ holds one of those fragments, or some string literal of a test (a needle, same length rule) lies
inside one of them (``MIN_NEEDLE`` characters at least). The match is textual, so "tested" means "some test names the
message", a heuristic that can be fooled by a common phrase; "untested" is the useful list.

Untested sites are then split into user-reachable ones (a case file, a ``--set`` or a CLI argument
can trigger them: these need a reliability input) and internal ones, listed in ``INTERNAL`` with the
reason a user cannot reach them (misuse of a Python API, a state the validation already refuses
earlier, an engine protocol failure). A site that is in neither list is counted as user-reachable.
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
# a test's string literal counts as naming a message only from this length: shorter needles ("OpenFOAM",
# "must be > 0") occur in many messages and would mark untested sites as tested (8: 239 tested, 12: 154, 16: 117)
MIN_NEEDLE = 12
BASE = "CouplerError"

# "file:function" -> why a user cannot reach the raise from a case file, a --set or a CLI argument.
INTERNAL: dict[str, str] = {}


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
    needles = {f for f in literals if len(f) >= MIN_NEEDLE}
    for site in sites:
        # a message fragment quoted by a test, or a test's needle (a string literal) found in the message
        site.tested = any(fragment in test_text for fragment in site.fragments) or any(
            needle in fragment for fragment in site.fragments for needle in needles)
    return sites


def main(argv: list[str]) -> int:
    sites = audit()
    tested = [s for s in sites if s.tested]
    untested = [s for s in sites if not s.tested]
    internal = [s for s in untested if s.key in INTERNAL]
    reachable = [s for s in untested if s.key not in INTERNAL]
    no_literal = [s for s in sites if not s.fragments]
    if "-v" in argv:
        for s in sites:
            mark = "tested" if s.tested else ("internal" if s.key in INTERNAL else "UNTESTED")
            print(f"{mark:9s} {s.where} {s.function} {s.error} {s.fragments[:2]}")
    if "-u" in argv:
        for s in reachable:
            print(f"UNTESTED {s.where} {s.function} {s.error} {s.fragments[:3]}")
    if "-i" in argv:
        for s in internal:
            print(f"internal {s.where} {s.function}: {INTERNAL[s.key]}")
    stale = sorted(set(INTERNAL) - {s.key for s in sites})
    print(f"raise sites of the CouplerError family in coupler/: {len(sites)}")
    print(f"  with no literal message fragment (never matchable): {len(no_literal)}")
    print(f"  tested (a fragment appears in tests/): {len(tested)}")
    print(f"  untested: {len(untested)}")
    print(f"    internal (reason in INTERNAL): {len(internal)}")
    print(f"    user-reachable, no test: {len(reachable)}")
    if stale:
        print(f"INTERNAL entries matching no site: {stale}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
