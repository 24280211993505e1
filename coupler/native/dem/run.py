"""``run_dem``: the native DEM-only run (loop, output, progress) around :class:`DemModel`.

The step size is ``time.dem_dt`` if given (refused above t_c/20, naming both numbers),
else ``time.dem_dt_fraction * t_c``; it is then shortened so that the output interval
is a whole number of steps.
"""

from __future__ import annotations

import logging
import math
import sys
import time as _time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from coupler.results import BodiesMeta, PvdSeries, ResultsWriter, write_spheres_vtp

from .model import DemModel

__all__ = ["run_dem", "dem_time_step"]

log = logging.getLogger(__name__)


def dem_time_step(case: Any, model: DemModel) -> float:
    """The DEM step (s) of a case before aligning it with the output interval (:meth:`DemModel.case_time_step`)."""
    return model.case_time_step(case)


def _write_vtk(model: DemModel, vtk_dir: Path, frame: int, t: float, pvd: PvdSeries) -> None:
    body = model.sphere_body
    path = write_spheres_vtp(vtk_dir / f"spheres_{frame:05d}.vtp", model.sphere_position, model.sphere_radius,
                             {"body": body.astype(np.float64), "velocity": model.velocity[body],
                              "speed": np.linalg.norm(model.velocity, axis=1)[body]})
    pvd.add(t, path)


def run_dem(case: Any, out_dir: str | Path) -> dict[str, Any]:
    """Run a DEM-only scene natively into ``out_dir`` (``results.h5``, ``vtk/spheres.pvd``).

    Returns
    -------
    dict
        Summary numbers: bodies, spheres, steps, dt_s, t_c_s, frames, wall_s,
        sphere_steps_per_s, kinetic_energy_J, exited, rebuilds.
    """
    out = Path(out_dir)
    model = DemModel.from_case(case)
    dt_max = dem_time_step(case, model)
    interval = case.output_interval
    per_frame = max(1, math.ceil(interval / dt_max - 1e-9))
    dt = interval / per_frame
    n_frames = max(1, int(round(case.time.end / interval)))
    log.info("native DEM: %d bodies, %d spheres, %d fixed, dt %.4g s (t_c %.4g s), %d steps per frame",
             model.n_bodies, model.n_spheres, model.n_fixed, dt, model.contact_duration(), per_frame)
    diameter = np.array([model.clumps[int(c)].diameter for c in model.class_index])
    meta = BodiesMeta(diameter=diameter, class_index=model.class_index,
                      class_names=[c.name for c in case.grains.classes], mass=np.asarray(model.mass))
    vtk_dir = out / "vtk"
    pvd = None
    if case.output.vtk:
        vtk_dir.mkdir(parents=True, exist_ok=True)
        pvd = PvdSeries(vtk_dir / "spheres.pvd")
        if model.n_fixed:
            write_spheres_vtp(vtk_dir / "bed.vtp", model.fixed_position, model.fixed_radius)
    exited = np.zeros(model.n_bodies, dtype=bool)
    started = _time.perf_counter()
    with ResultsWriter(out / "results.h5", backend="native", case_toml=case.source_text, bodies=meta,
                       contacts=case.output.contacts) as writer:

        def frame(k: int) -> None:
            contacts = model.contacts() if case.output.contacts else None
            writer.write_frame(model.time, contacts=contacts, position=model.unwrapped_position,
                               quaternion=model.quaternion, velocity=model.velocity, omega=model.omega,
                               contact_force=model.contact_force)
            if pvd is not None:
                _write_vtk(model, vtk_dir, k, model.time, pvd)

        frame(0)
        bar = tqdm(total=n_frames, desc=f"dem {case.name}", unit="frame", disable=not sys.stderr.isatty())
        for k in range(1, n_frames + 1):
            model.step(dt, per_frame)
            now = ~np.asarray(model.active) & ~exited
            if now.any():
                exit_time = np.asarray(model.exit_time)
                for t_exit in np.unique(exit_time[now]):
                    writer.mark_exit(np.nonzero(now & (exit_time == t_exit))[0], float(t_exit))
                exited |= now
            frame(k)
            bar.update(1)
            bar.set_postfix(ke=f"{model.kinetic_energy():.3g}J")
        bar.close()
    wall = _time.perf_counter() - started
    steps = n_frames * per_frame
    summary = {
        "bodies": model.n_bodies,
        "spheres": model.n_spheres,
        "fixed_spheres": model.n_fixed,
        "steps": steps,
        "dt_s": dt,
        "t_c_s": model.contact_duration(),
        "frames": n_frames + 1,
        "wall_s": wall,
        "sphere_steps_per_s": model.n_spheres * steps / wall if wall > 0 else float("nan"),
        "kinetic_energy_J": model.kinetic_energy(),
        "potential_energy_J": model.potential_energy(),
        "exited": int(exited.sum()),
        "rebuilds": model.rebuilds,
    }
    log.info("native DEM done: %s", summary)
    return summary

