"""The loop of a native fluid-only scene: time step control, fixed bed, output, progress.

``run_fluid(case, out_dir)`` is called by :func:`coupler.runner.run_case` for scenes with a
``[fluid]`` section and no grains. It writes ``results.h5`` (the ``/fluid`` group: cell-centre
coordinates and snapshots of ``case.output.fields`` every ``case.output_interval`` s, plus one
``/time`` entry per snapshot) and, with ``output.vtk``, ``vtk/fluid_NNNN.vtr`` with
``vtk/fluid.pvd`` for ParaView.
"""

from __future__ import annotations

import logging
import time as wallclock
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from tqdm import tqdm

from coupler.checks import check_finite
from coupler.errors import CouplerError
from coupler.native.fluid import FluidModel
from coupler.native.free_surface import box_fraction_ccc
from coupler.native.grid import Grid
from coupler.native.threads import limited_threads, threads_for_cells
from coupler.results import FluidMeta, PvdSeries, ResultsWriter, write_rectilinear_vtr

__all__ = ["run_fluid", "bed_solid_fraction", "sphere_solid_fraction", "BED_DENSITY"]

log = logging.getLogger("coupler")
FloatArray = npt.NDArray[np.float64]
#: Density of the fixed bed (kg/m3): quartz gravel; it only enters the mixture density.
BED_DENSITY = 2650.0


def sphere_solid_fraction(
    grid: Grid, centres: FloatArray, radii: FloatArray, samples: int = 4
) -> FloatArray:
    """Fraction of each cell inside the union of spheres, by ``samples^3`` points per cell.

    Parameters
    ----------
    grid : Grid
    centres : (M, 3) array
        Sphere centres (m).
    radii : (M,) array
        Sphere radii (m).
    samples : int
        Sub-cell points per axis (error ~ 1/samples in cut cells).
    """
    covered = np.zeros(tuple(n * samples for n in grid.shape), dtype=bool)
    sub = [grid.lower[a] + (np.arange(grid.shape[a] * samples) + 0.5) * grid.spacing[a] / samples for a in range(3)]
    for centre, radius in zip(np.asarray(centres), np.asarray(radii), strict=True):
        ranges = []
        for a in range(3):
            lo = np.searchsorted(sub[a], centre[a] - radius)
            hi = np.searchsorted(sub[a], centre[a] + radius)
            ranges.append(slice(lo, hi))
        if any(r.stop <= r.start for r in ranges):
            continue
        dx = sub[0][ranges[0]][:, None, None] - centre[0]
        dy = sub[1][ranges[1]][None, :, None] - centre[1]
        dz = sub[2][ranges[2]][None, None, :] - centre[2]
        covered[tuple(ranges)] |= dx * dx + dy * dy + dz * dz <= radius * radius
    nx, ny, nz = grid.shape
    return covered.reshape(nx, samples, ny, samples, nz, samples).mean(axis=(1, 3, 5))


def bed_solid_fraction(case: Any, grid: Grid) -> FloatArray | None:
    """Solid fraction of the fixed bed: cells below a flat bed, or the rough layer of spheres."""
    bed = case.bed
    if bed is None:
        return None
    elevation = bed.elevation if bed.elevation is not None else grid.lower[2]
    big = 1e30
    alpha = box_fraction_ccc(grid, (-big, -big, -big), (big, big, elevation))
    if bed.type == "grains":
        from coupler.placement import fixed_bed_spheres

        centres, radii = fixed_bed_spheres(case)
        alpha = np.maximum(alpha, sphere_solid_fraction(grid, centres, radii))
    return alpha if np.any(alpha > 0.0) else None


def _snapshot(model: FluidModel, fields: tuple[str, ...]) -> dict[str, FloatArray]:
    values: dict[str, FloatArray] = {}
    for name in fields:
        if name == "alpha_water":
            values[name] = model.alpha_ccc
        elif name == "velocity":
            values[name] = model.cell_velocity()
        elif name == "pressure":
            values[name] = model.p_ccc
        elif name == "solid_fraction":
            values[name] = model.alpha_solid_ccc if model.alpha_solid_ccc is not None else np.zeros(model.grid.shape)
        elif name == "nu_t":
            values[name] = model.nu_t_ccc
    return values


def run_fluid(case: Any, out_dir: str | Path) -> dict[str, Any]:
    """Run a native fluid-only scene into ``out_dir``.

    Returns
    -------
    dict
        ``steps``, ``end_time`` (s), ``cells``, ``cell_steps_per_second``, ``water_volume_change``
        (relative), ``alpha_min``, ``alpha_max``, ``pressure_iterations_mean``/``_max``,
        ``pressure_residual_max`` (of the solves that end a step), ``inner_pressure_residual_max``
        (of the inner Heun stage's solves), ``pressure_solver``, ``max_speed`` (m/s).

    Raises
    ------
    CouplerError
        A fixed ``time.dt`` above the stable limit (both numbers given), or a blow-up; every
        snapshot written before stays in ``results.h5``.
    """
    out = Path(out_dir)
    model = FluidModel.from_case(case)
    grid = model.grid
    solid = bed_solid_fraction(case, grid)
    if solid is not None:
        model.set_solid(solid, BED_DENSITY, at_rest=True)
        model.reset_solid_at_rest()
    fields = tuple(case.output.fields)
    meta = FluidMeta(grid.centres(0), grid.centres(1), grid.centres(2), fields)
    writer = ResultsWriter(out / "results.h5", backend="native", case_toml=case.source_text, fluid=meta)
    pvd = None
    if case.output.vtk:
        (out / "vtk").mkdir(exist_ok=True)
        pvd = PvdSeries(out / "vtk" / "fluid.pvd")
    nodes = [grid.faces(a) for a in range(3)]

    def write(t: float) -> None:
        snapshot = _snapshot(model, fields)
        # A NaN or inf ends the run before the snapshot is written (the earlier ones are kept).
        velocity = snapshot["velocity"] if "velocity" in snapshot else model.cell_velocity()
        for name, value in (("fluid velocity", velocity), ("fluid pressure", model.p_ccc),
                            ("water fraction", model.alpha_ccc)):
            check_finite(name, value, t, model.steps)
        writer.write_fluid(t, snapshot)
        writer.write_frame(t)
        if pvd is not None:
            path = out / "vtk" / f"fluid_{writer.fluid_frames - 1:04d}.vtr"
            write_rectilinear_vtr(path, *nodes, snapshot)
            pvd.add(t, path)

    end = case.time.end
    interval = case.output_interval
    next_output = interval
    volume0 = model.water_volume()
    alpha_min, alpha_max = float(model.alpha_ccc.min()), float(model.alpha_ccc.max())
    iterations: list[int] = []
    residual_max = 0.0
    inner_residual_max = 0.0
    solver_names: set[str] = set()
    started = wallclock.perf_counter()
    write(0.0)
    bar = tqdm(total=end, unit="s", desc=case.name, disable=None, bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s")
    try:
        while model.time < end * (1.0 - 1e-12):
            limit = model.stable_dt()
            if case.time.dt is not None:
                dt = case.time.dt
                if dt > limit:
                    raise CouplerError(
                        f"{case.source_path}: time.dt: the fixed step {dt:.4g} s exceeds the stable limit "
                        f"{limit:.4g} s (CFL {case.time.cfl:g}) at t = {model.time:.4g} s"
                    )
            else:
                dt = limit if case.time.max_dt is None else min(limit, case.time.max_dt)
            target = min(next_output, end)
            dt = min(dt, target - model.time)
            with limited_threads(threads_for_cells(grid.n_cells)):
                model.step(dt)
            for report in model.pressure_reports:
                iterations.append(report.iterations)
                if report.stage == "inner":
                    inner_residual_max = max(inner_residual_max, report.residual)
                else:
                    residual_max = max(residual_max, report.residual)
                solver_names.add(report.solver)
            alpha_min = min(alpha_min, float(model.alpha_ccc.min()))
            alpha_max = max(alpha_max, float(model.alpha_ccc.max()))
            bar.update(dt)
            if model.time >= target - 1e-9 * interval:
                write(model.time)
                next_output = target + interval
    except CouplerError as exc:
        log.error("%s", exc)
        raise CouplerError(
            f"{exc}; {writer.fluid_frames} snapshots up to the failure are in {out / 'results.h5'}"
        ) from None
    finally:
        bar.close()
        writer.close()
    wall = wallclock.perf_counter() - started
    summary = {
        "steps": model.steps,
        "end_time": model.time,
        "cells": grid.n_cells,
        "cell_steps_per_second": grid.n_cells * model.steps / wall if wall > 0 else float("nan"),
        "water_volume_change": (model.water_volume() - volume0) / volume0 if volume0 > 0 else 0.0,
        "alpha_min": alpha_min,
        "alpha_max": alpha_max,
        "pressure_solver": ",".join(sorted(solver_names)),
        "pressure_iterations_mean": float(np.mean(iterations)) if iterations else 0.0,
        "pressure_iterations_max": int(max(iterations)) if iterations else 0,
        "pressure_residual_max": residual_max,
        "inner_pressure_residual_max": inner_residual_max,
        "max_speed": model.max_speed(),
        "snapshots": writer.fluid_frames,
    }
    log.info("fluid run: %s", summary)
    return summary
