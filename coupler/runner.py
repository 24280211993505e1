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
import time
from collections.abc import Callable
from importlib import import_module
from pathlib import Path
from typing import Any

from coupler.case import Case
from coupler.errors import CouplerError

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
ENGINES[(None, "liggghts")] = "coupler.liggghts.run:run_liggghts"
ENGINES[("openfoam", None)] = "coupler.foam.run:run_foam"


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


def prepare_run_dir(out_dir: str | Path, force: bool = False) -> Path:
    """Create ``out_dir``; refuse an existing non-empty folder unless ``force`` (which clears it)."""
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not force:
            raise CouplerError(f"{out}: run folder exists and is not empty; choose another --out or pass --force")
        if out.is_dir():
            shutil.rmtree(out)
        else:
            out.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out


def run_case(case: Case, out_dir: str | Path, force: bool = False) -> dict[str, Any]:
    """Run ``case`` into ``out_dir`` (``results.h5``, ``case.toml``, ``run.log``, ``summary.json``, ``vtk/``)."""
    engine = engine_for(case)
    out = prepare_run_dir(out_dir, force)
    (out / "case.toml").write_text(case.source_text, encoding="utf-8")
    handler = logging.FileHandler(out / "run.log", encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    started = time.perf_counter()
    try:
        log.info("case %s (%s) backend %s", case.name, case.source_path, case.coupling.backend)
        summary = dict(engine(case, out) or {})
        summary.setdefault("wall_time_s", time.perf_counter() - started)
        log.info("done: %s", summary)
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
        return summary
    except CouplerError as exc:
        log.error("%s", exc)
        raise
    except Exception:
        log.exception("run failed")
        raise
    finally:
        log.removeHandler(handler)
        handler.close()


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
    from coupler.simulation import CHECKPOINT_FORMAT, Simulation

    out = Path(run_dir)
    if not (out / "case.toml").is_file():
        raise CouplerError(f"{out}: not a run folder (no case.toml); --resume takes the RUN_DIR of an earlier run")
    case = load_case(out / "case.toml", overrides)
    path, state = latest_checkpoint(out)
    if state.get("format") != CHECKPOINT_FORMAT:
        raise CouplerError(f"{path}: checkpoint format {state.get('format')} is not {CHECKPOINT_FORMAT}")
    changed = [k for k in changed_keys(state["case_toml"], case.source_text)
               if not (k == RESUMABLE_KEYS[0] or k.startswith(RESUMABLE_KEYS[1]))]
    if changed:
        raise CouplerError(f"{out / 'case.toml'}: {', '.join(changed)}: changed since the checkpoint; a resume may "
                           "change only time.end and output.* (start a new run for other changes)")
    if case.time.end <= float(state["time"]) * (1 + 1e-12):
        raise CouplerError(f"{out / 'case.toml'}: time.end: {case.time.end:g} s is not after the checkpoint at "
                           f"{float(state['time']):g} s")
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
        log.removeHandler(handler)
        handler.close()
