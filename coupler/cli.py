"""The ``coupler`` command: parses, calls, prints; no physics here.

Verbs: ``validate``, ``new``, ``grains``, ``doctor``, ``run``, ``setup``, ``report``, ``compare``, ``repair``.
Every verb that takes a case takes ``--set KEY=VALUE`` (repeatable, dotted key paths).

Every failure prints one line on stderr, ``coupler: error: ...``, naming what was being done
and why, without a traceback (``--debug`` shows it). Exit status: 2 bad input (a refused case,
path or setting, an OSError on a named path, a case too big for this machine), 3 an external
code failed (OpenFOAM, LIGGGHTS), 1 an unexpected error (the line says where the full
traceback was written: the run's ``run.log``, else a file in the temporary folder), 130 and
128 + N when stopped by SIGINT or signal N (SIGTERM, SIGHUP, SIGQUIT raise into the normal
cleanup, so ``results.h5`` is closed and opens with plain h5py).
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import traceback
from collections.abc import Sequence
from pathlib import Path

from coupler.errors import CouplerError, ExternalCodeError
from coupler.signals import Terminated, pending_signal, signals_raise

__all__ = ["main", "build_parser", "shipped_cases"]

REPO_ROOT = Path(__file__).resolve().parents[1]
CASES_DIR = REPO_ROOT / "cases"


def shipped_cases() -> dict[str, Path]:
    """Shipped case files by name (``cases/*.toml``)."""
    return {p.stem: p for p in sorted(CASES_DIR.glob("*.toml"))}


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a case key (dotted path, e.g. grains.count=200); repeatable",
    )


_DEBUG_HELP = "show the full traceback of a failure (after the one-line error)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coupler", description="A numerical moving-bed flume for gravel-bed rivers.")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    sub = parser.add_subparsers(dest="verb")

    p = sub.add_parser("validate", help="validate case files")
    p.add_argument("cases", nargs="+", type=Path)
    _add_set(p)

    p = sub.add_parser("new", help="copy a shipped case into a new run folder")
    p.add_argument("template", help=f"shipped case name ({', '.join(shipped_cases()) or 'none'}) or a .toml path")
    p.add_argument("directory", type=Path)

    p = sub.add_parser("grains", help="list grain classes: volume, mass, principal moments, Corey factor")
    p.add_argument("case", nargs="?", type=Path, help="a case (default: the five thesis classes)")
    _add_set(p)

    sub.add_parser("doctor", help="report Python packages, numba threads, OpenFOAM, LIGGGHTS and the plugin")

    p = sub.add_parser("run", help="run a case, or continue a run from its last checkpoint (--resume RUN_DIR)")
    p.add_argument("case", type=Path, nargs="?", help="the case file (not with --resume)")
    # A str, not a Path: Path("") is "." and an empty --out must be refused, not read as the current directory.
    p.add_argument("--out", help="run folder (must not exist unless --force)")
    p.add_argument("--force", action="store_true", help="replace an earlier run folder that coupler made")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR",
                   help="continue RUN_DIR from its last checkpoint; --set may change time.end and output.* only")
    _add_set(p)

    p = sub.add_parser("report", help="the thesis's chapter-6 analyses of a run as HTML (+ report.json)")
    p.add_argument("run_dir", type=Path, help="a run folder holding results.h5")
    p.add_argument("--out", type=Path, default=None, help="HTML file (default RUN_DIR/report.html)")
    p.add_argument("--from", dest="t_from", type=float, default=None, metavar="T", help="window start (s)")
    p.add_argument("--to", dest="t_to", type=float, default=None, metavar="T", help="window end (s)")

    p = sub.add_parser("compare", help="compare runs with the first, and with measurements; exit 1 if any is flagged")
    p.add_argument("runs", nargs="+", type=Path, help="run folders; the first is the reference")
    p.add_argument("--measurements", type=Path, default=None, metavar="FILE.csv",
                   help="CSV with columns t, quantity, value[, uncertainty]")
    p.add_argument("--tolerance", type=float, default=0.05, metavar="X", help="relative difference flagged (0.05)")
    p.add_argument("--out", type=Path, default=None, help="HTML file (default: compare.html in the reference run)")

    p = sub.add_parser("setup", help="install OpenFOAM/LIGGGHTS and build the OpenFOAM plugin")
    p.add_argument("setup_args", nargs=argparse.REMAINDER, help="arguments passed to the setup step")

    p = sub.add_parser("repair", help="make a crashed run's results.h5 open with plain h5py (no h5clear needed)")
    p.add_argument("run_dir", type=Path, help="the run folder (or its results.h5)")

    for verb_parser in sub.choices.values():
        verb_parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=_DEBUG_HELP)
    return parser


def _validate(args: argparse.Namespace) -> int:
    from coupler.case import load_case
    from coupler.checks import estimate_memory, format_bytes, memory_limit
    from coupler.feed import check_feed
    from coupler.placement import initial_run_results

    failures = 0
    for path in args.cases:
        try:
            case = load_case(path, args.overrides)
            if case.grains is not None and case.grains.initial is not None:
                initial_run_results(case)  # the earlier run the grains come from must be there
            check_feed(case)
        except CouplerError as exc:
            print(f"coupler: error: {_one_line(exc)}", file=sys.stderr)
            failures += 1
            continue
        scene = " + ".join(part for part, on in (("fluid", case.has_fluid), ("grains", case.has_grains)) if on)
        shape = "x".join(str(n) for n in case.domain.shape)
        engines = "+".join(e for e, on in ((case.coupling.fluid_engine, case.has_fluid),
                                           (case.coupling.dem_engine, case.has_grains)) if on)
        est = estimate_memory(case)
        print(
            f"{path}: ok ({case.name}: {scene}, {shape} = {est.cells} cells, {est.spheres} spheres, memory about "
            f"{format_bytes(est.bytes)} of {format_bytes(memory_limit())}, engines {engines})"
        )
    return 2 if failures else 0


def _new(args: argparse.Namespace) -> int:
    cases = shipped_cases()
    source = cases.get(args.template)
    if source is None:
        candidate = Path(args.template)
        if candidate.is_file():
            source = candidate
        else:
            raise CouplerError(f"new: unknown template '{args.template}' (shipped: {', '.join(cases)})")
    dest = args.directory
    if dest.exists() and not dest.is_dir():
        raise CouplerError(f"{dest}: exists and is not a folder; choose a new folder")
    if dest.exists() and any(dest.iterdir()):
        raise CouplerError(f"{dest}: folder exists and is not empty; choose a new folder")
    from coupler.case import load_case

    load_case(source)
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, dest / "case.toml")
    target = dest / "case.toml"
    print(f"{target}: copied from {source}; run it with: coupler run {target} --out {dest / 'run'}")
    return 0


def _grains(args: argparse.Namespace) -> int:
    from coupler.grains import describe, grain_templates, thesis_classes

    if args.case is None:
        templates = thesis_classes()
        print("thesis classes (density 2650 kg/m3, default shape a:b:c = 1:0.75:0.55):")
    else:
        from coupler.case import load_case

        case = load_case(args.case, args.overrides)
        templates = grain_templates(case)
        if not templates:
            raise CouplerError(f"{args.case}: grains: this case has no grains")
    print("\n".join(describe(templates)))
    return 0


def _version_of(module: str) -> str:
    try:
        mod = importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001 - doctor reports any import failure
        return f"MISSING ({type(exc).__name__}: {exc})"
    return str(getattr(mod, "__version__", "present"))


def _openfoam_version() -> str:
    bashrc = Path("/usr/share/openfoam/etc/bashrc")
    if not bashrc.is_file():
        return "MISSING (install: sudo apt-get install -y openfoam, or `coupler setup`)"
    try:
        out = subprocess.run(
            ["bash", "-c", f". {bashrc} >/dev/null 2>&1; echo $WM_PROJECT_VERSION; command -v interFoam"],
            capture_output=True,
            text=True,
            timeout=30,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"BROKEN ({exc})"
    lines = out.stdout.split()
    if len(lines) < 2:
        return "BROKEN (environment loads but interFoam is not on PATH)"
    return f"{lines[0]} ({lines[1]})"


def _liggghts_version() -> str:
    candidates = [Path("/usr/lib/x86_64-linux-gnu/libliggghts.so.3"), Path("/usr/lib/libliggghts.so.3")]
    candidates += sorted(Path("/usr/lib").glob("*/libliggghts.so*"))
    lib = next((p for p in candidates if p.exists()), None)
    version = ""
    if shutil.which("dpkg-query"):
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "liggghts"], capture_output=True, text=True)
        version = out.stdout.strip()
    if lib is None:
        return "MISSING (install: sudo apt-get install -y liggghts libliggghts-dev, or `coupler setup`)"
    return f"{version or 'unknown version'} ({lib})"


def _doctor(args: argparse.Namespace) -> int:
    from coupler import __version__

    print(f"coupler {__version__} on Python {platform.python_version()} ({sys.executable})")
    for module in ("numpy", "scipy", "numba", "h5py", "pydantic", "pyvista", "matplotlib", "tqdm"):
        print(f"  {module:<11} {_version_of(module)}")
    try:
        import numba

        print(
            f"  numba threads: {numba.get_num_threads()} (of {numba.config.NUMBA_NUM_THREADS}; set NUMBA_NUM_THREADS)"
        )
    except Exception as exc:  # noqa: BLE001
        print(f"  numba threads: unavailable ({exc})")
    print(f"OpenFOAM:  {_openfoam_version()}")
    print(f"LIGGGHTS:  {_liggghts_version()}")
    try:
        from coupler.foam.setup import plugin_status

        status = plugin_status()
        built = status.get("plugin_built") and status.get("plugin_up_to_date")
        state = "built" if built else "NOT BUILT or out of date (install: coupler setup)"
        print(f"OpenFOAM plugin: {state} ({status.get('plugin', '')})")
        for key, value in status.items():
            if key not in ("plugin_built", "plugin"):
                print(f"  {key}: {value}")
    except Exception as exc:  # noqa: BLE001 - report, don't fail the doctor
        print(f"OpenFOAM plugin: unknown ({type(exc).__name__}: {exc}); run: coupler setup")
    from coupler.grains import describe, thesis_classes

    print("thesis grain classes:")
    print("\n".join("  " + row for row in describe(thesis_classes())))
    return 0


def _run(args: argparse.Namespace) -> int:
    from coupler.case import load_case
    from coupler.rundir import check_out_path
    from coupler.runner import run_case

    if args.resume is not None:
        from coupler.runner import resume_case

        if args.case is not None or args.out is not None:
            raise CouplerError("coupler run --resume RUN_DIR takes no case file and no --out (the run folder has both)")
        summary = resume_case(args.resume, tuple(args.overrides))
        args.out = args.resume
    else:
        if args.case is None or args.out is None:
            raise CouplerError("coupler run: give a case file and --out RUN_DIR (or --resume RUN_DIR)")
        check_out_path(args.out, args.case)
        case = load_case(args.case, args.overrides)
        args.loaded_case = case
        summary = run_case(case, args.out, force=args.force)
    print(f"{args.out}: done ({', '.join(f'{k}={v}' for k, v in summary.items() if not isinstance(v, dict | list))})")
    return 0


def _report(args: argparse.Namespace) -> int:
    from coupler.analysis import Window
    from coupler.analysis.report import ANALYSES, write_report

    html_path, json_path, report = write_report(args.run_dir, args.out, Window(args.t_from, args.t_to))
    done = [key for key, _title, _figures in ANALYSES if key in report.numbers]
    print(f"{html_path}: {len(done)} analyses ({', '.join(done)}); numbers in {json_path}")
    for key, why in report.skipped.items():
        print(f"  skipped {key}: {why}")
    for key, why in report.failed.items():
        print(f"  FAILED {key}: {why}", file=sys.stderr)
    return 1 if report.failed else 0


def _compare(args: argparse.Namespace) -> int:
    from coupler.analysis.compare import compare_runs, write_comparison

    cmp = compare_runs(args.runs, measurements=args.measurements, tolerance=args.tolerance)
    out = args.out if args.out is not None else args.runs[0] / "compare.html"
    html_path, json_path = write_comparison(cmp, out)
    for d in cmp.differences:
        mark = "FLAG" if d.flagged else "ok  "
        print(f"{mark} {d.run}: {d.name} = {d.value:.6g} (relative {d.relative:.3g}) {d.detail}")
    for m in cmp.measurements:
        mark = "FLAG" if m["flagged"] else "ok  "
        print(f"{mark} {m['run']}: {m['quantity']} at t = {m['t']:g} s: model {m['model']:.6g}, measured "
              f"{m['measured']:.6g}, error {m['error']:.3g}")
    for s in cmp.skipped:
        print(f"  not compared: {s}")
    print(f"{html_path}: {'differences above the tolerance' if cmp.any_flagged else 'nothing flagged'}; {json_path}")
    return 1 if cmp.any_flagged else 0


def _setup(args: argparse.Namespace) -> int:
    from coupler.foam.setup import main_setup

    return int(main_setup(list(args.setup_args)))


def _repair(args: argparse.Namespace) -> int:
    from coupler.results import repair_results
    from coupler.rundir import holder_pid

    target = args.run_dir
    path = target / "results.h5" if target.is_dir() else target
    if not path.is_file():
        raise CouplerError(f"{path}: no results file to repair")
    pid = holder_pid(path.parent)
    if pid is not None:
        raise CouplerError(f"{path.parent}: a running coupler (pid {pid}) is writing this run; repair it after it ends")
    repaired, frames = repair_results(path)
    state = "repaired" if repaired else "already closed cleanly, nothing to do"
    print(f"{path}: {state}; {frames} frames; it opens with h5py.File(path, 'r')")
    return 0


# ----------------------------------------------------------------------------- failures


# ``repair`` is registered beside the other verbs; its parser block is in build_parser.
VERBS = {
    "validate": _validate,
    "new": _new,
    "grains": _grains,
    "doctor": _doctor,
    "run": _run,
    "setup": _setup,
    "report": _report,
    "compare": _compare,
    "repair": _repair,
}


def _one_line(message: object) -> str:
    return " ".join(str(message).split()) or "(no message)"


def _doing(args: argparse.Namespace) -> str:
    """What the command was doing, for the error line."""
    verb = args.verb
    if verb == "run":
        if getattr(args, "resume", None) is not None:
            return f"run --resume {args.resume}"
        return f"run {args.case} --out {args.out}"
    if verb == "validate":
        return "validate " + " ".join(map(str, args.cases))
    if verb == "new":
        return f"new {args.template} {args.directory}"
    if verb == "grains":
        return f"grains {args.case or ''}".strip()
    if verb == "repair":
        return f"repair {args.run_dir}"
    return str(verb)


def _memory_note(args: argparse.Namespace) -> str:
    case = getattr(args, "loaded_case", None)
    if case is None:
        return ""
    from coupler.checks import estimate_memory, format_bytes, memory_limit

    est = estimate_memory(case)
    return (
        f" (estimated {format_bytes(est.bytes)} for {est.cells} cells and {est.spheres} spheres, "
        f"of {format_bytes(memory_limit())} allowed)"
    )


def _extreme_keys(case: object, limit: int = 3) -> list[str]:
    """Case keys with magnitudes that overflow the kernels' integers once divided or multiplied
    (above 1e12 or below 1e-12): the suspects named when numba cannot type an argument."""
    import tomllib

    text = getattr(case, "source_text", "")
    if not text:
        return []
    found: list[tuple[float, str]] = []

    def walk(node: object, path: str) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, f"{path}.{key}" if path else str(key))
        elif isinstance(node, list):
            for i, value in enumerate(node):
                walk(value, f"{path}[{i}]")
        elif isinstance(node, int | float) and not isinstance(node, bool) and node != 0:
            size = abs(float(node))
            if size > 1e12 or size < 1e-12:
                found.append((size, f"{path} = {node:g}"))

    walk(tomllib.loads(text), "")
    return [name for _, name in sorted(found, reverse=True)[:limit]]


def _traceback_file(exc: BaseException) -> Path | None:
    """Where the full traceback is: the run's run.log (the runner logged it), else a new temporary file."""
    run_log = getattr(exc, "coupler_run_log", None)
    if run_log is not None and Path(run_log).is_file():
        return Path(run_log)
    try:
        fd, name = tempfile.mkstemp(prefix="coupler-traceback-", suffix=".log")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write("".join(traceback.format_exception(exc)))
        return Path(name)
    except OSError:
        return None


def report_failure(exc: BaseException, args: argparse.Namespace) -> int:
    """Print the one-line error for ``exc`` and return the exit status."""
    doing = _doing(args)
    status = 2
    if isinstance(exc, ExternalCodeError):
        line, status = _one_line(exc), 3
    elif isinstance(exc, CouplerError):
        line = _one_line(exc)
    elif isinstance(exc, MemoryError):
        line = f"{doing}: out of memory{_memory_note(args)}; use a coarser grid or fewer grains"
    elif isinstance(exc, OSError):
        where = exc.filename if exc.filename is not None else ""
        reason = exc.strerror or _one_line(exc)
        line = f"{doing}: {where}: {reason}" if where else f"{doing}: {reason}"
    elif type(exc).__module__.startswith("numba"):
        first = next((ln.strip() for ln in str(exc).splitlines() if "value" in ln.lower()), type(exc).__name__)
        suspects = _extreme_keys(getattr(args, "loaded_case", None))
        hint = f"likely {', '.join(suspects)}" if suspects else "check its very large or very small values"
        line = (
            f"{doing}: a case number is outside what the native kernels take ({_one_line(first)[:160]}); "
            f"{hint}"
        )
    else:
        status = 1
        where = _traceback_file(exc)
        tail = f"; full traceback in {where}" if where is not None else ""
        line = f"{doing}: unexpected {type(exc).__name__}: {_one_line(exc)[:300]}{tail}"
    print(f"coupler: error: {line}", file=sys.stderr)
    return status


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        from coupler import __version__

        print(__version__)
        return 0
    if args.verb is None:
        parser.print_help()
        return 2
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    debug = bool(args.debug) or os.environ.get("COUPLER_DEBUG", "") not in ("", "0")
    with signals_raise():
        try:
            return VERBS[args.verb](args)
        except KeyboardInterrupt as exc:  # Terminated (any caught signal) or a bare KeyboardInterrupt
            _close_results()
            return _stopped(exc.signum if isinstance(exc, Terminated) else signal.SIGINT)
        except Exception as exc:  # noqa: BLE001 - every failure becomes one line and an exit status
            _close_results()
            signum = pending_signal()
            if signum is not None:  # the signal's exception surfaced through compiled code as another error
                return _stopped(signum)
            if debug:
                traceback.print_exc()
            return report_failure(exc, args)


def _stopped(signum: int) -> int:
    name = signal.Signals(signum).name
    print(f"coupler: stopped by {name}; results.h5 closed, the frames written so far are kept", file=sys.stderr)
    return 128 + int(signum)


def _close_results() -> None:
    """Close any results file a failed verb left open (the runner does it too; this covers the rest)."""
    if "coupler.results" in sys.modules:
        sys.modules["coupler.results"].close_open_writers()


if __name__ == "__main__":
    sys.exit(main())
