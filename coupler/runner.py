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

__all__ = ["run_case", "engine_for", "prepare_run_dir", "ENGINES"]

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
