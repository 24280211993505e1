"""One-line mutations of the native fluid, each applied to a scratch copy of the repository, and
the tests that must catch them (issue 15, item 1).

For each mutation: copy the working tree (without .git and caches) to a temporary directory,
replace one line, run the named tests there (``PYTHONPATH`` = the copy) and read the JUnit report.
A mutation is *caught* when at least one test fails for a reason other than a blow-up (a
``CouplerError`` "blow-up" or a non-finite field): a test that only notices the run exploding
says nothing about the size of the error.

    python3 benchmarks/fluid_mutations.py            # all
    python3 benchmarks/fluid_mutations.py one_sided_face_density smagorinsky_x2

Prints one line per mutation and ``RESULT fluid_mutations_caught=<caught>/<total>``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutation:
    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


MUTATIONS = (
    Mutation(
        "one_sided_face_density",
        "coupler/native/pressure.py",
        "rho_face[tuple(inner)] = 0.5 * (rho_ccc[tuple(lo)] + rho_ccc[tuple(hi)])",
        "rho_face[tuple(inner)] = rho_ccc[tuple(lo)]",
        ("tests/unit/test_pressure_stencil.py",),
    ),
    Mutation(
        "one_sided_momentum_face_density",
        "coupler/native/fluid_kernels.py",
        "rho_face = 0.5 * (rhop[I - 1, J, K] + rhop[I, J, K])",
        "rho_face = rhop[I, J, K]",
        ("tests/unit/test_fluid_oracles.py",),
    ),
    Mutation(
        "smagorinsky_x2",
        "coupler/native/turbulence.py",
        "length = self.constant * self.filter_width(grid)",
        "length = 2.0 * self.constant * self.filter_width(grid)",
        ("tests/unit/test_fluid_oracles.py", "tests/validation/test_fluid_isotropic_decay.py"),
    ),
    Mutation(
        "smagorinsky_half",
        "coupler/native/turbulence.py",
        "length = self.constant * self.filter_width(grid)",
        "length = 0.5 * self.constant * self.filter_width(grid)",
        ("tests/unit/test_fluid_oracles.py", "tests/validation/test_fluid_isotropic_decay.py"),
    ),
    Mutation(
        "surface_tension_unsmoothed_curvature",
        "coupler/native/free_surface.py",
        "self, alpha_ccc: FloatArray, sigma: float, smoothing: int = 2",
        "self, alpha_ccc: FloatArray, sigma: float, smoothing: int = 0",
        ("tests/validation/test_fluid_surface_tension.py",),
    ),
    Mutation(
        "surface_tension_curvature_sign",
        "coupler/native/free_surface.py",
        "kappa = -sum(np.gradient(normals[a], grid.spacing[a], axis=a) for a in active)",
        "kappa = sum(np.gradient(normals[a], grid.spacing[a], axis=a) for a in active)",
        ("tests/validation/test_fluid_surface_tension.py",),
    ),
)

MUTATIONS += (
    Mutation(
        "no_momentum_advection",
        "coupler/native/fluid_kernels.py",
        "out[i, j, k] = -advection + viscous + body_x - pressure",
        "out[i, j, k] = viscous + body_x - pressure",
        ("tests/validation/test_fluid_dam_break.py", "-k", "matches_martin_moyce"),
    ),
    Mutation(
        "inflow_depth_one_percent_low",
        "coupler/native/fluid_boundaries.py",
        "            level = b.base + b.depth\n",
        "            level = b.base + 0.99 * b.depth\n",
        ("tests/validation/test_fluid_flume_boundaries.py",),
    ),
)

BLOW_UP_MARKERS = ("blow-up", "not finite")


def _copy_tree(dest: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT, check=True,
        capture_output=True, text=True,
    ).stdout.split("\n")
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            target = dest / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target)


def run_mutation(mutation: Mutation) -> tuple[bool, list[str]]:
    """Apply one mutation in a scratch copy and run its tests; returns (caught, failure lines)."""
    with tempfile.TemporaryDirectory(prefix=f"mut_{mutation.name}_") as tmp:
        scratch = Path(tmp)
        _copy_tree(scratch)
        target = scratch / mutation.path
        text = target.read_text()
        if text.count(mutation.old) != 1:
            count = text.count(mutation.old)
            raise SystemExit(f"{mutation.name}: the line to mutate occurs {count} times in {mutation.path}")
        target.write_text(text.replace(mutation.old, mutation.new))
        report = scratch / "junit.xml"
        env = dict(os.environ, PYTHONPATH=str(scratch), NUMBA_CACHE_DIR=str(scratch / ".numba"))
        subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={report}", *mutation.tests],
            cwd=scratch, env=env, capture_output=True, text=True,
        )
        failures = []
        caught = False
        for case in ET.parse(report).getroot().iter("testcase"):
            for tag in ("failure", "error"):
                node = case.find(tag)
                if node is None:
                    continue
                message = (node.get("message") or "") + (node.text or "")
                blow_up = any(marker in message for marker in BLOW_UP_MARKERS)
                caught = caught or not blow_up
                kind = "blow-up" if blow_up else "assertion"
                failures.append(f"{case.get('name')} ({kind}): {(node.get('message') or '').splitlines()[0][:100]}")
        return caught, failures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="*", help="mutations to run (default: all)")
    args = parser.parse_args()
    chosen = [m for m in MUTATIONS if not args.names or m.name in args.names]
    caught_count = 0
    for mutation in chosen:
        caught, failures = run_mutation(mutation)
        caught_count += caught
        print(f"{mutation.name:40s} {'CAUGHT' if caught else 'MISSED'} by {len(failures)} failing test(s)")
        for line in failures[:4]:
            print(f"    {line}")
    print(f"RESULT fluid_mutations_caught={caught_count}/{len(chosen)}")


if __name__ == "__main__":
    main()
