"""Run a case: make the run folder, keep the resolved case and the log, run the one loop.

The scene decides what runs (skip what a scene does not need) and ``coupling.fluid`` /
``coupling.dem`` (or the shorthand ``coupling.backend``) pick the engines; every pairing goes
through :class:`coupler.simulation.Simulation`:

=================  =================  ===================================================
coupling.fluid     coupling.dem       scene
=================  =================  ===================================================
native | openfoam  --                 fluid only
--                 native | liggghts  grains only
native | openfoam  native | liggghts  coupled: fluid + grains (four pairings)
=================  =================  ===================================================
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
from coupler.native import warmup
from coupler.preflight import preflight
from coupler.results import close_open_writers
from coupler.rundir import MARKER, RunLock, create_run_dir
from coupler.signals import pending_signal

__all__ = ["ENGINES", "RESUMABLE_KEYS", "engine_for", "latest_checkpoint", "prepare_run_dir", "resume_case", "run_case"]

log = logging.getLogger("coupler")

#: (fluid engine or None, DEM engine or None) -> "module:function". Every pairing runs through the
#: one loop (coupler.simulation.Simulation); the engines are its participants.
ENGINES: dict[tuple[str | None, str | None], str] = {
    (fluid, dem): "coupler.simulation:run"
    for fluid in (None, "native", "openfoam")
    for dem in (None, "native", "liggghts")
    if (fluid, dem) != (None, None)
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
    warm = warmup.start(case)  # the DEM's kernels compile in a second process on a cold cache
    try:
        return _run(case, engine, out_dir, force)
    finally:
        if warm is not None:
            warm.stop()


def _run(case: Case, engine: Callable[[Case, Path], dict[str, Any]], out_dir: str | Path,
         force: bool) -> dict[str, Any]:
    try:
        preflight(case, out_dir)
    except CaseError as exc:
        raise _naming_file(exc, case) from None
    made = _missing_parents(Path(out_dir))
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
            _discard(out, lock, handler, made)
            handler = None
        raise _naming_file(exc, case) from None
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


def _naming_file(exc: CaseError, case: Case) -> CaseError:
    """The refusal with the case file in front when the engine that raised it did not name it."""
    text = str(exc)
    source = str(case.source_path)
    return exc if text.startswith(source) or source in ("", "<string>") else CaseError(f"{source}: {text}")


def _missing_parents(out: Path) -> list[Path]:
    """The folders above ``out`` that do not exist yet (made with it, removed with it), deepest first."""
    missing = []
    for parent in out.absolute().parents:
        if parent.exists():
            break
        missing.append(parent)
    return missing


def _discard(out: Path, lock: RunLock, handler: logging.Handler | None, made: list[Path]) -> None:
    """Remove a run folder that holds only coupler's bookkeeping (a refusal before any output),
    and the empty parent folders made for it."""
    if handler is not None:
        log.removeHandler(handler)
        handler.close()
    lock.release()
    shutil.rmtree(out, ignore_errors=True)
    for parent in made:
        try:
            parent.rmdir()
        except OSError:
            break


#: Keys a resume may change (``--set``): the end time and the outputs.
RESUMABLE_KEYS = ("time.end", "output.")


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(data, dict):
        for key, value in data.items():
            out.update(_flatten(value, f"{prefix}{key}."))
    elif isinstance(data, list) and any(isinstance(v, dict) for v in data):
        for k, value in enumerate(data):
            out.update(_flatten(value, f"{prefix}{k}."))
    else:
        out[prefix[:-1]] = data
    return out


def changed_keys(old_toml: str, new_toml: str) -> list[str]:
    """Dotted keys whose values differ between two case texts (``grains.classes.0.diameter``)."""
    import tomllib

    old, new = _flatten(tomllib.loads(old_toml)), _flatten(tomllib.loads(new_toml))
    return sorted(k for k in set(old) | set(new) if old.get(k, None) != new.get(k, None))


def latest_checkpoint(run_dir: str | Path) -> tuple[Path, dict[str, Any]]:
    """The newest complete checkpoint of a run folder and its state (a torn file is skipped)."""
    import pickle

    folder = Path(run_dir) / "checkpoints"
    for path in sorted(folder.glob("checkpoint_*.pkl"), reverse=True):
        try:
            with open(path, "rb") as fh:
                state = pickle.load(fh)
        except (OSError, EOFError, pickle.UnpicklingError, ValueError):
            log.warning("checkpoint %s is incomplete; trying an older one", path)
            continue
        return path, state
    raise CouplerError(f"{folder}: no complete checkpoint to resume from (the run wrote none before it stopped)")


def resume_case(run_dir: str | Path, overrides: tuple[str, ...] = ()) -> dict[str, Any]:
    """Continue the run in ``run_dir`` from its last complete checkpoint (``coupler run --resume``).

    The case is the run's own ``case.toml``; ``overrides`` may change only ``time.end`` and
    ``output.*`` keys: any other change is refused, naming the keys. ``results.h5`` keeps the
    frames up to the checkpoint and gets the rest appended once; ``run.log`` is appended to.
    """
    from coupler.case import load_case
    from coupler.simulation import CHECKPOINT_FORMAT, CHECKPOINT_KEYS, Simulation

    out = Path(run_dir)
    if not (out / "case.toml").is_file():
        raise CouplerError(f"{out}: not a run folder (no case.toml); --resume takes the RUN_DIR of an earlier run")
    case = load_case(out / "case.toml", overrides)
    path, state = latest_checkpoint(out)
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise CouplerError(f"{path}: checkpoint format {found} is not {CHECKPOINT_FORMAT}")
    missing = [k for k in CHECKPOINT_KEYS if k not in state]
    if missing:
        raise CouplerError(f"{path}: not a complete checkpoint (lacks {', '.join(missing)}); resume from another one")
    changed = [k for k in changed_keys(state["case_toml"], case.source_text)
               if not (k == RESUMABLE_KEYS[0] or k.startswith(RESUMABLE_KEYS[1]))]
    if changed:
        raise CouplerError(f"{out / 'case.toml'}: {', '.join(changed)}: changed since the checkpoint; a resume may "
                           "change only time.end and output.* (start a new run for other changes)")
    if case.time.end <= float(state["time"]) * (1 + 1e-12):
        raise CouplerError(f"{out / 'case.toml'}: time.end: {case.time.end:g} s is not after the checkpoint at "
                           f"{float(state['time']):g} s")
    lock = RunLock(out).acquire()  # a resume into a folder another job writes is refused with its pid
    (out / "case.toml").write_text(case.source_text, encoding="utf-8")
    handler = logging.FileHandler(out / "run.log", encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:
        log.info("resume %s from %s (t = %.6g s, frame %d)", out, path.name, state["time"], state["frames"])
        summary = Simulation(case, out).resume(state)
        summary["resumed_from"] = str(path)
        log.info("done: %s", summary)
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
        return summary
    except CouplerError as exc:
        log.error("%s", exc)
        raise
    finally:
        close_open_writers()
        log.removeHandler(handler)
        handler.close()
        lock.release()
