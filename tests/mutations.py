"""Mutation check: does the suite catch a one-line break of a core formula? (issue 14 item 1)

Each entry of :data:`MUTATIONS` is a one-line source replacement (the old text must occur
exactly once in its file) and the test files that ought to catch it. For each, the script
copies the repository (the files git tracks or would track) into a scratch folder, applies
the replacement there, runs pytest on those files in the copy, and reports which tests
failed and whether each failure looks like a blow-up (NaN, overflow, a speed limit hit)
rather than a quantitative assertion. The working tree is never touched.

Not collected by pytest (the name does not start with ``test_``). Run from the repository:

    python3 tests/mutations.py                  # every mutation
    python3 tests/mutations.py zeta-pi2         # by name
    python3 tests/mutations.py --list
    python3 tests/mutations.py --baseline zeta-pi2   # also run the tests unmutated first

Add an entry to :data:`MUTATIONS` to check another formula. Exit status 1 if a mutation was
caught by blow-ups only or not at all, 2 if one could not be applied.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: Words in a failure message that mark a blow-up rather than a quantitative miss.
BLOW_UP_MARKERS = ("nan", "inf ", "infinite", "overflow", "blow-up", "blew up", "floatingpointerror",
                   "exceeds fluid.max_velocity", "max_velocity")


@dataclass(frozen=True)
class Mutation:
    """One-line source replacement and the tests that should catch it.

    Attributes
    ----------
    name : str
        Short id for the command line.
    path : str
        File, relative to the repository root.
    old, new : str
        The exact text (found once) and its replacement.
    tests : tuple of str
        pytest targets (files or node ids) relative to the repository root.
    why : str
        What the mutation breaks.
    """

    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]
    why: str = ""


DEM_TESTS = ("tests/unit/test_dem_kernels.py", "tests/unit/test_dem_contacts.py", "tests/unit/test_dem_step_rule.py",
             "tests/validation/test_dem_collision.py", "tests/validation/test_dem_restitution_phase.py")
#: The fast coupled tests; the settling tests (minutes each on two shared cores) are left out:
#: add "tests/validation/test_coupled_settling.py" for a full check.
COUPLED_TESTS = ("tests/unit/test_solid_reset.py", "tests/unit/test_solid_force.py",
                 "tests/validation/test_coupled_archimedes.py", "tests/validation/test_coupled_conservation.py",
                 "tests/validation/test_coupled_rotation.py")

MUTATIONS: tuple[Mutation, ...] = (
    Mutation(
        name="zeta-pi2",
        path="coupler/contact_law.py",
        old="return -log_e / math.sqrt(math.pi**2 + log_e**2)",
        new="return -log_e / math.sqrt(math.pi + log_e**2)",
        tests=DEM_TESTS,
        why="damping ratio from restitution, zeta(e) = -ln e / sqrt(pi^2 + ln^2 e), pi^2 -> pi",
    ),
    Mutation(
        name="step-rule-tc5",
        path="coupler/contact_law.py",
        old="DT_FRACTION_MAX = 0.05",
        new="DT_FRACTION_MAX = 0.2",
        tests=("tests/unit/test_dem_step_rule.py",),
        why="the DEM step limit t_c/20 -> t_c/5 (the LIGGGHTS writer's old limit)",
    ),
    Mutation(
        name="onset-sampled",
        path="coupler/native/dem/contact_kernels.py",
        old="    if dt <= 0.0 or history.shape[0] < HISTORY:",
        new="    if True:",
        tests=("tests/validation/test_dem_restitution_phase.py",),
        why="the plain law sampled at t, also at onset and separation (the force before issue 14 item 5)",
    ),
    Mutation(
        name="onset-untreated",
        path="coupler/native/dem/contact_kernels.py",
        old="    elif un > 0.0 and delta < un * dt:",
        new="    elif False:",
        tests=("tests/validation/test_dem_restitution_phase.py",),
        why="no onset treatment: the step recursion started from the free-flight overlap of the previous step",
    ),
    Mutation(
        name="exit-untreated",
        path="coupler/native/dem/contact_kernels.py",
        old="        if d_next < 0.0:",
        new="        if False:",
        tests=("tests/validation/test_dem_restitution_phase.py",),
        why="no separation treatment of the linear spring-dashpot (Hooke)",
    ),
    Mutation(
        name="rolling-torque-half",
        path="coupler/native/dem/contact_kernels.py",
        old="mag = min(mu_roll * f_normal * r_eff, inertia_eff",
        new="mag = min(0.5 * mu_roll * f_normal * r_eff, inertia_eff",
        tests=("tests/unit/test_dem_contacts.py",),
        why="rolling resistance mu_r F_n R* halved",
    ),
    Mutation(
        name="shear-history-dropped",
        path="coupler/native/dem/neighbours_kernels.py",
        old="                    new_shear[k, c] = old_shear[p, c]",
        new="                    new_shear[k, c] = 0.0 * old_shear[p, c]",
        tests=("tests/unit/test_dem_contacts.py",),
        why="the tangential history (and the last normal force) lost at a Verlet-list rebuild",
    ),
    Mutation(
        name="periodic-no-image",
        path="coupler/native/dem/contact_kernels.py",
        old="        return d - length * np.floor(d / length + 0.5)",
        new="        return d",
        tests=("tests/unit/test_dem_contacts.py",),
        why="pair forces without the minimum image across a periodic boundary",
    ),
    Mutation(
        name="coupling-force-sign",
        path="coupler/native/simulation.py",
        old="exchange = tuple(rho_face[a] * (u_p[a] - after[a]) / dt for a in range(3))",
        new="exchange = tuple(rho_face[a] * (after[a] - u_p[a]) / dt for a in range(3))",
        tests=COUPLED_TESTS,
        why="the exchange force (momentum the reset takes from the fluid) with its sign flipped",
    ),
    Mutation(
        name="a3-70-weight",
        path="coupler/native/solid.py",
        old="m_f = rho_f * (1.0 - alpha)",
        new="m_f = rho_f * (1.0 + alpha)",
        tests=COUPLED_TESTS,
        why="the fluid weight of the mass-weighted reset, Eq. (A.3.70): (1 - alpha) -> (1 + alpha)",
    ),
)


def _copy_repository(destination: Path) -> None:
    """Copy the files git tracks or would track (no caches, no build outputs) into ``destination``."""
    listed = subprocess.run(["git", "-C", str(REPO), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                            check=True, capture_output=True).stdout.decode().split("\0")
    for name in listed:
        if not name:
            continue
        source = REPO / name
        if not source.is_file():
            continue
        target = destination / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target)


def _apply(root: Path, mutation: Mutation) -> str | None:
    """Apply the mutation in the copy; the reason if it cannot be applied."""
    path = root / mutation.path
    if not path.is_file():
        return f"{mutation.path} does not exist"
    text = path.read_text()
    count = text.count(mutation.old)
    if count != 1:
        return f"the old text occurs {count} times in {mutation.path} (expected once)"
    path.write_text(text.replace(mutation.old, mutation.new))
    return None


def _run_tests(root: Path, tests: tuple[str, ...], label: str) -> tuple[list[tuple[str, str]], int, float]:
    """Run pytest in ``root``; (failed node id, message) pairs, number of tests, wall seconds."""
    report = root / f".mutation-{label}.xml"
    env = dict(os.environ, PYTHONPATH=str(root), PYTHONDONTWRITEBYTECODE="1")
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                    f"--junitxml={report}", *tests], cwd=root, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - started
    failed: list[tuple[str, str]] = []
    total = 0
    if not report.exists():
        return [("<pytest did not run>", "")], 0, wall
    for case in ET.parse(report).getroot().iter("testcase"):
        total += 1
        for tag in ("failure", "error"):
            node = case.find(tag)
            if node is not None:
                message = (node.get("message") or "") + "\n" + (node.text or "")
                failed.append((f"{case.get('classname')}::{case.get('name')}", message))
                break
    return failed, total, wall


def _is_blow_up(message: str) -> bool:
    text = message.lower()
    return any(marker in text for marker in BLOW_UP_MARKERS)


def check(mutation: Mutation, baseline: bool) -> int:
    """Run one mutation; 0 caught by a quantitative test, 1 not caught (or only by blow-ups), 2 not applied."""
    print(f"== {mutation.name}: {mutation.why}")
    print(f"   {mutation.path}: {mutation.old!r} -> {mutation.new!r}")
    with tempfile.TemporaryDirectory(prefix=f"mutation-{mutation.name}-") as scratch:
        root = Path(scratch)
        _copy_repository(root)
        if baseline:
            failed, total, wall = _run_tests(root, mutation.tests, "baseline")
            print(f"   baseline: {total - len(failed)}/{total} pass ({wall:.0f} s)")
            for node, _ in failed:
                print(f"     already failing: {node}")
        reason = _apply(root, mutation)
        if reason is not None:
            print(f"   NOT APPLIED: {reason}")
            return 2
        failed, total, wall = _run_tests(root, mutation.tests, "mutant")
    quantitative = [node for node, message in failed if not _is_blow_up(message)]
    blow_ups = [node for node, message in failed if _is_blow_up(message)]
    print(f"   {len(failed)} of {total} tests failed ({wall:.0f} s): {len(quantitative)} quantitative, "
          f"{len(blow_ups)} blow-up")
    for node in quantitative:
        print(f"     caught by {node}")
    for node in blow_ups:
        print(f"     blow-up in {node}")
    verdict = "CAUGHT" if quantitative else ("BLOW-UP ONLY" if blow_ups else "NOT CAUGHT")
    print(f"   {verdict}")
    return 0 if quantitative else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="mutations to run (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutations and exit")
    parser.add_argument("--baseline", action="store_true", help="run the tests unmutated first")
    args = parser.parse_args(argv)
    by_name = {m.name: m for m in MUTATIONS}
    if args.list:
        for m in MUTATIONS:
            print(f"{m.name:24s} {m.path}: {m.why}")
        return 0
    unknown = [n for n in args.names if n not in by_name]
    if unknown:
        parser.error(f"unknown mutation(s) {unknown}; valid: {sorted(by_name)}")
    worst = 0
    for name in args.names or list(by_name):
        worst = max(worst, check(by_name[name], args.baseline))
    return worst


if __name__ == "__main__":
    raise SystemExit(main())
