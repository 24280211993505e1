"""``run_dem``: the native DEM-only run (loop, output, progress) around :class:`DemModel`.

The step size is ``time.dem_dt`` if given (refused above t_c/20, naming both numbers),
else ``time.dem_dt_fraction * t_c``; it is then shortened so that the output interval
is a whole number of steps.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from .model import DemModel

__all__ = ["run_dem", "dem_time_step"]

log = logging.getLogger(__name__)


def dem_time_step(case: Any, model: DemModel) -> float:
    """The DEM step (s) of a case before aligning it with the output interval (:meth:`DemModel.case_time_step`)."""
    return model.case_time_step(case)


def run_dem(case: Any, out_dir: str | Path) -> dict[str, Any]:
    """Run a DEM-only scene natively into ``out_dir`` through the one loop.

    :class:`coupler.simulation.Simulation` with :class:`coupler.native.participants.NativeDem`:
    ``results.h5``, ``vtk/grains.pvd`` (and ``vtk/bed.vtp`` for a bed of spheres); the DEM step
    is shortened so that the output interval is a whole number of steps.

    Returns
    -------
    dict
        The loop's summary with the DEM's numbers: bodies, spheres, steps, dt_s, t_c_s, frames,
        wall_s, sphere_steps_per_s, kinetic_energy_J, potential_energy_J, exited, rebuilds.
    """
    from coupler.native.participants import NativeDem
    from coupler.simulation import Simulation

    return Simulation(case, out_dir, dem=NativeDem()).run()
