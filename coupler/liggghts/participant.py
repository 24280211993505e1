"""LIGGGHTS as a participant of a coupled run (the interface every engine implements).

``initialize(case)``, ``advance(dt)``, ``read(name)``, ``write(name, array)``,
``get_state()`` / ``set_state(state)``, ``finalize()`` (ARCHITECTURE.md, in the spirit of
preCICE's solver dummy). Exchanged quantities, per body in our order, world frame, SI:

* read: ``position`` (N, 3) m, ``velocity`` m/s, ``omega`` rad/s, ``quaternion`` (N, 4),
  ``angular_momentum`` kg m2/s, ``mass`` (N,) kg, ``inertia`` (N, 3) kg m2;
* write: ``fluid_force`` (N, 3) N and ``fluid_torque`` (N, 3) N m about the centre of
  mass; they act from the next step on and hold until written again.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.case import Case
from coupler.errors import CouplerError
from coupler.liggghts.run import open_session
from coupler.liggghts.worker import LiggghtsWorker
from coupler.placement import InitialBodies

__all__ = ["LiggghtsParticipant", "READABLE", "WRITABLE"]

#: Quantities :meth:`LiggghtsParticipant.read` returns.
READABLE = ("position", "velocity", "omega", "quaternion", "angular_momentum", "mass", "inertia")
#: Quantities :meth:`LiggghtsParticipant.write` accepts.
WRITABLE = ("fluid_force", "fluid_torque")


class LiggghtsParticipant:
    """The LIGGGHTS DEM of a scene, driven through a worker process.

    Parameters
    ----------
    work_dir : str or Path
        Folder for LIGGGHTS's input, log and screen files.
    """

    def __init__(self, work_dir: str | Path) -> None:
        self.work_dir = Path(work_dir)
        self._worker: LiggghtsWorker | None = None
        self._state: dict[str, np.ndarray] | None = None
        self.dem_dt = 0.0
        self.time = 0.0
        self.n_bodies = 0
        self._loads: dict[str, np.ndarray] = {}

    def initialize(self, case: Case, bodies: InitialBodies | None = None, dt: float | None = None) -> None:
        """Write the input, start LIGGGHTS and insert the bodies in their initial state."""
        self._worker, inp = open_session(case, self.work_dir, bodies=bodies, dt=dt)
        self.dem_dt = inp.dt
        self.n_bodies = inp.bodies.count
        self._loads = {name: np.zeros((self.n_bodies, 3)) for name in WRITABLE}
        self.time = 0.0
        self._state = None

    @property
    def _dem(self) -> LiggghtsWorker:
        if self._worker is None:
            raise CouplerError("LIGGGHTS participant: call initialize(case) first")
        return self._worker

    def advance(self, dt: float) -> float:
        """Advance by ``dt`` (s), a whole number of DEM steps; returns the new time (s)."""
        steps = int(round(dt / self.dem_dt))
        if steps < 1 or abs(steps * self.dem_dt - dt) > 1e-9 * dt:
            raise CouplerError(
                f"LIGGGHTS participant: advance({dt:g} s) is not a whole number of DEM steps of {self.dem_dt:g} s"
            )
        self._dem.call("advance", steps)
        self.time += steps * self.dem_dt
        self._state = None
        return self.time

    def read(self, name: str) -> np.ndarray:
        """A per-body quantity (see :data:`READABLE`)."""
        if name not in READABLE:
            raise CouplerError(f"LIGGGHTS participant: cannot read '{name}' (valid: {', '.join(READABLE)})")
        if self._state is None:
            self._state = self._dem.call("state")
        return np.array(self._state[name], copy=True)

    def write(self, name: str, values: npt.ArrayLike) -> None:
        """Set a per-body load (see :data:`WRITABLE`), (N, 3)."""
        if name not in WRITABLE:
            raise CouplerError(f"LIGGGHTS participant: cannot write '{name}' (valid: {', '.join(WRITABLE)})")
        array = np.asarray(values, dtype=np.float64)
        if array.shape != (self.n_bodies, 3):
            raise CouplerError(f"LIGGGHTS participant: {name} has shape {array.shape}, want ({self.n_bodies}, 3)")
        self._loads[name] = array.copy()
        self._dem.call("set_fluid_loads", self._loads["fluid_force"], self._loads["fluid_torque"])
        self._state = None

    def get_state(self) -> dict[str, Any]:
        """A checkpoint: time, poses, velocities, angular momenta and the loads."""
        state = self._dem.call("motion")
        self._state = None
        return {
            "time": self.time,
            "position": state["position"],
            "velocity": state["velocity"],
            "angular_momentum": state["angular_momentum"],
            "quaternion": self.read("quaternion"),
            **{name: value.copy() for name, value in self._loads.items()},
        }

    def set_state(self, state: dict[str, Any], orientation_tolerance: float = 1e-12) -> None:
        """Return to a checkpoint of :meth:`get_state`.

        LIGGGHTS 3.8 cannot set body orientations after insertion (its quaternions are
        not reachable from the library), so a checkpoint whose orientations differ from
        the current ones by more than ``orientation_tolerance`` is refused. The first
        half kick after a restore uses the forces of LIGGGHTS's last force evaluation
        (exact for forces that do not change, such as free flight).
        """
        current = self.read("quaternion")
        saved = np.asarray(state["quaternion"], dtype=np.float64)
        gap = float(np.max(1.0 - np.abs(np.einsum("ij,ij->i", current, saved)))) if len(saved) else 0.0
        if gap > orientation_tolerance:
            raise CouplerError(
                "LIGGGHTS participant: cannot restore body orientations after insertion "
                f"(largest 1 - |q.q'| = {gap:.3g}); restart from the case instead"
            )
        self._dem.call("set_motion", state["position"], state["velocity"], state["angular_momentum"])
        for name in WRITABLE:
            self._loads[name] = np.asarray(state[name], dtype=np.float64).copy()
        self._dem.call("set_fluid_loads", self._loads["fluid_force"], self._loads["fluid_torque"])
        self.time = float(state["time"])
        self._state = None

    def finalize(self) -> None:
        """Close LIGGGHTS (idempotent)."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None
