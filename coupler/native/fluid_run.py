"""The loop of a native fluid-only scene: time step control, fixed bed, output, progress.

``run_fluid(case, out_dir)`` is called by :func:`coupler.runner.run_case` for scenes with a
``[fluid]`` section and no grains. It writes ``results.h5`` (the ``/fluid`` group: cell-centre
coordinates and snapshots of ``case.output.fields`` every ``case.output_interval`` s, plus one
``/time`` entry per snapshot) and, with ``output.vtk``, ``vtk/fluid_NNNN.vtr`` with
``vtk/fluid.pvd`` for ParaView.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.native.free_surface import box_fraction_ccc
from coupler.native.grid import Grid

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


def run_fluid(case: Any, out_dir: str | Path) -> dict[str, Any]:
    """Run a native fluid-only scene into ``out_dir`` through the one loop.

    :class:`coupler.simulation.Simulation` with :class:`coupler.native.participants.NativeFluid`
    (a fixed bed is the model's own solid at rest).

    Returns
    -------
    dict
        ``steps``, ``end_time`` (s), ``cells``, ``cell_steps_per_second``, ``water_volume_change``
        (relative), ``alpha_min``, ``alpha_max``, ``pressure_iterations_mean``/``_max``,
        ``pressure_residual_max`` (of the solves that end a step), ``inner_pressure_residual_max``
        (of the inner Heun stage's solves), ``pressure_solver``, ``max_speed`` (m/s).

    Raises
    ------
    CaseError
        A fixed ``time.dt`` above the stable limit (both numbers given).
    CouplerError
        A blow-up; every snapshot written before stays in ``results.h5``.
    """
    from coupler.native.participants import NativeFluid
    from coupler.simulation import Simulation

    return Simulation(case, out_dir, fluid=NativeFluid(coupled=False)).run()
