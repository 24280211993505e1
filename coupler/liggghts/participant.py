"""LIGGGHTS as the DEM participant of a run (:class:`coupler.coupling.participant.DemParticipant`).

The engine runs in a worker process (:mod:`coupler.liggghts.worker`); per coupling step
one short message goes through its socket and the per-body arrays through shared memory
(:mod:`coupler.liggghts.shared`):

1. :meth:`~LiggghtsParticipant.write` keeps ``fluid_force`` / ``fluid_torque`` here (held
   until written again) and marks them changed;
2. :meth:`~LiggghtsParticipant.advance` puts the loads into the shared blocks (only when
   changed), and the worker applies them, runs the DEM steps and writes ``xcm``, ``vcm``,
   ``angmom`` and the principal axes straight into the shared blocks;
3. :meth:`~LiggghtsParticipant.read` takes what it needs from there: the quaternion and
   the angular velocity are computed here (numba, :mod:`coupler.liggghts.exchange_kernels`)
   only when read; mass and principal moments were read once at :meth:`initialize`; the
   contact force and the contact list are asked of the worker only when read.

Quantities (the table of :mod:`coupler.coupling.participant`, our body order, SI, world
frame): ``position`` unwrapped across periodic faces, ``quaternion``, ``velocity``,
``omega``, ``mass``, ``inertia`` (principal moments), ``contact_force`` (LIGGGHTS's total
force at the last force evaluation minus weight and fluid load), ``exit_time`` (``inf``
while inside), ``sphere_position`` (wrapped), ``sphere_radius``, ``sphere_body``,
``contacts``.

Exits. A body whose centre of mass has crossed an ``outflow`` or ``atmosphere`` face at the
end of an :meth:`advance` gets that time as its ``exit_time`` (the native DEM marks it at
the DEM step of the crossing; here the resolution is one coupling step). From then on it
reports the pose of that moment, zero velocities and no contacts, as natively, and is
parked in LIGGGHTS (stopped, its weight cancelled by the fluid load).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.case import Case
from coupler.coupling.participant import DemParticipant
from coupler.errors import CaseError, CouplerError
from coupler.liggghts.exchange_kernels import omega_from_axes, quaternions_from_axes, spheres_from_axes
from coupler.liggghts.run import _open_faces, check_initial_state, open_session
from coupler.liggghts.session import _rotation
from coupler.liggghts.shared import SharedBodies
from coupler.liggghts.worker import LiggghtsWorker
from coupler.placement import InitialBodies, initial_bodies

__all__ = ["LiggghtsParticipant"]

FloatArray = npt.NDArray[np.float64]

_MOTION = ("xcm", "vcm", "angmom", "ex", "ey", "ez")


class LiggghtsParticipant(DemParticipant):
    """The LIGGGHTS DEM of a scene, driven through a worker process and shared memory.

    Parameters
    ----------
    work_dir : str or Path
        Folder for LIGGGHTS's input (``in.clumps``), sphere files, log and screen files.
    timeout : float, optional
        Longest wait for one answer of the worker (s): a worker that dies or stops
        (SIGSTOP) is reported in one line within it. None: the case's ``coupling.timeout``,
        else sized from the measured step time (:func:`coupler.liggghts.worker.call_timeout`).

    Examples
    --------
    >>> dem = LiggghtsParticipant("work")  # doctest: +SKIP
    >>> dem.initialize(case)
    >>> dem.write("fluid_force", force)
    >>> dem.advance(10 * dem.substep_dt())
    >>> dem.read("position")
    """

    engine = "liggghts"

    def __init__(self, work_dir: str | Path, *, timeout: float | None = None) -> None:
        self.work_dir = Path(work_dir).absolute()  # the worker runs in its own folder: no relative paths
        self._timeout_arg = timeout
        self._worker: LiggghtsWorker | None = None
        self._shared: SharedBodies | None = None
        self._case: Case | None = None
        self._bodies: InitialBodies | None = None
        self.dem_dt = 0.0
        self.time = 0.0
        self.steps = 0
        self.n_bodies = 0

    # ------------------------------------------------------------------ life cycle
    def initialize(self, case: Case, bodies: InitialBodies | None = None, *, dt: float | None = None) -> None:
        """Write the input, start LIGGGHTS and insert the bodies in their initial state.

        Parameters
        ----------
        case : Case
            The scene (``[grains]`` required).
        bodies : InitialBodies, optional
            Initial bodies overriding the case's (e.g. the end of an earlier run); default
            :func:`coupler.placement.initial_bodies`.
        dt : float, optional
            A DEM step (s) shorter than the case's.

        Raises
        ------
        CaseError
            No grains, or initial overlaps above 1 % of the
            smaller radius (refused before LIGGGHTS starts, as on the native path).
        ExternalCodeError
            LIGGGHTS failed (its own error line).
        """
        self.finalize()
        if case.grains is None:
            raise CaseError(f"{case.source_path}: grains: the LIGGGHTS participant needs [grains]")
        if bodies is None:
            bodies = initial_bodies(case)
        check_initial_state(case, bodies)
        self._case = case
        self._bodies = bodies
        n = bodies.count
        self.n_bodies = n
        self.timeout = self._timeout_arg if self._timeout_arg is not None else case.coupling.timeout
        self._open_faces = _open_faces(case)
        self._lower = np.asarray(case.domain.lower, dtype=np.float64)
        self._length = np.asarray(case.domain.upper, dtype=np.float64) - self._lower
        self._periodic = np.array([case.boundaries.face(f"{a}_min").type == "periodic" for a in "xyz"])
        self._gravity = np.asarray(case.domain.gravity, dtype=np.float64)
        counts = [len(bodies.templates[int(c)].radii) for c in bodies.class_index]
        self._sphere_body = np.repeat(np.arange(n, dtype=np.int64), counts)
        self._sphere_offset = (np.concatenate([bodies.templates[int(c)].spheres_body.centres
                                               for c in bodies.class_index]) if n else np.zeros((0, 3)))
        self._sphere_radius = (np.concatenate([bodies.templates[int(c)].spheres_body.radii
                                               for c in bodies.class_index]) if n else np.zeros(0))
        self._force = np.zeros((n, 3))
        self._torque = np.zeros((n, 3))
        self._applied = np.zeros((n, 3))  # fluid force LIGGGHTS used in the last step
        self._exit_time = np.full(n, math.inf)
        self._exited = np.zeros(n, dtype=bool)
        self._any_exited = False
        self._position = bodies.position.copy()  # unwrapped
        self._xcm = bodies.position.copy()  # wrapped, LIGGGHTS's
        self._velocity = bodies.velocity.copy()
        self._angmom = np.zeros((n, 3))
        rot = _rotation(bodies.quaternion) if n else np.zeros((0, 3, 3))
        self._axes = {k: np.ascontiguousarray(rot[:, :, a]) for a, k in enumerate(("ex", "ey", "ez"))}
        self._start(np.arange(n, dtype=np.int64), bodies, dt=dt, check=False)
        mass, inertia = self._dem.call("constants")
        self._mass = np.empty(n)
        self._inertia = np.empty((n, 3))
        self._mass[self._live] = mass
        self._inertia[self._live] = inertia
        self.time = 0.0
        self.steps = 0
        self._gather(unwrap=False)

    def _start(self, live: npt.NDArray[np.int64], bodies: InitialBodies, dt: float | None, check: bool) -> None:
        """Start a worker with the bodies ``live`` (our indices) of ``bodies`` inserted."""
        assert self._case is not None
        subset = InitialBodies(bodies.templates, bodies.class_names, bodies.class_index[live],
                               bodies.position[live], bodies.quaternion[live], bodies.velocity[live],
                               bodies.omega[live])
        worker, inp = open_session(self._case, self.work_dir, bodies=subset, dt=dt, contacts=True,
                                   timeout=self.timeout, check_overlaps=check)
        try:
            shared = SharedBodies(len(live) + inp.n_fixed_bodies)
            try:
                worker.call("attach", shared.path)
            finally:
                shared.unlink()
            worker.call("exchange", 0, False, True)
        except BaseException:
            worker.close()
            raise
        self._worker, self._shared = worker, shared
        self._live = live
        self.dem_dt = inp.dt
        self._loads_changed = True
        self._derived: dict[str, Any] = {}

    @property
    def _dem(self) -> LiggghtsWorker:
        if self._worker is None:
            raise CouplerError("liggghts: call initialize(case) first")
        return self._worker

    def _require(self) -> None:
        if self._worker is None:
            raise CouplerError("liggghts: call initialize(case) first")

    def finalize(self) -> None:
        """Close LIGGGHTS and the shared memory (idempotent)."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None
        if self._shared is not None:
            self._shared.close()
            self._shared = None

    @property
    def worker_pid(self) -> int | None:
        """Process id of the LIGGGHTS worker (None when not running)."""
        return None if self._worker is None else self._worker.pid

    # ------------------------------------------------------------------ stepping
    def stable_dt(self) -> float:
        """The DEM step of the input (s): :meth:`advance` takes whole numbers of it."""
        return self.dem_dt

    def substep_dt(self) -> float:
        """The DEM step of the input (s)."""
        return self.dem_dt

    def set_substep_dt(self, dt: float) -> None:
        """Shorten the DEM step to ``dt`` (s), e.g. to a whole number of steps per output interval.

        Refused above the step of the input (which the contact law's step rule chose).
        """
        if not (0.0 < dt <= self.dem_dt * (1.0 + 1e-12)):
            raise CouplerError(f"liggghts: the DEM step {dt:g} s may only be shortened (input: {self.dem_dt:g} s)")
        self._dem.call("set_timestep", float(dt))
        self.dem_dt = float(dt)

    def diagnostics(self) -> dict[str, Any]:
        """DEM steps, the step (s) and LIGGGHTS's own time since the last call (s): loads, ``run``, motion."""
        out: dict[str, Any] = {"dem_steps": self.steps, "dt_s": self.dem_dt, "bodies": self.n_bodies}
        if self._worker is not None:
            loads, run, motion, exchanges = self._dem.call("exchange_timings")
            out.update(last_loads_seconds=loads, last_run_seconds=run, last_motion_seconds=motion,
                       exchanges_timed=exchanges)
        return out

    def _send_loads(self) -> None:
        assert self._shared is not None
        live = self._live
        m = len(live)
        if self._all_inside and m == self.n_bodies:
            np.copyto(self._shared["force"][:m], self._force)
            np.copyto(self._shared["torque"][:m], self._torque)
            np.copyto(self._applied, self._force)
            return
        force = self._force[live].copy()
        torque = self._torque[live].copy()
        parked = self._exited[live]
        # a parked body: weight cancelled, no torque
        force[parked] = -self._mass[live][parked, None] * self._gravity[None, :]
        torque[parked] = 0.0
        self._shared["force"][:m] = force
        self._shared["torque"][:m] = torque
        self._applied[live] = force

    def advance(self, dt: float) -> float:
        """Advance by ``dt`` (s), a whole number of DEM steps; returns the new time (s).

        Raises
        ------
        CouplerError
            ``dt`` is not a whole number (>= 1) of DEM steps.
        ExternalCodeError
            LIGGGHTS failed, its worker died, or it gave no answer within the timeout.
        """
        worker = self._dem
        steps = int(round(dt / self.dem_dt)) if self.dem_dt > 0 else 0
        if not math.isfinite(dt) or steps < 1 or abs(steps * self.dem_dt - dt) > 1e-9 * abs(dt):
            raise CouplerError(f"liggghts: advance({dt:g} s) is not a whole number of DEM steps of {self.dem_dt:g} s")
        changed = self._loads_changed
        if changed:
            self._send_loads()
        worker.call("exchange", steps, changed, steps=steps)
        self._loads_changed = False
        self.steps += steps
        self.time += steps * self.dem_dt
        self._gather(unwrap=True)
        self._mark_exits()
        return self.time

    def _gather(self, unwrap: bool) -> None:
        """Copy the live, inside bodies' motion from the shared blocks; unwrap positions."""
        assert self._shared is not None
        self._derived = {}
        shared = self._shared
        live = self._live
        n = self.n_bodies
        if self._all_inside and len(live) == n:
            # every body in LIGGGHTS and inside, in our order: plain copies
            xcm = shared["xcm"][:n]
            if unwrap and self._periodic.any():
                d = xcm - self._xcm
                d -= self._periodic * self._length * np.round(d / self._length)
                self._position += d
            else:
                np.copyto(self._position, xcm)
            np.copyto(self._xcm, xcm)
            np.copyto(self._velocity, shared["vcm"][:n])
            np.copyto(self._angmom, shared["angmom"][:n])
            for k in ("ex", "ey", "ez"):
                np.copyto(self._axes[k], shared[k][:n])
            return
        inside = live[~self._exited[live]]
        rows = np.flatnonzero(~self._exited[live])
        xcm = shared["xcm"][rows]
        if unwrap:
            d = xcm - self._xcm[inside]
            d -= self._periodic * self._length * np.round(d / self._length)
            self._position[inside] += d
        else:
            self._position[inside] = xcm
        self._xcm[inside] = xcm
        self._velocity[inside] = shared["vcm"][rows]
        self._angmom[inside] = shared["angmom"][rows]
        for k in ("ex", "ey", "ez"):
            self._axes[k][inside] = shared[k][rows]

    @property
    def _all_inside(self) -> bool:
        return not self._any_exited

    def _mark_exits(self) -> None:
        if not self._open_faces:
            return
        newly = np.zeros(self.n_bodies, dtype=bool)
        for axis, side, value in self._open_faces:
            newly |= side * (self._xcm[:, axis] - value) > 0.0
        newly &= ~self._exited
        if not newly.any():
            return
        self._exit_time[newly] = self.time
        self._exited |= newly
        self._any_exited = True
        self._velocity[newly] = 0.0
        self._angmom[newly] = 0.0
        self._derived = {}
        # park them in LIGGGHTS: stop now, weight cancelled from the next step on
        where = np.flatnonzero(newly[self._live])
        if len(where):
            self._dem.call("stop", where)
            self._loads_changed = True

    # ------------------------------------------------------------------ exchange
    def read(self, name: str) -> Any:
        """A quantity of :data:`coupler.coupling.participant.BODY_READ` (a copy).

        Raises
        ------
        CouplerError
            An unknown name (the valid ones listed), or a participant not initialized.
        """
        self.check_name(name)
        self._require()
        if name == "position":
            return self._position.copy()
        if name == "velocity":
            return self._velocity.copy()
        if name == "mass":
            return self._mass.copy()
        if name == "inertia":
            return self._inertia.copy()
        if name == "exit_time":
            return self._exit_time.copy()
        if name == "exit_events":  # no feed, no recirculation: each body leaves once
            left = np.flatnonzero(np.isfinite(self._exit_time))
            left = left[np.argsort(self._exit_time[left], kind="stable")]
            return left.astype(np.int64), self._exit_time[left].copy(), self._position[left].copy()
        if name == "active":  # LIGGGHTS runs no feed: every body is in from the start
            return ~np.isfinite(self._exit_time)
        if name == "sphere_radius":
            return self._sphere_radius.copy()
        if name == "sphere_body":
            return self._sphere_body.copy()
        if name in ("quaternion", "omega", "sphere_position", "contact_force", "contacts"):
            if name not in self._derived:
                self._derived[name] = self._derive(name)
            value = self._derived[name]
            return tuple(v.copy() for v in value) if isinstance(value, tuple) else value.copy()
        raise AssertionError(name)  # pragma: no cover - check_name lists every name

    def _derive(self, name: str) -> Any:
        n = self.n_bodies
        ex, ey, ez = self._axes["ex"], self._axes["ey"], self._axes["ez"]
        if name == "quaternion":
            out = np.empty((n, 4))
            quaternions_from_axes(ex, ey, ez, out)
            return out
        if name == "omega":
            out = np.empty((n, 3))
            omega_from_axes(self._angmom, ex, ey, ez, self._inertia, out)
            return out
        if name == "sphere_position":
            out = np.empty((len(self._sphere_body), 3))
            spheres_from_axes(self._xcm, ex, ey, ez, self._sphere_body, self._sphere_offset, self._lower,
                              self._length, self._periodic, out)
            return out
        if name == "contact_force":
            assert self._shared is not None
            self._dem.call("fill", "fcm")
            live = self._live
            total = self._shared["fcm"][: len(live)]
            contact = np.zeros((n, 3))
            contact[live] = total - self._mass[live, None] * self._gravity[None, :] - self._applied[live]
            contact[self._exited] = 0.0
            return contact
        pairs, force, point = self._dem.call("contacts")
        pairs = np.where(pairs >= 0, self._live[np.maximum(pairs, 0)], -1)
        keep = ~(self._exited[np.maximum(pairs, 0)] & (pairs >= 0)).any(axis=1)
        return pairs[keep], force[keep], point[keep]

    def write(self, name: str, values: npt.ArrayLike) -> None:
        """Set ``fluid_force`` (N) or ``fluid_torque`` (N m, about the centre of mass), (N, 3).

        They act from the next :meth:`advance` on and hold until written again.

        Raises
        ------
        CouplerError
            An unknown name, a wrong shape or a non-finite value.
        """
        self.check_name(name, writing=True)
        array = np.asarray(values, dtype=np.float64)
        if array.shape != (self.n_bodies, 3):
            raise CouplerError(f"liggghts: {name} has shape {array.shape}, want ({self.n_bodies}, 3)")
        if not np.all(np.isfinite(array)):
            bad = int(np.flatnonzero(~np.isfinite(array).all(axis=1))[0])
            raise CouplerError(f"liggghts: {name} of body {bad} is not finite")
        target = self._force if name == "fluid_force" else self._torque
        target[...] = array
        self._loads_changed = True

    # ------------------------------------------------------------------ checkpoints
    def get_state(self) -> dict[str, Any]:
        """A checkpoint: time, steps, poses, velocities, angular momenta, exits and the loads."""
        self._require()
        return {
            "time": self.time,
            "steps": self.steps,
            "position": self._position.copy(),
            "wrapped_position": self._xcm.copy(),
            "quaternion": self.read("quaternion"),
            "velocity": self._velocity.copy(),
            "angular_momentum": self._angmom.copy(),
            "omega": self.read("omega"),
            "exit_time": self._exit_time.copy(),
            "fluid_force": self._force.copy(),
            "fluid_torque": self._torque.copy(),
        }

    def set_state(self, state: dict[str, Any], orientation_tolerance: float = 1e-12) -> None:
        """Return to a checkpoint of :meth:`get_state`.

        LIGGGHTS 3.8 cannot set a body's orientation after insertion (the multisphere
        quaternions are not reachable from the library). If every body in LIGGGHTS has the
        checkpoint's orientation (``1 - |q.q'| <= orientation_tolerance``), centres,
        velocities and angular momenta are overwritten in place. Otherwise the bodies are
        re-inserted: LIGGGHTS is restarted with the checkpoint's bodies (those that had not
        left) at their poses and velocities, which costs a start (seconds for 1000 clumps).

        Notes
        -----
        Not restored, either way: LIGGGHTS's tangential contact history (a re-insertion
        starts without one; an in-place restore keeps the current one), and the contact
        forces of the first half kick (those of the last force evaluation). So a restore
        is exact for bodies out of contact, and a first-order perturbation of contacts.
        """
        self._require()
        assert self._bodies is not None
        n = self.n_bodies
        saved_q = np.asarray(state["quaternion"], dtype=np.float64)
        if saved_q.shape != (n, 4):
            raise CouplerError(f"liggghts: checkpoint of {len(saved_q)} bodies for a scene of {n}")
        assert self._shared is not None
        m = len(self._live)
        now_q = np.empty((m, 4))
        quaternions_from_axes(self._shared["ex"][:m], self._shared["ey"][:m], self._shared["ez"][:m], now_q)
        gap = float(np.max(1.0 - np.abs(np.einsum("ij,ij->i", now_q, saved_q[self._live])))) if m else 0.0
        exit_time = np.asarray(state["exit_time"], dtype=np.float64).copy()
        exited = np.isfinite(exit_time)
        wrapped = np.asarray(state["wrapped_position"], dtype=np.float64)
        velocity = np.asarray(state["velocity"], dtype=np.float64)
        angmom = np.asarray(state["angular_momentum"], dtype=np.float64)
        if gap <= orientation_tolerance:
            self._dem.call("set_motion", wrapped[self._live], velocity[self._live], angmom[self._live])
            self._dem.call("exchange", 0, False, True)
            self._derived = {}
        else:
            live = np.flatnonzero(~exited).astype(np.int64)
            bodies = InitialBodies(self._bodies.templates, self._bodies.class_names, self._bodies.class_index,
                                   wrapped, saved_q, velocity, np.asarray(state["omega"], dtype=np.float64))
            dt = self.dem_dt
            self.finalize()
            self._start(live, bodies, dt=dt, check=False)
        self._exit_time = exit_time
        self._exited = exited
        self._any_exited = bool(exited.any())
        self._position = np.asarray(state["position"], dtype=np.float64).copy()
        self._xcm = wrapped.copy()
        self._velocity = velocity.copy()
        self._angmom = angmom.copy()
        rot = _rotation(saved_q) if n else np.zeros((0, 3, 3))
        for a, k in enumerate(("ex", "ey", "ez")):
            self._axes[k][...] = rot[:, :, a]
        self._gather(unwrap=False)
        self._position[~exited] = np.asarray(state["position"], dtype=np.float64)[~exited]
        self._force = np.asarray(state["fluid_force"], dtype=np.float64).copy()
        self._torque = np.asarray(state["fluid_torque"], dtype=np.float64).copy()
        self._loads_changed = True
        self.time = float(state["time"])
        self.steps = int(state["steps"])
        if exited[self._live].any():
            self._dem.call("stop", np.flatnonzero(exited[self._live]))
