"""Run a case: make the run folder, keep the resolved case and the log, dispatch by scene.

The scene decides what runs (skip what a scene does not need):

============  ============  ==============================================
backend       scene         engine
============  ============  ==============================================
native        grains only   native DEM (``coupler.native.dem.run``)
native        fluid only    native one-fluid LES (``coupler.native.fluid_run``)
native        both          native resolved coupling (``coupler.native.simulation``)
external      grains only   LIGGGHTS (``coupler.liggghts.run``)
external      fluid only    OpenFOAM (``coupler.foam.run``)
============  ============  ==============================================
"""

from __future__ import annotations

import json
import logging
import shutil
import signal
import time
from collections.abc import Callable
from importlib import import_module
from pathlib import Path
from typing import Any

from coupler.case import Case
from coupler.errors import CaseError, CouplerError
from coupler.preflight import preflight
from coupler.results import close_open_writers
from coupler.rundir import MARKER, RunLock, create_run_dir
from coupler.signals import pending_signal

__all__ = ["run_case", "engine_for", "prepare_run_dir", "ENGINES"]

log = logging.getLogger("coupler")

#: (fluid engine or None, DEM engine or None) -> "module:function"
ENGINES: dict[tuple[str | None, str | None], str] = {
    (None, "native"): "coupler.native.dem.run:run_dem",
    ("native", None): "coupler.native.fluid_run:run_fluid",
    ("native", "native"): "coupler.native.simulation:run_coupled",
    (None, "liggghts"): "coupler.liggghts.run:run_liggghts",
    ("openfoam", None): "coupler.foam.run:run_foam",
}


def engine_for(case: Case) -> Callable[[Case, Path], dict[str, Any]]:
    """The function that runs this scene on its backend."""
    fluid = case.coupling.fluid_engine if case.has_fluid else None
    key = (fluid, case.coupling.dem_engine if case.has_grains else None)
    target = ENGINES.get(key)
    if target is None:
        raise CouplerError(
            f"{case.source_path}: coupling.backend: the external backend does not yet run coupled "
            'fluid + grain scenes (OpenFOAM + LIGGGHTS coupling is the next milestone); use backend = "native"'
        )
    module, function = target.split(":")
    try:
        return getattr(import_module(module), function)
    except (ImportError, AttributeError) as exc:
        raise CouplerError(f"{case.source_path}: the engine {target} is not available: {exc}") from None


def prepare_run_dir(out_dir: str | Path, force: bool = False, case_path: str | Path | None = None) -> Path:
    """Create the run folder ``out_dir`` with coupler's marker (:func:`coupler.rundir.create_run_dir`).

    An existing non-empty folder is refused unless ``force``, and ``force`` replaces only a folder
    coupler made and no running job holds; files, symlinks, the current directory, the case
    file's folder and their parents are always refused.
    """
    return create_run_dir(out_dir, force=force, case_path=case_path)


#: What a run folder holds before the engine has written anything of its own.
_BOOKKEEPING = {MARKER, "case.toml", "run.log"}


def run_case(case: Case, out_dir: str | Path, force: bool = False) -> dict[str, Any]:
    """Run ``case`` into ``out_dir`` (``results.h5``, ``case.toml``, ``run.log``, ``summary.json``, ``vtk/``).

    The cheap checks (:func:`coupler.preflight.preflight`) run before the folder is made, so a
    refusal leaves nothing behind; the folder is locked while the engine runs. A bad-input refusal
    that the engine itself raises before writing anything also removes the folder it got.
    """
    engine = engine_for(case)
    preflight(case)
    out = prepare_run_dir(out_dir, force, case_path=case.source_path)
    lock = RunLock(out).acquire()
    handler: logging.Handler | None = None
    started = time.perf_counter()
    try:
        (out / "case.toml").write_text(case.source_text, encoding="utf-8")
        handler = logging.FileHandler(out / "run.log", encoding="utf-8")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.info("case %s (%s) backend %s", case.name, case.source_path, case.coupling.backend)
        summary = dict(engine(case, out) or {})
        summary.setdefault("wall_time_s", time.perf_counter() - started)
        log.info("done: %s", summary)
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
        return summary
    except CaseError as exc:
        log.error("%s", exc)
        if {p.name for p in out.iterdir()} <= _BOOKKEEPING:
            _discard(out, lock, handler)
            handler = None
        raise
    except CouplerError as exc:
        log.error("%s", exc)
        raise
    except KeyboardInterrupt as exc:  # SIGINT, and SIGTERM/SIGHUP through coupler.cli's handlers
        log.error("run stopped by %s; the frames written so far are kept", str(exc) or "SIGINT")
        raise
    except Exception as exc:
        signum = pending_signal()
        if signum is not None:  # a signal's exception that surfaced through compiled code (coupler.signals)
            log.error("run stopped by %s; the frames written so far are kept", signal.Signals(signum).name)
            raise
        log.exception("run failed")
        exc.coupler_run_log = out / "run.log"  # type: ignore[attr-defined]
        raise
    finally:
        close_open_writers()
        if handler is not None:
            log.removeHandler(handler)
            handler.close()
        lock.release()


def _discard(out: Path, lock: RunLock, handler: logging.Handler | None) -> None:
    """Remove a run folder that holds only coupler's bookkeeping (a refusal before any output)."""
    if handler is not None:
        log.removeHandler(handler)
        handler.close()
    lock.release()
    shutil.rmtree(out, ignore_errors=True)
