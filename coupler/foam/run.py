"""A fluid-only run on OpenFOAM: case folder, mesh, solver, then ``results.h5``.

``run_foam(case, out_dir)`` writes the OpenFOAM case into ``out_dir/foam``, builds the mesh
(blockMesh, plus topoSet for a fixed bed), runs interFoam or pimpleFoam (serial or on
``coupling.ranks`` MPI ranks) and converts every written time folder into a ``/fluid``
snapshot of ``out_dir/results.h5`` (and ``vtk/fluid.pvd`` when ``output.vtk``), in the same
layout as the native solver's runs.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.case import Case
from coupler.errors import CouplerError
from coupler.foam.case_writer import FoamCase, write_foam_case
from coupler.foam.fields import read_field
from coupler.foam.runner import run_foam_program, run_solver
from coupler.results import FluidMeta, PvdSeries, ResultsWriter, write_rectilinear_vtr

__all__ = ["count_time_steps", "prepare_mesh", "read_snapshot", "run_foam", "time_folders"]

_TIME_LINE = re.compile(rb"^Time = ", re.MULTILINE)


def prepare_mesh(foam_case: FoamCase, timeout: float | None = None) -> None:
    """Build the mesh of a written case: ``blockMesh`` (then topoSet + subsetMesh for a fixed bed)."""
    for program, args in foam_case.mesh_steps:
        run_foam_program(program, foam_case.path, args, timeout=timeout)


def count_time_steps(log: str | Path) -> int:
    """Number of time steps a solver log reports (lines starting ``Time = ``)."""
    return len(_TIME_LINE.findall(Path(log).read_bytes()))


def time_folders(case_dir: str | Path) -> list[tuple[float, Path]]:
    """Written time folders of a (serial or reconstructed) case, ascending: (time s, folder)."""
    out = []
    for p in Path(case_dir).iterdir():
        if not p.is_dir():
            continue
        try:
            t = float(p.name)
        except ValueError:
            continue
        out.append((t, p))
    return sorted(out)


def read_snapshot(foam_case: FoamCase, case: Case, folder: Path) -> dict[str, npt.NDArray[np.float64]]:
    """The output fields of one time folder on the (nx, ny, nz[, 3]) grid.

    Cells of the fixed bed (removed from OpenFOAM's mesh) read alpha_water 0, velocity 0,
    pressure 0 and solid_fraction 1. ``pressure`` is the static pressure in Pa: interFoam's
    ``p`` (or p_rgh + rho g.x where only p_rgh is written, as in ``0/``), pimpleFoam's
    kinematic ``p`` times the water density.
    """
    grid = foam_case.grid
    cells = foam_case.fluid_cells
    n = len(cells)
    water = case.fluids.water
    fields: dict[str, npt.NDArray[np.float64]] = {}
    u = read_field(folder / "U").internal_values(n)
    if foam_case.free_surface:
        alpha = np.clip(read_field(folder / "alpha.water").internal_values(n), 0.0, 1.0)
        if (folder / "p").is_file():
            p = read_field(folder / "p").internal_values(n)
        else:
            rho = alpha * water.density + (1.0 - alpha) * case.fluids.air.density
            gh = grid.cell_centres()[cells] @ np.asarray(_gravity(foam_case), dtype=float)
            p = read_field(folder / "p_rgh").internal_values(n) + rho * gh
    else:
        alpha = np.ones(n)
        p = read_field(folder / "p").internal_values(n) * water.density
    nut = read_field(folder / "nut").internal_values(n) if (folder / "nut").is_file() else np.zeros(n)
    def on_grid(values: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        full = np.zeros((grid.n_cells, *values.shape[1:]))  # bed cells: no water, at rest
        full[cells] = values
        return grid.from_foam_order(full)

    fields["alpha_water"] = on_grid(alpha)
    fields["velocity"] = on_grid(u)
    fields["pressure"] = on_grid(p)
    fields["nu_t"] = on_grid(nut)
    fields["solid_fraction"] = grid.from_foam_order(_bed_fraction(foam_case))
    return fields


def _gravity(foam_case: FoamCase) -> list[float]:
    from coupler.foam.dictionary import read_foam_file

    body = read_foam_file(foam_case.path / "constant" / "g").body
    assert isinstance(body, dict)
    return [float(v) for v in body["value"]]


def _bed_fraction(foam_case: FoamCase) -> npt.NDArray[np.float64]:
    frac = np.zeros(foam_case.grid.n_cells)
    if foam_case.bed_cells is not None:
        frac[foam_case.bed_cells] = 1.0
    return frac


def run_foam(case: Case, out_dir: str | Path) -> dict[str, Any]:
    """Run a fluid-only case on OpenFOAM and write ``out_dir/results.h5``.

    Parameters
    ----------
    case
        A case with ``[fluid]`` and no ``[grains]``.
    out_dir
        The run folder (created by :func:`coupler.runner.run_case`); OpenFOAM's case and logs
        go to ``out_dir/foam``.

    Returns
    -------
    dict
        ``solver``, ``cells``, ``ranks``, ``steps`` (time steps taken), ``snapshots``,
        ``solver_wall_s``, ``max_speed`` (m/s over all snapshots).

    Raises
    ------
    CouplerError
        On an OpenFOAM failure (one line with its message and log) or when the speed exceeds
        ``fluid.max_velocity`` (a blow-up).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    assert case.fluid is not None
    foam_case = write_foam_case(case, out / "foam", write_format="binary", overwrite=True)
    prepare_mesh(foam_case)
    started = time.perf_counter()
    log = run_solver(foam_case.path, foam_case.solver, case.coupling.ranks)
    solver_wall = time.perf_counter() - started
    steps = count_time_steps(log)
    grid = foam_case.grid
    names = tuple(case.output.fields)
    meta = FluidMeta(x=grid.axis_centres(0), y=grid.axis_centres(1), z=grid.axis_centres(2), fields=names)
    max_speed = 0.0
    snapshots = 0
    if case.output.vtk:
        (out / "vtk").mkdir(exist_ok=True)
    pvd = PvdSeries(out / "vtk" / "fluid.pvd") if case.output.vtk else None
    edges = [grid.axis_edges(a) for a in range(3)]
    with ResultsWriter(out / "results.h5", backend="external:openfoam", case_toml=case.source_text,
                       fluid=meta, attrs={"solver": foam_case.solver, "ranks": case.coupling.ranks}) as writer:
        for t, folder in time_folders(foam_case.path):
            if not (folder / "U").is_file():
                continue
            fields = read_snapshot(foam_case, case, folder)
            speed = float(np.max(np.linalg.norm(fields["velocity"], axis=-1)))
            max_speed = max(max_speed, speed)
            writer.write_frame(t)
            writer.write_fluid(t, {k: fields[k] for k in names})
            if pvd is not None:
                vtr = out / "vtk" / f"fluid_{snapshots:05d}.vtr"
                write_rectilinear_vtr(vtr, *edges, {k: fields[k] for k in names})
                pvd.add(t, vtr)
            snapshots += 1
    if max_speed > case.fluid.max_velocity:
        raise CouplerError(f"{case.source_path}: fluid.max_velocity: OpenFOAM reached {max_speed:.3g} m/s, above "
                           f"the bound {case.fluid.max_velocity:g} m/s (blow-up; lower time.cfl or refine)")
    return {"solver": foam_case.solver, "cells": grid.n_cells, "ranks": case.coupling.ranks, "steps": steps,
            "snapshots": snapshots, "solver_wall_s": solver_wall, "max_speed": max_speed}
