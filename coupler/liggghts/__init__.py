"""LIGGGHTS side of the external path: input writer, ctypes driver, worker process.

For other engineers (e.g. ``benchmarks/dem_throughput.py``)::

    from coupler.liggghts.run import run_liggghts_steps
    numbers = run_liggghts_steps(case, n_steps=200)   # setup and insertion not timed
    numbers["sphere_steps_per_s"], numbers["steps_per_s"], numbers["n_spheres"], numbers["dt_s"]

    from coupler.liggghts.run import open_session
    dem, inp = open_session(case, work_dir)           # a LiggghtsWorker + the written input
    dem.call("advance", 100)                          # DEM steps
    state = dem.call("state")                         # position, velocity, omega, quaternion, mass, inertia
    dem.call("set_fluid_loads", force, torque)        # (N, 3) each, our body order, act from now on
    dem.close()

The coupled loop uses :class:`coupler.liggghts.participant.LiggghtsParticipant`
(``initialize(case)``, ``advance(dt)``, ``read(name)``, ``write(name, array)``,
``get_state()``/``set_state()``, ``finalize()``).

``coupler run CASE`` with ``coupling.backend = "external"`` and no ``[fluid]`` calls
:func:`coupler.liggghts.run.run_liggghts` (same ``results.h5`` layout as native).

Modules: :mod:`~coupler.liggghts.writer` (case -> LIGGGHTS input from
``liggghts_templates/``), :mod:`~coupler.liggghts.library` (ctypes over
``libliggghts.so.3``), :mod:`~coupler.liggghts.session` (a scene stepped in process),
:mod:`~coupler.liggghts.worker` (the process that isolates LIGGGHTS's ``MPI_Abort``),
:mod:`~coupler.liggghts.run` (DEM-only runs).
"""

import importlib
from typing import Any

__all__ = [
    "LiggghtsInput",
    "LiggghtsParticipant",
    "LiggghtsWorker",
    "open_session",
    "run_liggghts",
    "run_liggghts_steps",
    "write_input",
]

_HOME = {
    "LiggghtsInput": "writer",
    "LiggghtsParticipant": "participant",
    "LiggghtsWorker": "worker",
    "open_session": "run",
    "run_liggghts": "run",
    "run_liggghts_steps": "run",
    "write_input": "writer",
}


def __getattr__(name: str) -> Any:
    # lazy, so that the worker process (which imports coupler.liggghts.worker) loads neither
    # numba nor h5py
    if name in _HOME:
        return getattr(importlib.import_module(f"coupler.liggghts.{_HOME[name]}"), name)
    raise AttributeError(f"module 'coupler.liggghts' has no attribute '{name}'")
