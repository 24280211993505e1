"""The native engines as participants: the one-fluid LES and the DEM of clumps.

:class:`NativeFluid` wraps :class:`coupler.native.fluid.FluidModel`; it applies the solid written
to it between its prediction and its projection (the reset of Eq. (A.3.70), or its limit), as
OpenFOAM's ``couplerSolidReset`` fvOption does inside the solver, and returns the momentum the
reset took out (``reset_force``). :class:`NativeDem` wraps :class:`coupler.native.dem.model.
DemModel` (or :class:`coupler.native.simulation.RigidBodies` for grains without contacts).
Quantities and units: :mod:`coupler.coupling.participant`.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.coupling.participant import FLUID_WRITE, DemParticipant, FluidParticipant, Lattice
from coupler.coupling.solid_map import native_lattices
from coupler.errors import CouplerError
from coupler.native.grid import Grid
from coupler.native.solid import face_average, fluid_force_density
from coupler.native.solid_kernels import covered_field_reset
from coupler.native.threads import SERIAL_CELLS, SERIAL_DEM_SPHERES, limited_threads

__all__ = ["NativeDem", "NativeFluid"]

FloatArray = npt.NDArray[np.float64]
FACES = (("u_fcc", "fcc"), ("v_cfc", "cfc"), ("w_ccf", "ccf"))


def _boundary_planes(ndim: int, axis: int, last: int) -> tuple[tuple[slice | int, ...], ...]:
    """The first and last planes along ``axis`` (the faces the boundary conditions set)."""
    out = []
    for k in (0, last):
        face: list[slice | int] = [slice(None)] * ndim
        face[axis] = k
        out.append(tuple(face))
    return tuple(out)


class NativeFluid(FluidParticipant):
    """The native one-fluid LES as a participant.

    Parameters
    ----------
    model : FluidModel, optional
        A model to drive; default ``FluidModel.from_case(case)`` at :meth:`initialize`.
    coupled : bool
        True in a coupled run: the solid (grains and the fixed bed) comes through :meth:`write`.
        False (fluid only): a fixed bed is the model's own solid at rest (``FluidModel.set_solid``).
    keep_stress : bool
        Keep the velocity at the start of each step, for ``read("force_density")`` (the stress
        form of the force, Eq. (A.3.43), which uses ``S(u^n)`` and ``P^{n+1}``).
    """

    engine = "native"

    def __init__(self, model: Any = None, *, coupled: bool = True, keep_stress: bool = False) -> None:
        self.model = model
        self.coupled = coupled
        self.keep_stress = keep_stress
        self.time = 0.0
        self._solid: dict[str, dict[str, FloatArray]] = {}
        self._reset_force: dict[str, FloatArray] = {}
        self._density: dict[str, FloatArray] = {}
        self._u_start: tuple[FloatArray, ...] | None = None
        self._drive = np.zeros(3)
        self._started = False

    def initialize(self, case: Any) -> None:
        from coupler.native.fluid import FluidModel

        if self.model is None:
            self.model = FluidModel.from_case(case)
        model = self.model
        self.grid: Grid = model.grid
        self._drive = np.asarray(case.fluid.driving_acceleration, dtype=np.float64)
        if not self.coupled:
            from coupler.native.fluid_run import BED_DENSITY, bed_solid_fraction

            solid = bed_solid_fraction(case, self.grid)
            if solid is not None:
                model.set_solid(solid, BED_DENSITY, at_rest=True)
                model.reset_solid_at_rest()
        self.time = float(model.time)
        self._volume0 = model.water_volume()
        self._alpha_range = (float(model.alpha_ccc.min()), float(model.alpha_ccc.max()))
        self._iterations: list[int] = []
        self._residual = self._inner_residual = 0.0
        self._solvers: set[str] = set()
        self._lattices = native_lattices(self.grid.lower, self.grid.shape, self.grid.spacing, self.grid.periodic)
        self._density = self._fluid_density()

    # ------------------------------------------------------------------ geometry
    def lattices(self) -> dict[str, Lattice]:
        return dict(self._lattices)

    def cell_lattice(self) -> Lattice:
        return self._lattices["ccc"]

    @property
    def _threads(self) -> int | None:
        return 1 if self.grid.n_cells < SERIAL_CELLS else None

    # ------------------------------------------------------------------ exchange
    def write(self, name: str, values: Any) -> None:
        """Hold a solid quantity for the next step's reset.

        The first complete solid (all of :data:`FLUID_WRITE`) written before the first step is
        also applied to the initial velocity, so the run starts with the grains' own velocity
        inside them (the reset of Eq. (A.3.70) at ``t = 0``).
        """
        self.check_name(name, writing=True)
        self._solid[name] = {loc: np.asarray(v, dtype=np.float64) for loc, v in values.items()}
        if not self._started and all(key in self._solid for key in FLUID_WRITE):
            self._started = True
            self._reset(1.0)
            self._reset_force = {}

    def _fluid_density(self) -> dict[str, FloatArray]:
        rho = np.asarray(self.model.rho_fluid_ccc)
        out = {loc: face_average(self.grid, rho, axis) for axis, (_, loc) in enumerate(FACES)}
        out["ccc"] = rho
        return out

    def _reset(self, dt: float) -> None:
        """Eq. (A.3.70) (or its limit) on the predicted face velocities; the momentum it took.

        Only the covered locations (``alpha > 0``: where grains or the bed are, about a sixth of
        the flume's) are visited (:func:`coupler.native.solid_kernels.covered_field_reset`), and
        the momentum is formed there and on the boundary planes, the only other locations whose
        velocity can change (the boundary conditions applied after the reset follow the
        interior). Elsewhere ``u`` is untouched and the momentum zero, so every array equals
        that of the dense masks ``covered & limit`` / ``covered & ~limit`` bit for bit
        (``tests/unit/test_native_participants.py``).
        """
        model, grid = self.model, self.grid
        alpha, us = self._solid.get("solid_fraction", {}), self._solid.get("solid_velocity", {})
        rho_s, limit = self._solid.get("solid_density", {}), self._solid.get("solid_limit", {})
        self._density = self._fluid_density()
        covered: dict[str, tuple[npt.NDArray[np.int64], FloatArray]] = {}
        planes: dict[str, list[tuple[tuple[slice | int, ...], FloatArray]]] = {}
        for axis, (name, loc) in enumerate(FACES):
            u = getattr(model, name)
            if not u.flags.c_contiguous:
                u = np.ascontiguousarray(u)
                setattr(model, name, u)
            planes[loc] = [(face, u[face].copy()) for face in _boundary_planes(u.ndim, axis, u.shape[axis] - 1)]
            a = alpha.get(loc)
            if a is None:
                continue
            flat = (a.reshape(-1), us[loc].reshape(-1), rho_s[loc].reshape(-1),
                    self._density[loc].reshape(-1), limit[loc].reshape(-1))
            flat = tuple(np.ascontiguousarray(f, dtype=np.float64) for f in flat)
            index = np.flatnonzero(flat[0] > 0.0)
            if not index.size:
                continue
            before = np.empty(index.size)
            covered_field_reset(u.reshape(-1), index, *flat[:2], flat[2], flat[3], flat[4], before)
            covered[loc] = (index, before)
        model.boundaries.apply_to_velocity(grid, model.u_fcc, model.v_cfc, model.w_ccf, model.time)
        volume = grid.cell_volume
        self._reset_force = {}
        for name, loc in FACES:
            u, rho = getattr(model, name), self._density[loc]
            force = np.zeros(u.shape)
            if loc in covered:
                index, before = covered[loc]
                force.reshape(-1)[index] = rho.reshape(-1)[index] * (before - u.reshape(-1)[index]) / dt * volume
            for face, before in planes[loc]:
                force[face] = rho[face] * (before - u[face]) / dt * volume
            self._reset_force[loc] = force

    def advance(self, dt: float) -> float:
        model = self.model
        with limited_threads(self._threads):
            if self.keep_stress:
                self._u_start = (model.u_fcc.copy(), model.v_cfc.copy(), model.w_ccf.copy())
            if not self.coupled:
                model.step(dt)
            else:
                self._started = True
                model.predict(dt)
                # the reset acts on the prediction, so that the projection leaves div u = 0 for the
                # water-fraction transport (a reset after it made the VOF lose water)
                self._reset(dt)
                model.project(dt)
        self._record()
        self.time = float(model.time)
        return self.time

    def read(self, name: str) -> Any:
        self.check_name(name)
        model = self.model
        if name == "reset_force":
            return {loc: v.copy() for loc, v in self._reset_force.items()}
        if name == "fluid_density":
            return {loc: v.copy() for loc, v in self._density.items()}
        if name == "force_density":
            return self._force_density()
        if name == "cell_velocity":
            return model.cell_velocity()
        if name == "pressure":
            return np.array(model.p_ccc, copy=True)
        if name == "alpha_water":
            return np.array(model.alpha_ccc, copy=True)
        if name == "nu_t":
            return np.array(model.nu_t_ccc, copy=True)
        raise CouplerError(f"native fluid: '{name}' is not available")  # pragma: no cover - check_name

    def _force_density(self) -> dict[str, FloatArray]:
        """``-grad P^{n+1} + div(2 mu S(u^n))`` at the faces, plus the driving body force (N/m3)."""
        if self._u_start is None:
            raise CouplerError("native fluid: force_density needs keep_stress=True (the velocity at the step start)")
        model = self.model
        rho = np.asarray(model.rho_fluid_ccc)
        fx, fy, fz = fluid_force_density(self.grid, np.asarray(model.p_ccc), *self._u_start,
                                         np.asarray(model.mu_eff_ccc))
        out = {"fcc": fx, "cfc": fy, "ccf": fz}
        if np.any(self._drive != 0.0):
            # a body force that drives the flow stands for a mean pressure gradient: grains feel it too
            for axis, loc in enumerate(("fcc", "cfc", "ccf")):
                out[loc] = out[loc] + face_average(self.grid, rho, axis) * self._drive[axis]
        return out

    def stable_dt(self) -> float:
        return float(self.model.stable_dt())

    def _record(self) -> None:
        model = self.model
        for report in model.pressure_reports:
            self._iterations.append(report.iterations)
            if report.stage == "inner":
                self._inner_residual = max(self._inner_residual, report.residual)
            else:
                self._residual = max(self._residual, report.residual)
            self._solvers.add(report.solver)
        self._alpha_range = (min(self._alpha_range[0], float(model.alpha_ccc.min())),
                             max(self._alpha_range[1], float(model.alpha_ccc.max())))

    def diagnostics(self) -> dict[str, Any]:
        model = self.model
        it = self._iterations
        return {
            "water_volume_change": (model.water_volume() - self._volume0) / self._volume0 if self._volume0 > 0 else 0.0,
            "alpha_min": self._alpha_range[0],
            "alpha_max": self._alpha_range[1],
            "pressure_solver": ",".join(sorted(self._solvers)),
            "pressure_iterations_mean": float(np.mean(it)) if it else 0.0,
            "pressure_iterations_max": int(max(it)) if it else 0,
            "pressure_residual_max": self._residual,
            "inner_pressure_residual_max": self._inner_residual,
            "max_speed": model.max_speed(),
        }

    def get_state(self) -> dict[str, Any]:
        return {"model": self.model.get_state(), "started": self._started}

    def set_state(self, state: dict[str, Any]) -> None:
        self.model.set_state(state["model"])
        self._started = bool(state["started"])
        self.time = float(self.model.time)


class NativeDem(DemParticipant):
    """The native DEM (or contact-free rigid bodies) as a participant.

    Parameters
    ----------
    model : DemModel or RigidBodies, optional
        Default ``DemModel.from_case(case)`` at :meth:`initialize`.
    dt : float, optional
        The DEM step (s); default ``time.dem_dt`` or ``time.dem_dt_fraction`` t_c, refused above
        t_c/20 (:func:`coupler.native.dem.run.dem_time_step`).
    """

    engine = "native"

    def __init__(self, model: Any = None, *, dt: float | None = None) -> None:
        self.model = model
        self._dt = dt
        self.time = 0.0
        self.n_bodies = 0

    def initialize(self, case: Any) -> None:
        from coupler.native.dem.model import DemModel
        from coupler.native.dem.run import dem_time_step

        if self.model is None:
            self.model = DemModel.from_case(case)
        model = self.model
        self._contacts = isinstance(model, DemModel)
        self.n_bodies = len(np.asarray(model.mass))
        self._substeps = case.time.dem_substeps
        if not self._contacts:
            self._dt = math.inf if self._dt is None else self._dt
        elif self._dt is None:
            self._dt = dem_time_step(case, model)
        else:
            model.check_dt(self._dt)
        self.time = float(getattr(model, "time", 0.0))
        self._radius = np.array(model.sphere_radius, dtype=np.float64)
        self._body = np.array(model.sphere_body, dtype=np.int64)
        self._force = np.zeros((self.n_bodies, 3))
        self._torque = np.zeros((self.n_bodies, 3))
        self._steps = 0
        self._wall = 0.0
        self.last_substeps = 0

    @property
    def _threads(self) -> int | None:
        return 1 if len(self._radius) < SERIAL_DEM_SPHERES else None

    def substep_dt(self) -> float:
        return float(self._dt)

    def stable_dt(self) -> float:
        return float(self.model.stable_dt())

    def set_substep_dt(self, dt: float) -> None:
        """Shorten the DEM step (s), e.g. to make the output interval a whole number of steps."""
        if self._contacts:
            self.model.check_dt(dt)
        self._dt = float(dt)

    def advance(self, dt: float) -> float:
        if self._substeps is not None:
            n = int(self._substeps)
        elif math.isfinite(self._dt):
            n = max(1, int(math.ceil(dt / self._dt * (1.0 - 1e-9))))
        else:
            n = 1
        started = time.perf_counter()
        with limited_threads(self._threads):
            self.model.step(dt / n, n)
        self._wall += time.perf_counter() - started
        self._steps += n
        self.time += dt
        self.last_substeps = n
        return self.time

    def read(self, name: str) -> Any:
        self.check_name(name)
        m = self.model
        if name == "position":
            return np.array(m.unwrapped_position if self._contacts else m.position, copy=True)
        if name == "inertia":
            return np.array(m.inertia_principal, copy=True)
        if name == "exit_time":
            if not self._contacts:
                return np.full(self.n_bodies, np.inf)
            et = np.array(m.exit_time, dtype=np.float64, copy=True)
            et[~np.isfinite(et)] = np.inf
            return et
        if name == "exit_events":
            if not self._contacts:
                return np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3))
            return m.exit_events()
        if name == "active":
            if not self._contacts:
                return np.ones(self.n_bodies, dtype=bool)
            return np.array(m.active, dtype=bool, copy=True)
        if name == "sphere_radius":
            return self._radius.copy()
        if name == "sphere_body":
            return self._body.copy()
        if name == "contacts":
            return m.contacts()
        return np.array(getattr(m, name), copy=True)

    def write(self, name: str, values: Any) -> None:
        self.check_name(name, writing=True)
        arr = np.asarray(values, dtype=np.float64).reshape(self.n_bodies, 3)
        if name == "fluid_force":
            self._force = arr.copy()
        else:
            self._torque = arr.copy()
        self.model.set_external(self._force, self._torque)

    def diagnostics(self) -> dict[str, Any]:
        m = self.model
        spheres = len(self._radius)
        out: dict[str, Any] = {
            "spheres": spheres,
            "dem_steps": self._steps,
            "dt_s": self._dt,
            "sphere_steps_per_s": spheres * self._steps / self._wall if self._wall > 0 else float("nan"),
        }
        if self._contacts:
            out.update(fixed_spheres=int(m.n_fixed), t_c_s=m.contact_duration(), kinetic_energy_J=m.kinetic_energy(),
                       potential_energy_J=m.potential_energy(), rebuilds=int(m.rebuilds))
            if m.feed is not None:
                out.update(fed_grains=int(np.sum(np.isfinite(m.entry_time)) - (m.n_bodies - m.feed.count)),
                           fed_mass_kg=m.fed_mass())
                if m.feed.recirculate:
                    out.update(recirculated=int(m.reentries), exits=len(m.exit_events()[0]),
                               waiting_to_reenter=m.waiting())
        return out

    def get_state(self) -> dict[str, Any]:
        m = self.model
        if self._contacts:
            return {"model": m.get_state(), "time": self.time, "dt": self._dt}
        return {"model": {k: np.array(getattr(m, k), copy=True)
                          for k in ("position", "quaternion", "velocity", "omega")}, "time": self.time}

    def set_state(self, state: dict[str, Any]) -> None:
        m = self.model
        if self._contacts:
            m.set_state(state["model"])
        else:
            for k, v in state["model"].items():
                getattr(m, k)[...] = v
        self.time = float(state["time"])

