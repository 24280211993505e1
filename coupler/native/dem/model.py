"""``DemModel``: the native DEM of rigid gravel clumps (one step at a time).

The model owns the state and takes steps; the run loop (output, progress) lives in
:mod:`coupler.native.dem.run`, and the coupled loop (issue 7) drives the same model
through :meth:`DemModel.step`, :meth:`DemModel.set_external` and the read-only state.

Order of operations of one step: see :mod:`coupler.native.dem.step_kernels`.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from coupler.contact_law import DT_FRACTION_MAX, ContactLaw, check_dem_step, dem_step, impact_speed
from coupler.errors import CaseError, CouplerError
from coupler.native.threads import SERIAL_DEM_SPHERES

from . import step_kernels
from .contact_kernels import HISTORY
from .walls import Walls, walls_from_case

__all__ = ["Clump", "DemModel", "SORTS", "DT_FRACTION_MAX", "ThreadChooser"]

FloatArray = npt.NDArray[np.float64]

#: Neighbour-list sorts; the default (counting) was the faster one here (see benchmarks/dem_throughput.py).
SORTS = ("counting", "bitonic")

#: Neighbour cells per largest contact cutoff ``2 r_max + skin`` along each axis (cell lists).
CELLS_PER_CUTOFF = 3

#: Most neighbour cells per sphere (moving and fixed): a grid finer than this is coarsened.
CELLS_PER_SPHERE = 8

#: Thread counts stay chosen for this many ``step`` calls before the other count is timed again.
RETRY_CALLS = 64


class ThreadChooser:
    """Pick the numba thread count of the DEM steps by timing them (the results do not depend on it).

    Each parallel region of a step costs a thread wake-up and join: about 30 us on an idle
    2-core machine with numba's tbb layer, and a scheduler time slice (milliseconds) when
    another process holds the second core. Below ``SERIAL_DEM_SPHERES`` moving spheres
    (:mod:`coupler.native.threads`) a step always runs on one thread. Above, the first
    ``step`` calls run on all threads and on one, the wall time per sphere-step of each is
    kept (exponential average) and the faster count is used; every ``RETRY_CALLS`` calls the
    other one is timed again, so the choice follows the machine's load.
    """

    def __init__(self, n_spheres: int, fixed: int | None) -> None:
        self.fixed = fixed
        self.serial = n_spheres < SERIAL_DEM_SPHERES
        self.cost: dict[int, float] = {}
        self.calls = 0

    def choose(self, available: int) -> int:
        """Threads for the next call (at most ``available``)."""
        if self.fixed is not None:
            return max(1, min(self.fixed, available))
        if self.serial or available <= 1:
            return 1
        for n in (available, 1):
            if n not in self.cost:
                return n
        best = min(self.cost, key=self.cost.get)
        if self.calls % RETRY_CALLS == RETRY_CALLS - 1:
            return 1 if best != 1 else available
        return best

    def record(self, threads: int, seconds_per_sphere_step: float) -> None:
        """Time of a call made with ``threads`` threads."""
        self.calls += 1
        old = self.cost.get(threads)
        self.cost[threads] = seconds_per_sphere_step if old is None else 0.5 * (old + seconds_per_sphere_step)


@dataclass(frozen=True)
class Clump:
    """A rigid clump template in its principal frame (centre of mass at the origin).

    Attributes
    ----------
    offsets : (n, 3) float64, m
        Sphere centres in the body frame.
    radii : (n,) float64, m
    mass : float, kg
    inertia : (3,) float64, kg m^2
        Principal moments, along body x, y, z.
    diameter : float, m
        Equivalent-volume diameter (for output; NaN if unknown).
    """

    offsets: FloatArray
    radii: FloatArray
    mass: float
    inertia: FloatArray
    diameter: float = float("nan")

    @classmethod
    def from_grain(cls, grain: Any) -> Clump:
        """From a :class:`coupler.grains.Grain` (union mass properties, principal frame)."""
        spheres = grain.spheres_body
        return cls(np.asarray(spheres.centres, dtype=np.float64), np.asarray(spheres.radii, dtype=np.float64),
                   float(grain.mass), np.asarray(grain.principal_moments, dtype=np.float64),
                   float(grain.equivalent_diameter))

    @classmethod
    def sphere(cls, radius: float, density: float) -> Clump:
        """A single solid sphere (m, kg/m^3)."""
        mass = density * 4.0 / 3.0 * math.pi * radius**3
        return cls(np.zeros((1, 3)), np.array([radius]), mass, np.full(3, 0.4 * mass * radius**2), 2.0 * radius)


def _rotate(q: FloatArray, v: FloatArray, inverse: bool = False) -> FloatArray:
    """Rotate rows of v by the rows of q (scalar first); inverse: world -> body."""
    w = q[:, :1]
    u = q[:, 1:] * (-1.0 if inverse else 1.0)
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


class DemModel:
    """Rigid clumps of spheres with Voigt / Hertz-Mindlin contacts, walls and fixed bed spheres.

    Parameters
    ----------
    clumps : sequence of Clump
        Templates (one per grain class).
    class_index : (N,) int
        Template of each body.
    position : (N, 3) float64, m
        Centres of mass.
    quaternion : (N, 4) float64
        Orientation, scalar first, body (principal) -> world.
    velocity : (N, 3) float64, m/s
    omega : (N, 3) float64, rad/s
        World-frame angular velocity.
    law : ContactLaw
    walls : Walls or None
        Wall planes, exits and periodic axes (None: none).
    gravity : (3,) float64, m/s^2
    domain_lower, domain_upper : (3,) float64, m
        Box of the neighbour grid (and of the periodic axes).
    fixed_centres, fixed_radii : arrays or None
        Immovable spheres of a rough bed (M, 3) and (M,), m.
    skin : float or None
        Verlet skin, m (None: half the smallest moving sphere radius, as the LIGGGHTS input writer sets).
    sort : {"counting", "bitonic"}
        Cell-list sort.
    overlap_tolerance : float
        Largest initial overlap accepted, as a fraction of the smaller radius.
    source : str
        Name used in error messages (the case file).
    threads : int or None
        numba threads for the steps (None: chosen by :class:`ThreadChooser`, one below
        ``coupler.native.threads.SERIAL_DEM_SPHERES`` moving spheres).
    """

    def __init__(
        self,
        clumps: Sequence[Clump],
        class_index: npt.ArrayLike,
        position: npt.ArrayLike,
        quaternion: npt.ArrayLike,
        velocity: npt.ArrayLike,
        omega: npt.ArrayLike,
        law: ContactLaw,
        *,
        walls: Walls | None = None,
        gravity: npt.ArrayLike = (0.0, 0.0, -9.81),
        domain_lower: npt.ArrayLike,
        domain_upper: npt.ArrayLike,
        fixed_centres: npt.ArrayLike | None = None,
        fixed_radii: npt.ArrayLike | None = None,
        skin: float | None = None,
        sort: str = "counting",
        overlap_tolerance: float = 0.01,
        source: str = "<model>",
        threads: int | None = None,
        entry_time: npt.ArrayLike | None = None,
        feed: Any = None,
    ) -> None:
        self.threads = threads
        if sort not in SORTS:
            raise CouplerError(f"dem sort '{sort}' is not one of {list(SORTS)}")
        self.source = source
        self.law = law
        self.walls = walls if walls is not None else Walls()
        self.sort = sort
        cls = np.asarray(class_index, dtype=np.int64).reshape(-1)
        n = len(cls)
        self.class_index = cls
        self.clumps = list(clumps)
        self._position = np.array(position, dtype=np.float64).reshape(n, 3)
        q = np.array(quaternion, dtype=np.float64).reshape(n, 4)
        self._quaternion = q / np.linalg.norm(q, axis=1, keepdims=True)
        self._velocity = np.array(velocity, dtype=np.float64).reshape(n, 3)
        self._mass = np.array([self.clumps[k].mass for k in cls], dtype=np.float64)
        self._inv_mass = 1.0 / self._mass if n else np.zeros(0)
        self._inertia = np.array([self.clumps[k].inertia for k in cls], dtype=np.float64).reshape(n, 3)
        omega_w = np.array(omega, dtype=np.float64).reshape(n, 3)
        self._omega_body = _rotate(self._quaternion, omega_w, inverse=True) if n else np.zeros((0, 3))
        self._omega = omega_w.copy()
        self.gravity = np.asarray(gravity, dtype=np.float64).reshape(3)
        self.lower = np.asarray(domain_lower, dtype=np.float64).reshape(3)
        self.upper = np.asarray(domain_upper, dtype=np.float64).reshape(3)
        self.box_length = self.upper - self.lower
        self.periodic = np.asarray(self.walls.periodic, dtype=np.bool_).reshape(3)

        counts = np.array([len(self.clumps[k].radii) for k in cls], dtype=np.int64)
        self.body_sphere_start = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(counts, out=self.body_sphere_start[1:])
        s = int(self.body_sphere_start[-1])
        self.n_spheres = s
        self._sphere_offset = (np.concatenate([self.clumps[k].offsets for k in cls]) if n
                               else np.zeros((0, 3)))
        moving_radius = np.concatenate([self.clumps[k].radii for k in cls]) if n else np.zeros(0)
        fc = np.zeros((0, 3)) if fixed_centres is None else np.asarray(fixed_centres, np.float64).reshape(-1, 3)
        fr = np.zeros(0) if fixed_radii is None else np.asarray(fixed_radii, np.float64).reshape(-1)
        self.n_fixed = len(fr)
        self._all_position = np.zeros((s + self.n_fixed, 3))
        self._all_position[s:] = fc
        self._all_radius = np.concatenate([moving_radius, fr])
        self._all_body = np.concatenate([np.repeat(np.arange(n, dtype=np.int64), counts),
                                         np.full(self.n_fixed, -1, dtype=np.int64)])
        if np.any(self._all_radius <= 0.0):
            raise CouplerError(f"{source}: sphere radii must be > 0")
        # a fed grain (coupler.feed) waits, inactive, until its entry time; NaN: not entered yet
        self.feed = feed
        planned = np.zeros(n) if entry_time is None else np.asarray(entry_time, dtype=np.float64).reshape(n)
        self._fed = np.zeros(n, dtype=np.bool_)
        if feed is not None:
            self._fed[n - feed.count:] = True  # the fed grains follow those there at the start
        self._active = ~self._fed
        self._entry_time = np.where(self._active, 0.0, np.nan)
        self._planned_entry = planned
        self._exit_time = np.full(n, np.nan)
        # every exit (coupler.feed: a recirculated body leaves many times); _exit_time is the kernel's mark
        # of a body out now, _first_exit its first exit, _logged: its current exit is in the log
        self._first_exit = np.full(n, np.nan)
        self._logged = np.zeros(n, dtype=np.bool_)
        self._exit_log: list[tuple[int, float, tuple[float, float, float]]] = []
        self.reentries = 0
        self._external_force = np.zeros((n, 3))
        self._external_torque = np.zeros((n, 3))
        self._body_force = np.zeros((n, 3))
        self._body_torque = np.zeros((n, 3))
        self._total_force = np.zeros((n, 3))
        self._total_torque = np.zeros((n, 3))
        self._velocity_predicted = np.zeros((n, 3))
        self._omega_predicted = np.zeros((n, 3))
        self.time = 0.0
        self.steps = 0
        self.rebuilds = 0
        self._image = np.zeros((n, 3))

        r_min = float(moving_radius.min()) if s else 1.0
        self.skin = 0.5 * r_min if skin is None else float(skin)
        r_max = float(self._all_radius.max()) if len(self._all_radius) else 1.0
        cutoff = 2.0 * r_max + self.skin
        if np.any(self.box_length <= 0.0):
            raise CouplerError(f"{source}: domain: upper must exceed lower")
        for a in range(3):
            if self.periodic[a] and self.box_length[a] < 2.0 * cutoff:
                raise CaseError(f"{source}: domain: periodic length {self.box_length[a]:.4g} m along "
                                f"{'xyz'[a]} is below twice the contact cutoff {cutoff:.4g} m")
        # neighbour cells: a fraction of the largest cutoff (each sphere scans its own reach), at most
        # CELLS_PER_SPHERE cells per sphere
        size = cutoff / CELLS_PER_CUTOFF
        while True:
            self.n_cells = np.maximum(1, np.floor(self.box_length / size)).astype(np.int64)
            if np.prod(self.n_cells) <= CELLS_PER_SPHERE * len(self._all_radius) + 64 or np.all(self.n_cells == 1):
                break
            size *= 1.25
        self.cell_size = self.box_length / self.n_cells

        self._wall_shear = np.zeros((s, len(self.walls.friction), HISTORY))
        self._wall_force = np.zeros((s, len(self.walls.friction), 3))
        self._wall_touch = np.zeros((s, len(self.walls.friction)), dtype=np.bool_)
        self._chooser = ThreadChooser(s, threads)
        with self._thread_count():
            self._rebuild_spheres()
            self._check_inside(overlap_tolerance)
            empty = np.zeros(1, dtype=np.int64)
            self._lists = self._build_lists(empty, np.zeros(0, np.int64), np.zeros((0, HISTORY)))
            self._reference = self._all_position[:s].copy()
            self._compute_forces(dt=0.0)
        self._check_overlaps(overlap_tolerance)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_case(cls, case: Any, rolling_friction: float | None = None, **options: Any) -> DemModel:
        """The DEM of a case: bodies from :func:`coupler.placement.initial_bodies`, walls from
        ``case.boundaries`` and ``case.bed``, fixed spheres from :func:`coupler.placement.fixed_bed_spheres`.
        ``rolling_friction`` (None: the case's, else 0) and ``options`` go to the constructor's law and keywords.

        Raises
        ------
        CaseError
            Overlapping or misplaced grains, non-positive stiffness, periodic box too short, a
            ``time.dem_dt`` above t_c/20 (:func:`coupler.contact_law.dem_step`, the rule of both engines).
        """
        from coupler.placement import fixed_bed_spheres, initial_bodies

        src = case.source_path
        if case.contact.normal_stiffness <= 0.0 or case.contact.kt <= 0.0:
            raise CaseError(f"{src}: contact.normal_stiffness: must be > 0")
        bodies = initial_bodies(case)
        clumps = [Clump.from_grain(g) for g in bodies.templates]
        fixed_c, fixed_r = fixed_bed_spheres(case)
        model = cls(clumps, bodies.class_index, bodies.position, bodies.quaternion, bodies.velocity, bodies.omega,
                    ContactLaw.from_case(case.contact, rolling_friction), walls=walls_from_case(case),
                    gravity=case.domain.gravity,
                    domain_lower=case.domain.lower, domain_upper=case.domain.upper,
                    fixed_centres=fixed_c, fixed_radii=fixed_r, source=src, entry_time=bodies.entry_time,
                    feed=bodies.feed, **options)
        model.case_time_step(case)
        return model

    def case_time_step(self, case: Any) -> float:
        """The DEM step (s) of ``case`` before any alignment with an output interval or fluid step.

        ``time.dem_dt`` (refused above t_c/20 with both numbers) or ``time.dem_dt_fraction`` t_c,
        by :func:`coupler.contact_law.dem_step`, with t_c from :meth:`contact_duration`.
        """
        return dem_step(self.contact_duration(), case.time.dem_dt, case.time.dem_dt_fraction, case.source_path)

    # ------------------------------------------------------------------ internals
    @contextlib.contextmanager
    def _thread_count(self) -> Iterator[int]:
        """numba threads for this model's kernels (see :class:`ThreadChooser`; never more than the
        caller allows), restored after. Yields the count."""
        previous = numba.get_num_threads()
        n = self._chooser.choose(previous)
        numba.set_num_threads(n)
        try:
            yield n
        finally:
            numba.set_num_threads(previous)

    def _rebuild_spheres(self) -> None:
        if self.n_spheres:
            from .clumps_kernels import rebuild_sphere_positions

            rebuild_sphere_positions(self._position, self._quaternion, self._all_body[:self.n_spheres],
                                     self._sphere_offset, self._all_position)

    def _build_lists(self, old_start, old_neighbour, old_shear):  # noqa: ANN001, ANN202
        row_start, neighbour, shear, rev_start, rev_pair = step_kernels.rebuild_lists(
            self._all_position, self._all_radius, self._all_body, self.n_spheres, self._active,
            self.lower, self.cell_size, self.n_cells, self.box_length, self.periodic, self.skin,
            self.sort == "bitonic", old_start, old_neighbour, old_shear)
        k = len(neighbour)
        return [row_start, neighbour, shear, np.zeros((k, 3)), np.zeros((k, 8)), np.zeros(k, dtype=np.bool_),
                rev_start, rev_pair]

    def _compute_forces(self, dt: float) -> None:
        row_start, neighbour, shear, pair_force, pair_arm, in_contact, rev_start, rev_pair = self._lists
        step_kernels.compute_forces(
            self.body_sphere_start, self._all_position, self._all_radius, self._all_body, self.n_spheres,
            self._position, self._velocity, self._omega, self._mass, self._active,
            row_start, neighbour, shear, pair_force, pair_arm, in_contact, rev_start, rev_pair,
            self.walls.point, self.walls.normal, self.walls.friction, self._wall_shear, self._wall_force,
            self._wall_touch, self.box_length, self.periodic, dt, *self.law.kernel_args(), self.law.friction,
            self._body_force, self._body_torque, self._inertia, self.law.rolling_friction, self.law.cap_code)

    def _check_inside(self, tolerance: float) -> None:
        s = self.n_spheres
        if not s:
            return
        inside = self._active[self._all_body[:s]]  # fed grains wait outside the box
        c = self._all_position[:s][inside]
        r = self._all_radius[:s][inside]
        body = self._all_body[:s][inside]
        bad = np.zeros(len(r), dtype=bool)
        for a in range(3):
            if not self.periodic[a]:
                bad |= (c[:, a] < self.lower[a]) | (c[:, a] > self.upper[a])
        if bad.any():
            ids = sorted(set(body[bad].tolist()))
            raise CaseError(f"{self.source}: grains: bodies {ids[:20]} lie outside the domain "
                            f"{self.lower.tolist()}..{self.upper.tolist()}")
        if len(self.walls.friction):
            depth = r[:, None] - ((c[:, None, :] - self.walls.point[None]) * self.walls.normal[None]).sum(axis=2)
            worst = (depth / r[:, None]).max(axis=1)
            bad = worst > tolerance
            if bad.any():
                ids = sorted(set(body[bad].tolist()))
                raise CaseError(f"{self.source}: grains: bodies {ids[:20]} start inside a wall "
                                f"(deepest {worst.max():.3g} of a radius, tolerance {tolerance:g})")

    def _check_overlaps(self, tolerance: float) -> None:
        row_start, neighbour, _, _, _, in_contact, _, _ = self._lists
        if not in_contact.any():
            return
        rows = np.repeat(np.arange(self.n_spheres), np.diff(row_start))
        k = np.nonzero(in_contact)[0]
        i, j = rows[k], neighbour[k]
        d = self._all_position[j] - self._all_position[i]
        d -= self.box_length * np.round(d / self.box_length) * self.periodic
        delta = self._all_radius[i] + self._all_radius[j] - np.linalg.norm(d, axis=1)
        rel = delta / np.minimum(self._all_radius[i], self._all_radius[j])
        bad = rel > tolerance
        if bad.any():
            pairs = sorted({(int(self._all_body[a]), int(self._all_body[b])) for a, b in zip(i[bad], j[bad],
                                                                                               strict=True)})
            raise CaseError(f"{self.source}: grains: bodies overlap at start beyond {tolerance:g} of a radius "
                            f"(deepest {rel.max():.3g}); body pairs (-1 = fixed bed) {pairs[:10]}")

    # ------------------------------------------------------------------ time step
    def contact_duration(self, speed: float | None = None) -> float:
        """Shortest contact duration t_c (s): two of the lightest bodies (m_eff = m_min / 2).

        For Hertz the impact speed (m/s) is ``speed`` or :func:`coupler.contact_law.impact_speed`
        of the current body speeds (the largest of them, the free-fall speed over the longest
        side of the domain and 0.1 m/s).
        """
        if speed is None:
            speed = impact_speed(self._velocity, self.gravity, self.box_length)
        return self.law.shortest_contact_duration(self._mass, self._all_radius[:self.n_spheres], speed)

    def stable_dt(self) -> float:
        """Largest accepted DEM step (s): t_c / 20 (:data:`coupler.contact_law.DT_FRACTION_MAX`)."""
        return DT_FRACTION_MAX * self.contact_duration()

    def check_dt(self, dt: float, key: str = "time.dem_dt") -> None:
        """Refuse a step above t_c/20, naming both numbers (:func:`coupler.contact_law.check_dem_step`)."""
        check_dem_step(dt, self.contact_duration(), self.source, key)

    # ------------------------------------------------------------------ stepping
    def set_external(self, force: npt.ArrayLike, torque: npt.ArrayLike) -> None:
        """Hold an external force (N) and torque about the centre of mass (N m), world frame, (N, 3)
        each, added at every sub-step until changed (the fluid force of a coupled run)."""
        self._external_force[...] = np.asarray(force, dtype=np.float64).reshape(-1, 3)
        self._external_torque[...] = np.asarray(torque, dtype=np.float64).reshape(-1, 3)

    def step(self, dt: float, n_steps: int = 1) -> None:
        """Advance ``n_steps`` steps of ``dt`` (s); refuses ``dt`` above t_c/20."""
        if n_steps < 1 or len(self._mass) == 0:
            self.time += dt * max(n_steps, 0)
            return
        self.check_dt(dt, key="dem step")
        if self.feed is not None:
            if self.feed.recirculate:
                self.recirculate(self.time)
            # the kernel runs in segments that end where the next fed grain is due
            while n_steps > 0:
                self.enter_due(self.time + dt)
                waiting = self._planned_entry[np.isnan(self._entry_time)]
                later = waiting[waiting > self.time + dt]
                k = n_steps if not len(later) else int(min(n_steps, max(1, math.ceil((later.min() - self.time) / dt
                                                                                   - 1e-9) - 1)))
                self._step(dt, k)
                n_steps -= k
            return
        self._step(dt, n_steps)

    def _step(self, dt: float, n_steps: int) -> None:
        before = self._position.copy()
        with self._thread_count() as n_threads:
            started = time.perf_counter()
            out = self._advance(dt, n_steps)
            self._chooser.record(n_threads, (time.perf_counter() - started) / (n_steps * max(1, self.n_spheres)))
        self._lists = list(out[:8])
        self.rebuilds += int(out[8])
        self.time += n_steps * dt
        self.steps += n_steps
        if self.periodic.any():
            jump = self._position - before
            self._image -= np.round(jump / self.box_length) * self.periodic

    def _advance(self, dt: float, n_steps: int) -> tuple:
        row_start, neighbour, shear, pair_force, pair_arm, in_contact, rev_start, rev_pair = self._lists
        out = step_kernels.advance(
            int(n_steps), float(dt), float(self.time),
            self._position, self._quaternion, self._velocity, self._omega_body, self._omega, self._inv_mass,
            self._mass, self._inertia, self._active, self._exit_time,
            self.body_sphere_start, self._all_body, self._sphere_offset, self._all_position, self._all_radius,
            self.n_spheres, self._external_force, self._external_torque, self.gravity,
            self._body_force, self._body_torque, self._total_force, self._total_torque,
            row_start, neighbour, shear, pair_force, pair_arm, in_contact, rev_start, rev_pair, self._reference,
            self.walls.point, self.walls.normal, self.walls.friction, self._wall_shear, self._wall_force,
            self._wall_touch, self.lower, self.cell_size, self.n_cells, self.box_length, self.periodic, self.skin,
            self.sort == "bitonic", self.walls.exit_axis, self.walls.exit_side, self.walls.exit_coordinate,
            *self.law.kernel_args(), self.law.friction, self._velocity_predicted, self._omega_predicted,
            self.law.rolling_friction, self.law.cap_code)
        return out

    def enter_due(self, now: float) -> None:
        """Fed grains due by ``now`` (s) enter the feed region where they touch nothing (coupler.feed).

        The draws are seeded by (seed, body, DEM step), so a resumed run repeats them; a grain that
        finds no free place waits for the next call."""
        from coupler.feed import free_entry

        due = np.flatnonzero(np.isnan(self._entry_time) & (self._planned_entry <= now * (1.0 + 1e-12)))
        if not len(due):
            return
        feed = self.feed
        s = self.n_spheres
        for b in due:
            live = np.concatenate([self._active[self._all_body[:s]], np.ones(self.n_fixed, dtype=bool)])
            clump = self.clumps[self.class_index[b]]
            bounding = float(np.max(np.linalg.norm(clump.offsets, axis=1) + clump.radii))
            rng = np.random.default_rng([feed.seed, int(b), int(self.steps)])
            found = free_entry(clump.offsets, clump.radii, bounding, feed.lower, feed.upper,
                               self._all_position[live], self._all_radius[live], self.walls.point, self.walls.normal,
                               rng)
            if found is None:
                continue
            self._place(b, *found, now)

    def _place(self, b: int, p: FloatArray, q: FloatArray, now: float) -> None:
        """Body ``b`` enters at ``p``, orientation ``q``, with the feed velocity at ``now`` (s)."""
        from coupler.placement import rotation_matrix

        lo, hi = self.body_sphere_start[b], self.body_sphere_start[b + 1]
        self._position[b] = p
        self._quaternion[b] = q
        self._velocity[b] = self.feed.velocity
        self._omega_body[b] = 0.0
        self._omega[b] = 0.0
        self._velocity_predicted[b] = self.feed.velocity
        self._omega_predicted[b] = 0.0
        self._body_force[b] = 0.0
        self._body_torque[b] = 0.0
        self._image[b] = 0.0
        self._all_position[lo:hi] = p + self._sphere_offset[lo:hi] @ rotation_matrix(q).T
        self._reference[lo:hi] = np.inf  # the Verlet list is rebuilt at the next step, with it
        self._active[b] = True
        self._entry_time[b] = now

    def _log_exits(self) -> None:
        """Append the exits the kernel marked since the last call to the exit log."""
        new = np.flatnonzero(np.isfinite(self._exit_time) & ~self._logged)
        for b in new[np.argsort(self._exit_time[new], kind="stable")]:
            self._exit_log.append((int(b), float(self._exit_time[b]), tuple(float(v) for v in self._position[b])))
        self._logged[new] = True
        first = new[np.isnan(self._first_exit[new])]
        self._first_exit[first] = self._exit_time[first]

    def recirculate(self, now: float) -> int:
        """Bodies that left the box enter again in the feed region (``grains.feed.recirculate``,
        :mod:`coupler.feed`): the same body, its class and shape, at the feed velocity where it touches
        nothing (:func:`coupler.feed.free_entry`, draws seeded by seed, body and DEM step); one that finds
        no place stays out, frozen past the exit, until the next call. Returns how many entered."""
        from coupler.feed import free_entry

        self._log_exits()
        out = np.flatnonzero(np.isfinite(self._exit_time) & ~self._active)
        entered = 0
        s = self.n_spheres
        for b in out[np.argsort(self._exit_time[out], kind="stable")]:
            live = np.concatenate([self._active[self._all_body[:s]], np.ones(self.n_fixed, dtype=bool)])
            clump = self.clumps[self.class_index[b]]
            bounding = float(np.max(np.linalg.norm(clump.offsets, axis=1) + clump.radii))
            rng = np.random.default_rng([self.feed.seed, int(b), int(self.steps)])
            found = free_entry(clump.offsets, clump.radii, bounding, self.feed.lower, self.feed.upper,
                               self._all_position[live], self._all_radius[live], self.walls.point,
                               self.walls.normal, rng)
            if found is None:
                continue
            self._place(int(b), *found, now)
            self._exit_time[b] = np.nan
            self._logged[b] = False
            entered += 1
        self.reentries += entered
        return entered

    def waiting(self) -> int:
        """Bodies out of the box now (with recirculation: waiting to enter again)."""
        return int(np.sum(np.isfinite(self._exit_time) & ~self._active))

    def exit_events(self) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
        """Every exit so far, in order: bodies (E,), times (E,) s and positions (E, 3) m where the
        kernel froze them (past the exit face). Without recirculation each body leaves at most once."""
        self._log_exits()
        log = self._exit_log
        return (np.array([e[0] for e in log], dtype=np.int64), np.array([e[1] for e in log], dtype=np.float64),
                np.array([e[2] for e in log], dtype=np.float64).reshape(-1, 3))

    @property
    def entry_time(self) -> FloatArray:
        """Time (s) each body entered: 0 for those there at the start, NaN for a fed grain still waiting."""
        return self._view(self._entry_time)

    def fed_mass(self) -> float:
        """Mass (kg) of the fed grains that have entered so far."""
        return float(self._mass[self._fed & np.isfinite(self._entry_time)].sum())

    # ------------------------------------------------------------------ state (read-only views)
    @staticmethod
    def _view(a: np.ndarray) -> np.ndarray:
        v = a.view()
        v.flags.writeable = False
        return v

    @property
    def n_bodies(self) -> int:
        return len(self._mass)

    @property
    def position(self) -> FloatArray:
        """Centres of mass (N, 3), m (wrapped into the box on periodic axes)."""
        return self._view(self._position)

    @property
    def unwrapped_position(self) -> FloatArray:
        """Centres of mass (N, 3), m, unwrapped along periodic axes."""
        return self._position + self._image * self.box_length

    @property
    def quaternion(self) -> FloatArray:
        return self._view(self._quaternion)

    @property
    def velocity(self) -> FloatArray:
        return self._view(self._velocity)

    @property
    def omega(self) -> FloatArray:
        """World-frame angular velocity (N, 3), rad/s."""
        return self._view(self._omega)

    @property
    def omega_body(self) -> FloatArray:
        """Body-frame angular velocity omega* (N, 3), rad/s."""
        return self._view(self._omega_body)

    @property
    def mass(self) -> FloatArray:
        return self._view(self._mass)

    @property
    def inertia_principal(self) -> FloatArray:
        return self._view(self._inertia)

    @property
    def sphere_position(self) -> FloatArray:
        """Centres of the moving spheres (S, 3), m."""
        return self._view(self._all_position[:self.n_spheres])

    @property
    def sphere_radius(self) -> FloatArray:
        return self._view(self._all_radius[:self.n_spheres])

    @property
    def sphere_body(self) -> npt.NDArray[np.int64]:
        return self._view(self._all_body[:self.n_spheres])

    @property
    def fixed_position(self) -> FloatArray:
        return self._view(self._all_position[self.n_spheres:])

    @property
    def fixed_radius(self) -> FloatArray:
        return self._view(self._all_radius[self.n_spheres:])

    @property
    def contact_force(self) -> FloatArray:
        """Sum of the contact forces on each body (N, 3), N."""
        return self._view(self._body_force)

    @property
    def contact_torque(self) -> FloatArray:
        """Contact torque about each centre of mass (N, 3), N m."""
        return self._view(self._body_torque)

    @property
    def active(self) -> npt.NDArray[np.bool_]:
        return self._view(self._active)

    @property
    def exit_time(self) -> FloatArray:
        """Time (s) a body first left through an outflow / open face, NaN before (a recirculated body,
        ``grains.feed.recirculate``, leaves again: :meth:`exit_events`)."""
        if self.feed is None or not self.feed.recirculate:
            return self._view(self._exit_time)
        self._log_exits()
        return self._view(self._first_exit)

    def contacts(self) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
        """Current contacts: body_pair (C, 2) (-1: wall or fixed sphere), force on the first (C, 3), N,
        and the contact point (C, 3), m."""
        row_start, neighbour, _, pair_force, pair_arm, in_contact, _, _ = self._lists
        rows = np.repeat(np.arange(self.n_spheres), np.diff(row_start))
        k = np.nonzero(in_contact)[0]
        i, j = rows[k], neighbour[k]
        d = self._all_position[j] - self._all_position[i]
        d -= self.box_length * np.round(d / self.box_length) * self.periodic
        n = d / np.linalg.norm(d, axis=1, keepdims=True) if len(k) else np.zeros((0, 3))
        point = self._all_position[i] + pair_arm[k, 3:4] * n
        pair = np.stack([self._all_body[i], self._all_body[j]], axis=1)
        force = pair_force[k]
        ws, ww = np.nonzero(np.any(self._wall_force != 0.0, axis=2))
        if len(ws):
            c = self._all_position[ws]
            dist = ((c - self.walls.point[ww]) * self.walls.normal[ww]).sum(axis=1)
            wpoint = c - (0.5 * (self._all_radius[ws] + dist))[:, None] * self.walls.normal[ww]
            wpair = np.stack([self._all_body[ws], np.full(len(ws), -1)], axis=1)
            pair = np.concatenate([pair, wpair])
            force = np.concatenate([force, self._wall_force[ws, ww]])
            point = np.concatenate([point, wpoint])
        return pair.astype(np.int64), force, point

    # ------------------------------------------------------------------ diagnostics
    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy (J) of the active bodies."""
        a = self._active
        return float(0.5 * np.sum(self._mass[a] * np.sum(self._velocity[a] ** 2, axis=1))
                     + 0.5 * np.sum(self._inertia[a] * self._omega_body[a] ** 2))

    def potential_energy(self) -> float:
        """Gravitational potential energy -m g . x (J) of the active bodies."""
        a = self._active
        return float(-np.sum(self._mass[a] * (self.unwrapped_position[a] @ self.gravity)))

    def linear_momentum(self) -> FloatArray:
        return (self._mass[:, None] * self._velocity).sum(axis=0)

    def angular_momentum(self) -> FloatArray:
        """Total angular momentum about the origin (kg m^2/s): orbital plus spin ``q I* omega* q^*``."""
        spin = _rotate(self._quaternion, self._inertia * self._omega_body)
        orbital = np.cross(self.unwrapped_position, self._mass[:, None] * self._velocity)
        return (orbital + spin).sum(axis=0)

    # ------------------------------------------------------------------ checkpoints
    _STATE = ("_position", "_quaternion", "_velocity", "_omega_body", "_omega", "_active", "_exit_time", "_entry_time",
              "_first_exit", "_logged",
              "_body_force", "_body_torque", "_wall_shear", "_wall_force", "_wall_touch", "_reference", "_image",
              "_external_force", "_external_torque", "_all_position")

    def get_state(self) -> dict[str, Any]:
        """A deep copy of everything a step depends on (for checkpoints and coupled sub-iterations)."""
        state = {name: getattr(self, name).copy() for name in self._STATE}
        state["lists"] = [a.copy() for a in self._lists]
        state["time"] = self.time
        state["steps"] = self.steps
        state["exit_log"] = list(self._exit_log)
        state["reentries"] = self.reentries
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state from :meth:`get_state`."""
        for name in self._STATE:
            getattr(self, name)[...] = state[name]
        self._lists = [a.copy() for a in state["lists"]]
        self.time = float(state["time"])
        self.steps = int(state["steps"])
        self._exit_log = list(state["exit_log"])
        self.reentries = int(state["reentries"])
