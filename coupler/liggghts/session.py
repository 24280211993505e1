"""A LIGGGHTS DEM scene driven step by step: the participant that runs inside the worker.

:class:`LiggghtsSession` loads a script written by :func:`coupler.liggghts.writer.write_input`,
inserts the bodies, sets their exact initial state and then advances, reads and writes
per-body quantities in the order of :class:`coupler.placement.InitialBodies` (our
body index, not LIGGGHTS's tags; the map is checked once after insertion).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import numpy.typing as npt

from coupler.errors import ExternalCodeError
from coupler.liggghts.exchange_kernels import third_axis
from coupler.liggghts.library import LIBRARY_NAME, LiggghtsLibrary, omega_from_angular_momentum
from coupler.liggghts.shared import SharedBodies

__all__ = ["LiggghtsSession", "angular_momentum"]

FloatArray = npt.NDArray[np.float64]


def _rotation(q: FloatArray) -> FloatArray:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1),
        ],
        axis=1,
    )


def angular_momentum(quaternion: FloatArray, principal_moments: FloatArray, omega: FloatArray) -> FloatArray:
    """World angular momentum L = R I* R^T omega (kg m2/s) of bodies.

    Parameters
    ----------
    quaternion : (N, 4) array
        Body-to-world unit quaternions, scalar first.
    principal_moments : (N, 3) array
        Body-frame diagonal inertia (kg m2).
    omega : (N, 3) array
        World angular velocity (rad/s).
    """
    rot = _rotation(np.asarray(quaternion, dtype=np.float64))
    body = np.einsum("nji,nj->ni", rot, omega)  # R^T omega
    return np.einsum("nij,nj->ni", rot, principal_moments * body)


class LiggghtsSession:
    """One DEM scene in LIGGGHTS, advanced step by step.

    Parameters
    ----------
    script : str or Path
        Input script (``in.clumps``).
    log_path, screen_path : str or Path
        LIGGGHTS log and screen files.
    position, velocity, omega : (N, 3) arrays
        Initial centre of mass (m), velocity (m/s), angular velocity (rad/s) of the
        moving bodies, in our order (= insertion order).
    quaternion : (N, 4) array
        Initial orientation (scalar first, body to world).
    principal_moments : (N, 3) array
        Body inertia (kg m2), used for the initial angular momentum.
    n_fixed_bodies : int
        Bodies inserted after the grains that never move (a fixed rough bed).
    dt : float
        DEM step (s).
    position_tolerance : float
        Largest allowed distance (m) between a LIGGGHTS body after insertion and ours.
    wall_planes : sequence of (int, float)
        The wall fixes' planes, axis and position (m), as ``LiggghtsInput.wall_planes``:
        :meth:`contacts` lists the sphere-wall contacts from them (the script must store the
        wall forces, ``write_input(contacts=True)``).
    periodic_lengths : (3,) floats
        Box length (m) of each periodic axis, 0 for the others: on MPI ranks the fluid loads go
        to the spheres (``LiggghtsLibrary.atom_weights``), whose offsets from the centre of
        mass are taken to the nearest image.

    Notes
    -----
    Under ``mpirun`` every rank builds the same session and runs the same calls (see
    :func:`coupler.liggghts.worker.serve_ranks`); every per-body read is LIGGGHTS's sum over
    the ranks, so each rank holds the whole state; writes take rank 0's values.
    """

    def __init__(
        self,
        script: str | Path,
        log_path: str | Path,
        screen_path: str | Path,
        position: npt.ArrayLike,
        velocity: npt.ArrayLike,
        omega: npt.ArrayLike,
        quaternion: npt.ArrayLike,
        principal_moments: npt.ArrayLike,
        n_fixed_bodies: int,
        dt: float,
        position_tolerance: float = 1.0e-9,
        library: str = LIBRARY_NAME,
        wall_planes: tuple[tuple[int, float], ...] = (),
        periodic_lengths: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.dt = float(dt)
        self.wall_planes = tuple((int(a), float(v)) for a, v in wall_planes)
        self.steps = 0
        self._elapsed = 0.0  # time (s) at the last change of the step
        self._steps_at_dt = 0
        self.n = len(np.asarray(position))
        self.n_fixed = int(n_fixed_bodies)
        self.lib = LiggghtsLibrary(log_path, screen_path, library=library, periodic_lengths=periodic_lengths)
        self.lib.file(script)
        self.lib.run(1, setup=True)
        total = self.lib.n_bodies
        if total != self.n + self.n_fixed:
            raise ExternalCodeError(
                f"LIGGGHTS: inserted {total} bodies, expected {self.n + self.n_fixed} (log: {log_path})"
            )
        start = np.asarray(position, dtype=np.float64)
        got = self.lib.body_vector("xcm")
        gap = float(np.abs(got[: self.n] - start).max()) if self.n else 0.0
        if gap > position_tolerance:
            raise ExternalCodeError(
                f"LIGGGHTS: bodies were not inserted in order at their positions (largest gap {gap:.3g} m)"
            )
        self._fixed_state = got[self.n :].copy()
        lmom = angular_momentum(np.asarray(quaternion, float), np.asarray(principal_moments, float),
                                np.asarray(omega, float))
        zeros = np.zeros((self.n_fixed, 3))
        self.lib.set_motion(
            position=np.vstack([start, got[self.n :]]),
            velocity=np.vstack([np.asarray(velocity, np.float64), zeros]),
            angular_momentum=np.vstack([lmom, zeros]),
        )
        self._atom_body: np.ndarray | None = None
        # half kicks of a load change already in vcm / angmom, consumed by the next step
        self._pending_v = np.zeros((self.n + self.n_fixed, 3))
        self._pending_l = np.zeros((self.n + self.n_fixed, 3))
        self._kicked = False  # pending kicks not all zero
        self._force = np.zeros((self.n + self.n_fixed, 3))
        self._torque = np.zeros((self.n + self.n_fixed, 3))
        self._shared: SharedBodies | None = None
        # LIGGGHTS's own vcm / angmom when known without reading them (after an exchange)
        self._now: tuple[FloatArray, FloatArray] | None = None

    @property
    def time(self) -> float:
        """Simulated time (s) since the initial state."""
        return self._elapsed + (self.steps - self._steps_at_dt) * self.dt

    def advance(self, n_steps: int) -> float:
        """Advance ``n_steps`` DEM steps; returns the new time (s)."""
        self._now = None
        self.lib.run(int(n_steps))
        self.steps += int(n_steps)
        if n_steps >= 1:
            self._pending_v[...] = 0.0
            self._pending_l[...] = 0.0
            self._kicked = False
        return self.time

    def state(self) -> dict[str, np.ndarray]:
        """Per-body state of the moving bodies at the current time, our order (see ``LiggghtsLibrary.state``)."""
        full = self.lib.state()
        full["velocity"] = full["velocity"] - self._pending_v
        if np.any(self._pending_l):
            full["angular_momentum"] = full["angular_momentum"] - self._pending_l
            axes = full["axes"]
            full["omega"] = omega_from_angular_momentum(
                full["angular_momentum"], axes[:, :, 0], axes[:, :, 1], axes[:, :, 2], full["inertia"]
            )
        return {k: v[: self.n] for k, v in full.items()}

    def motion(self) -> dict[str, np.ndarray]:
        """Position, velocity and angular momentum of the moving bodies at the current time."""
        full = self.lib.motion()
        full["velocity"] = full["velocity"] - self._pending_v
        full["angular_momentum"] = full["angular_momentum"] - self._pending_l
        return {k: v[: self.n] for k, v in full.items()}

    def total_force(self) -> np.ndarray:
        """Total force (N) on each moving body at the last force evaluation (contacts, gravity, fluid)."""
        return self.lib.body_vector("fcm")[: self.n]

    # ------------------------------------------------------------------ shared-memory exchange
    def attach(self, path: str) -> int:
        """Map the orchestrator's :class:`~coupler.liggghts.shared.SharedBodies` file; returns the
        number of bodies its blocks must hold (moving bodies, then the fixed bed)."""
        total = self.n + self.n_fixed
        if self.lib.rank == 0:
            self._shared = SharedBodies(total, path)
        else:
            # the other ranks get the same values into blocks of their own: LIGGGHTS's reads are
            # MPI_Allreduce sums, whose receive buffers must not be one memory on two ranks
            self._shared = SharedBodies(total)
            self._shared.unlink()
        return total

    def exchange(self, n_steps: int, loads_changed: bool, refresh: bool = False) -> float:
        """One coupling step through shared memory; returns the new time (s).

        Parameters
        ----------
        n_steps : int
            DEM steps to run (0: none).
        loads_changed : bool
            Take the fluid force and torque of the moving bodies from the ``force`` and
            ``torque`` blocks first (they act from now on, as :meth:`set_fluid_loads`).
        refresh : bool
            Write the motion blocks even without steps.

        Notes
        -----
        After steps (or with ``refresh``) the blocks ``xcm``, ``vcm``, ``angmom``, ``ex``,
        ``ey``, ``ez`` hold the state at the current time: ``data_liggghts_to_of`` writes
        into them directly (``ez = ex x ey``, LIGGGHTS's frame being orthonormal and
        right-handed). Mass and inertia never change and are not read again.
        """
        shared = self._shared
        if shared is None:
            raise ExternalCodeError("LIGGGHTS: exchange before attach")
        started = time.perf_counter()
        if loads_changed:
            self._force[: self.n] = shared["force"][: self.n]
            self._torque[: self.n] = shared["torque"][: self.n]
            if self._now is None:
                full = self.lib.motion()
                self._now = (full["velocity"], full["angular_momentum"])
            kick_v, kick_l = self.lib.set_fluid_loads(self._force, self._torque, dt=self.dt, vcm=self._now[0],
                                                      angmom=self._now[1])
            self._pending_v += kick_v
            self._pending_l += kick_l
            self._kicked = True
        loaded = time.perf_counter()
        if n_steps > 0:
            self.advance(n_steps)
        ran = time.perf_counter()
        if n_steps > 0 or refresh:
            for block, name in (("xcm", "xcm"), ("vcm", "vcm"), ("angmom", "angmom"), ("ex", "ex_space"),
                                ("ey", "ey_space")):
                self.lib.body_vector_into(name, shared[block])
            # the third axis of the right-handed orthonormal frame (one read fewer)
            third_axis(shared["ex"], shared["ey"], shared["ez"])
            if self._now is None or self._now[0].shape != shared["vcm"].shape:
                self._now = (np.empty_like(shared["vcm"]), np.empty_like(shared["angmom"]))
            np.copyto(self._now[0], shared["vcm"])
            np.copyto(self._now[1], shared["angmom"])
            if self._kicked:
                vcm, angmom = shared["vcm"], shared["angmom"]
                vcm -= self._pending_v
                angmom -= self._pending_l
        parts = (loaded - started, ran - loaded, time.perf_counter() - ran)
        self._exchange_seconds = [a + b for a, b in zip(self._exchange_seconds, parts, strict=True)]
        self._exchanges += 1
        return self.time

    _exchange_seconds = (0.0, 0.0, 0.0)
    _exchanges = 0

    def exchange_timings(self) -> tuple[float, float, float, int]:
        """Wall time (s) of the :meth:`exchange` parts summed since the last call: loads
        applied, DEM steps, motion written; and the number of exchanges (the driver
        benchmark's split). Resets the sums."""
        out = (*self._exchange_seconds, self._exchanges)
        self._exchange_seconds, self._exchanges = (0.0, 0.0, 0.0), 0
        return out

    def fill(self, block: str) -> None:
        """Write ``fcm`` (total force at the last force evaluation, N) into its shared block."""
        if self._shared is None or block != "fcm":
            raise ExternalCodeError(f"LIGGGHTS: cannot fill '{block}'")
        self.lib.body_vector_into("fcm", self._shared["fcm"])

    def constants(self) -> tuple[FloatArray, FloatArray]:
        """Mass (kg) and principal moments (kg m2) of the moving bodies, our order."""
        mass, inertia = self.lib.constants()
        return mass[: self.n].copy(), inertia[: self.n].copy()

    def atoms(self) -> tuple[FloatArray, FloatArray, npt.NDArray[np.int64]]:
        """LIGGGHTS's own spheres: centres (m), radii (m) and body (our index, -1: the fixed bed)."""
        owner = self.lib.atom_body() - 1
        owner[(owner >= self.n) | (owner < 0)] = -1
        return self.lib.atom_position(), self.lib.atom_radius(), owner

    def set_fluid_loads(self, force: npt.ArrayLike, torque: npt.ArrayLike) -> None:
        """Fluid force (N) and torque (N m) on each moving body, (N, 3), acting from now on."""
        self._now = None
        self._force[: self.n] = np.asarray(force, dtype=np.float64).reshape(self.n, 3)
        self._torque[: self.n] = np.asarray(torque, dtype=np.float64).reshape(self.n, 3)
        kick_v, kick_l = self.lib.set_fluid_loads(self._force, self._torque, dt=self.dt)
        self._pending_v += kick_v
        self._pending_l += kick_l
        self._kicked = True

    def contacts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Contacts of the moving bodies: with other bodies, the fixed bed and the walls.

        Returns
        -------
        body_pair : (M, 2) int array
            Our body indices, a moving body first; -1 for the fixed bed or a wall (as on the
            native path). Sphere-sphere rows come from ``compute pair/gran/local``, then
            one row per sphere touching a wall plane (the wall fixes' stored forces).
        force : (M, 3) array
            Force on the first body of the pair (N).
        point : (M, 3) array
            Contact point (m): LIGGGHTS's for sphere pairs; for a wall the middle of the
            overlap along the plane's normal.
        """
        atoms, force, point = self.lib.contacts()
        if self._atom_body is None or len(self._atom_body) != self.lib.n_atoms:
            self._atom_body = self.lib.atom_body()
        owner = self._atom_body - 1
        owner[(owner >= self.n) | (owner < 0)] = -1
        pair = owner[atoms - 1]
        keep = pair[:, 0] != pair[:, 1]
        pair, force, point = pair[keep], force[keep], point[keep]
        # a moving body first
        swap = pair[:, 0] < 0
        pair[swap] = pair[swap][:, ::-1]
        force[swap] = -force[swap]
        rows = [(pair, force, point)]
        if self.wall_planes:
            centre, radius = self.lib.atom_position(), self.lib.atom_radius()
            for k, (axis, value) in enumerate(self.wall_planes):
                wall = self.lib.wall_force(k)
                touching = np.nonzero(np.any(wall != 0.0, axis=1) & (owner >= 0))[0]
                if not len(touching):
                    continue
                c = centre[touching]
                offset = value - c[:, axis]
                wpoint = c.copy()
                # the sphere's surface reaches c + sign r, the plane is at `value`: their middle
                wpoint[:, axis] = 0.5 * (c[:, axis] + np.sign(offset) * radius[touching] + value)
                wpair = np.stack([owner[touching], np.full(len(touching), -1)], axis=1)
                rows.append((wpair, wall[touching], wpoint))
        return (np.concatenate([r[0] for r in rows]).astype(np.int64), np.concatenate([r[1] for r in rows]),
                np.concatenate([r[2] for r in rows]))

    def set_motion(self, position: npt.ArrayLike, velocity: npt.ArrayLike, angular_momentum: npt.ArrayLike) -> None:
        """Overwrite centres (m), velocities (m/s), angular momenta (kg m2/s) of the moving bodies.

        The first half kick after this uses the forces of the last force evaluation.
        """
        self._now = None
        full = self.lib.motion()
        for name, values in (("position", position), ("velocity", velocity), ("angular_momentum", angular_momentum)):
            full[name][: self.n] = np.asarray(values, dtype=np.float64).reshape(self.n, 3)
        # keep a pending half kick of a load change (it belongs to the stored force)
        full["velocity"][: self.n] += self._pending_v[: self.n]
        full["angular_momentum"][: self.n] += self._pending_l[: self.n]
        self.lib.set_motion(full["position"], full["velocity"], full["angular_momentum"])

    def stop(self, bodies: npt.ArrayLike) -> None:
        """Set the velocity and angular momentum of the given bodies (our indices) to zero."""
        index = np.atleast_1d(np.asarray(bodies, dtype=np.int64))
        self._now = None
        full = self.lib.motion()
        full["velocity"][index] = self._pending_v[index]
        full["angular_momentum"][index] = self._pending_l[index]
        self.lib.set_motion(velocity=full["velocity"], angular_momentum=full["angular_momentum"])

    def direct_access(self, on: bool | None = None) -> bool:
        """Switch the direct views of LIGGGHTS's per-body arrays on or off (None: keep) and say
        whether they are in use now (:meth:`LiggghtsLibrary.views_in_use`; off, every per-body
        read and write goes through the coupling interface's copies)."""
        if on is not None:
            self.lib.use_views = bool(on)
        return self.lib.views_in_use()

    def command(self, line: str) -> None:
        """Pass one LIGGGHTS command through (diagnostics and tests)."""
        self.lib.command(line)

    def set_timestep(self, dt: float) -> None:
        """Change the DEM step (s) between runs (LIGGGHTS's ``timestep`` command)."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ExternalCodeError(f"LIGGGHTS: timestep must be > 0 (got {dt})")
        self.lib.command(f"timestep {float(dt)!r}")
        # LIGGGHTS's integrators (fix multisphere's dtv, dtf) keep the step of the last setup:
        # the ``timestep`` command alone leaves them, and the ``pre no`` runs never redo it, so the
        # velocities would go on with the old step while the clock took the new one (a sphere
        # settled 1.3 % fast after the loop shortened the step). A setup run (``run 0``) re-reads
        # it. Its force evaluation takes in the loads already set, so a half kick of a load change
        # still pending in vcm / angmom (see set_fluid_loads) is taken out first: the next step's
        # first half kick now uses the new loads itself.
        self._now = None
        if np.any(self._pending_v) or np.any(self._pending_l):
            full = self.lib.motion()
            self.lib.set_motion(velocity=full["velocity"] - self._pending_v,
                                angular_momentum=full["angular_momentum"] - self._pending_l)
            self._pending_v[...] = 0.0
            self._pending_l[...] = 0.0
        self.lib.command("run 0")
        self._elapsed = self.time
        self._steps_at_dt = self.steps
        self.dt = float(dt)

    def close(self) -> None:
        if self._shared is not None:
            self._shared.close()
            self._shared = None
        self.lib.close()
