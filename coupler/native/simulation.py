"""The native resolved coupling: grains (DEM clumps) in the one-fluid flow, and its run loop.

One coupled step of length ``dt`` (the order is part of the method; METHOD.md, "Solid in the fluid"):

1. Known at the start: the poses and velocities ``v^n, omega^n`` of the bodies, their solid
   fraction ``alpha^n`` with owners, and the fluid velocity ``u^n``.
2. Fluid: transport of the water fraction and explicit prediction ``u^p`` (Eq. (A.3.60)) with
   the pressure gradient of ``P^n`` (incremental form, Eq. (A.4.2)).
3. Reset: rigid velocity ``u_s = v^n + omega^n x (x - x_G)`` (Eq. (A.3.61)) at every velocity
   location the body covers. There the velocity becomes ``u_s`` (the *limit* reset) for grains
   resolved by at least :data:`LIMIT_MIN_CELLS_PER_D` cells per volume-equivalent diameter, and
   the mass-weighted mean ``u = (rho_s alpha u_s + rho_f (1 - alpha) u^p) / rho`` (Eq. (A.3.70)
   as written, the *blend*; ``rho_f`` the local water/air density) for coarser grains and the
   fixed bed, which is reset to rest (see *Reset of partly covered cells* below).
4. Fluid force and torque on each body over ``alpha^n`` (Eqs. (A.3.43), (A.3.56)), by default
   through the momentum the reset took from the fluid (:class:`CoupledModel`, Notes).
   Then the pressure projection (Eq. (A.4.1)) gives ``u^{n+1}`` and ``P^{n+1}``. The thesis
   resets after the projection; resetting the prediction instead keeps ``div u^{n+1} = 0``,
   which the water-fraction transport needs to conserve water (a reset after the projection
   lost 1.4 % of the water in 40 steps of grains falling into a closed box). The pressure
   equation sees the fluid mixture density (water/air) only; see *Density in the pressure
   equation* below.
5. Bodies: ``k`` DEM steps with the fluid force and torque held, gravity and contacts evaluated
   every step (Eqs. (A.3.45), (A.3.55)); the loop makes the fluid step ``dt`` a whole number ``k``
   of DEM steps (coupler.simulation, *Time-step policy*; ``time.dem_substeps`` fixes ``k``).

The step itself is engine-agnostic (:class:`coupler.coupling.step.CoupledStep`); this module keeps
the native physics notes, the contact-free bodies and :class:`CoupledModel`, the step on the native
participants.
6. Solid fraction ``alpha^{n+1}`` at the new poses (used by the next step's reset and force).

The reset of a step uses the body velocity that the previous step's DEM produced, i.e. the
``u_s^{n+1}`` of Eq. (A.3.70) of the step before; the force integral then sees the reset of the
same step rather than one step late.

Reset of partly covered cells
-----------------------------
Eq. (A.3.70) moves a location covered to ``alpha`` a fraction ``~alpha`` of the way to the rigid
velocity in each step; the next prediction lets the fluid there slip again. The interface then
acts as a porous layer whose permeability depends on the time step. A sphere settling at Re 12
in a closed box (ten Cate et al. 2002, case E3; mean speed from 5 d to 3 d above the floor) at
D/dx = 6 fell at 0.0926, 0.0896 and 0.0875 m/s with viscous CFL 0.5, 0.25 and 0.125, and at
0.0881 m/s at D/dx = 8, where Schiller-Naumann with the box's wall factor gives 0.0775 m/s
(+14 %). Applied again and again (``dt -> 0``), the blend drives every covered location to
``u_s``; ``reset="limit"`` takes that limit in one step: ``u = u_s`` wherever ``alpha > 0``. The
outermost forced locations (those whose control volume the surface cuts) then lie on average on
the sphere's surface, and the step hardly matters: 0.0842 / 0.0833 m/s at CFL 0.5 / 0.25 and
D/dx = 6, 0.0792 m/s (+2.2 %) at D/dx = 8 (tests/validation/test_coupled_settling_re.py).
Buoyancy, the grain's volume and the solid fraction written out keep ``alpha``. In Stokes flow
(periodic array, benchmarks/run_time_vs_error.py) the limit reset gives -5.2, -5.4, -4.8, -5.2
and -4.1 % at D/dx = 6, 8, 12, 16, 24, the blend +10.8, +5.1 and +3.1 % at 6, 8, 12.

The limit reset moves all the fluid of the partly covered locations with the grain; for a grain
a few cells across that is several times the grain's own volume, and the explicit coupling
diverged at once (the coarse flume, 0.03 m cells for 40-120 mm grains, blew up in 3 steps).
``reset="auto"`` (default) therefore uses the limit only for grains of at least
:data:`LIMIT_MIN_CELLS_PER_D` cells per diameter (the stability map of the benchmark, grains of
5 cells per D, stays bounded for every density ratio the coupling accepts) and the blend below.
Forcing only the locations with ``alpha >= 1/2`` (a staircase of the grain's volume) was tried
and is worse than the blend (+16 % in Stokes flow at D/dx = 12); so is the limit for
``alpha >= 1/2`` with the blend outside (+2.9 % in Stokes, as the blend, but E3 at D/dx = 6
+18 %).

Density in the pressure equation
--------------------------------
The thesis puts the solid into the mixture density of the Poisson equation (A.3.6). Then the
projection accelerates the solid region as if it were free, and the pressure integral of a grain
that rests or is held carries the reaction of that fictitious acceleration (for a sphere of
gravel held in still water, about 26 % more than its buoyancy). Here the pressure equation sees
the fluid only; the solid acts through the reset (step 5), as in direct-forcing immersed-boundary
methods (Uhlmann 2005, J. Comput. Phys. 209, 448). A held grain then receives exactly
``rho_f g V`` (to the error of ``alpha``), and a moving one the pressure and viscous stress of
the flow around it.

Stability of the explicit coupling
----------------------------------
The fluid inside and around a grain responds to the grain's acceleration one step late (added
mass). The lagged reaction is about ``(1 + C_m) rho_f V a`` with ``C_m = 1/2`` for a sphere, so the
explicit iteration of ``rho_s V a^{n+1} = ... - (1 + C_m) rho_f V a^n`` diverges for
``rho_s / rho_f < 1 + C_m``. :data:`MIN_DENSITY_RATIO` is that bound; lighter grains are refused
with the ratio found (benchmarks/run_time_vs_error.py maps it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.coupling.step import (
    FORCE_MODELS,
    LIMIT_MIN_CELLS_PER_D,
    MIN_DENSITY_RATIO,
    RESETS,
    CoupledStep,
    check_density_ratio,
)
from coupler.errors import CaseError, CouplerError
from coupler.simulation import FAST_GRAIN_SPEED

__all__ = [
    "FAST_GRAIN_SPEED",
    "FORCE_MODELS",
    "LIMIT_MIN_CELLS_PER_D",
    "MIN_DENSITY_RATIO",
    "RESETS",
    "CoupledModel",
    "RigidBodies",
    "check_density_ratio",
    "run_coupled",
]

FloatArray = npt.NDArray[np.float64]


# --------------------------------------------------------------------------- bodies without contacts


def _rotation(q: FloatArray) -> FloatArray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


@dataclass
class RigidBodies:
    """Clumps without contacts, with optional constraints: the participant of one-grain scenes.

    A single grain away from walls needs no contact search; tests also hold grains fixed
    (``motion = "fixed"``) or pin their centre and let them spin (``"spin"``).

    Parameters
    ----------
    position, quaternion, velocity, omega : ndarray
        Initial poses and velocities, (N, 3), (N, 4) scalar first, (N, 3), (N, 3) world frame.
    mass : (N,) ndarray
        kg.
    inertia_principal : (N, 3) ndarray
        Principal moments (kg m2), body frame.
    sphere_offset : (S, 3) ndarray
        Sphere centres in the body frame (m).
    sphere_radius : (S,) ndarray
        m.
    sphere_body : (S,) ndarray
        Body of each sphere.
    gravity : (3,) ndarray
        m/s2.
    motion : str
        ``"free"``, ``"fixed"`` or ``"spin"`` for every body.

    Notes
    -----
    Translation by semi-implicit Euler, ``v += dt (g + F/M)``, ``x += dt v`` (A.3.45); rotation by
    Euler's equations in the world frame ``I domega/dt = N - omega x I omega`` (A.3.148) and the
    quaternion update ``q <- (cos(theta/2), sin(theta/2) p) q`` (A.3.189-A.3.192).
    """

    position: FloatArray
    quaternion: FloatArray
    velocity: FloatArray
    omega: FloatArray
    mass: FloatArray
    inertia_principal: FloatArray
    sphere_offset: FloatArray
    sphere_radius: FloatArray
    sphere_body: npt.NDArray[np.int64]
    gravity: FloatArray
    motion: str = "free"
    external_force: FloatArray = field(init=False)
    external_torque: FloatArray = field(init=False)

    MOTIONS = ("free", "fixed", "spin")

    def __post_init__(self) -> None:
        if self.motion not in self.MOTIONS:
            raise CouplerError(f"RigidBodies: motion {self.motion!r} unknown, valid: {', '.join(self.MOTIONS)}")
        n = len(self.mass)
        self.external_force = np.zeros((n, 3))
        self.external_torque = np.zeros((n, 3))
        if self.motion == "fixed":
            self.velocity[:] = 0.0
            self.omega[:] = 0.0
        elif self.motion == "spin":
            self.velocity[:] = 0.0

    @classmethod
    def from_case(cls, case: Any, motion: str = "free") -> RigidBodies:
        """Bodies of ``coupler.placement.initial_bodies(case)``."""
        from coupler.placement import initial_bodies

        init = initial_bodies(case)
        offsets, radii, owner = [], [], []
        moments = []
        for b, k in enumerate(init.class_index):
            spheres = init.templates[k].spheres_body
            offsets.append(spheres.centres)
            radii.append(spheres.radii)
            owner.append(np.full(len(spheres.radii), b, dtype=np.int64))
            moments.append(init.templates[k].principal_moments)
        return cls(
            position=init.position.copy(),
            quaternion=init.quaternion.copy(),
            velocity=init.velocity.copy(),
            omega=init.omega.copy(),
            mass=init.mass.copy(),
            inertia_principal=np.array(moments, dtype=np.float64).reshape(-1, 3),
            sphere_offset=np.concatenate(offsets) if offsets else np.zeros((0, 3)),
            sphere_radius=np.concatenate(radii) if radii else np.zeros(0),
            sphere_body=np.concatenate(owner) if owner else np.zeros(0, np.int64),
            gravity=np.asarray(case.domain.gravity, dtype=np.float64),
            motion=motion,
        )

    @property
    def sphere_position(self) -> FloatArray:
        """World positions of the spheres, rebuilt from the poses (A.3.193-A.3.194) (m)."""
        out = np.empty_like(self.sphere_offset)
        for b in range(len(self.mass)):
            sel = self.sphere_body == b
            out[sel] = self.position[b] + self.sphere_offset[sel] @ _rotation(self.quaternion[b]).T
        return out

    @property
    def contact_force(self) -> FloatArray:
        """No contacts: zeros (N)."""
        return np.zeros_like(self.position)

    def contacts(self) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
        """No contacts."""
        return np.zeros((0, 2), np.int64), np.zeros((0, 3)), np.zeros((0, 3))

    def set_external(self, force: FloatArray, torque: FloatArray) -> None:
        """Hold the fluid force (N) and torque (N m) for the next sub-steps."""
        self.external_force[:] = force
        self.external_torque[:] = torque

    def stable_dt(self) -> float:
        """No contact: no DEM limit (s)."""
        return math.inf

    def step(self, dt: float, n_steps: int = 1) -> None:
        """Advance ``n_steps`` steps of ``dt`` (s)."""
        for _ in range(n_steps):
            self._step(dt)

    def _step(self, dt: float) -> None:
        if self.motion == "fixed":
            return
        for b in range(len(self.mass)):
            if self.motion == "free":
                self.velocity[b] += dt * (self.gravity + self.external_force[b] / self.mass[b])
                self.position[b] += dt * self.velocity[b]
            rot = _rotation(self.quaternion[b])
            inertia = rot @ np.diag(self.inertia_principal[b]) @ rot.T
            w = self.omega[b]
            self.omega[b] = w + dt * np.linalg.solve(inertia, self.external_torque[b] - np.cross(w, inertia @ w))
            w = self.omega[b]
            speed = float(np.linalg.norm(w))
            if speed > 0.0:
                half = 0.5 * speed * dt
                dq = np.concatenate([[math.cos(half)], math.sin(half) * w / speed])
                q = _quat_mul(dq, self.quaternion[b])
                self.quaternion[b] = q / np.linalg.norm(q)


# --------------------------------------------------------------------------- the coupled step


class CoupledModel(CoupledStep):
    """The native coupled step: :class:`coupler.coupling.step.CoupledStep` on native participants.

    Parameters
    ----------
    case : coupler.case.Case
        The scene (a fluid and grains).
    fluid : coupler.native.fluid.FluidModel
        The fluid model to drive (wrapped in :class:`coupler.native.participants.NativeFluid`).
    bodies : DemModel or RigidBodies
        The bodies (wrapped in :class:`coupler.native.participants.NativeDem`).
    body_density : (N,) ndarray, optional
        kg/m3 per body; default from the case's classes.
    force_model : {"exchange", "stress"}
    reset : {"auto", "limit", "blend"}
        See the module docstring, *Reset of partly covered cells*, and
        :class:`coupler.coupling.step.CoupledStep`.

    Attributes
    ----------
    fluid, bodies : the wrapped models; ``solid`` the :class:`coupler.coupling.solid_map.SolidMap`
    (``alpha`` and ``owner`` per location set, ``body_volume()``); ``grid`` the fluid grid.
    """

    def __init__(
        self,
        case: Any,
        fluid: Any,
        bodies: Any,
        body_density: FloatArray | None = None,
        force_model: str = "exchange",
        reset: str = "auto",
    ) -> None:
        from coupler.native.participants import NativeDem, NativeFluid

        fluid_part = NativeFluid(fluid, coupled=True, keep_stress=force_model == "stress")
        fluid_part.initialize(case)
        dem_part = NativeDem(bodies)
        dem_part.initialize(case)
        self.fluid = fluid
        self.bodies = bodies
        self.grid = fluid.grid
        super().__init__(case, fluid_part, dem_part, force_model=force_model, reset=reset,
                         body_density=body_density)

    @property
    def solid(self) -> Any:
        """The solid map of the current poses (``alpha``, ``owner``, ``body_volume()``)."""
        return self.map

    @property
    def last_substeps(self) -> int:
        return int(self.dem_participant.last_substeps)

    def substeps(self, dt: float) -> int:
        """DEM sub-steps a fluid step ``dt`` (s) takes: ``time.dem_substeps`` or ``ceil(dt / h)``."""
        fixed = self.case.time.dem_substeps
        if fixed is not None:
            return int(fixed)
        h = self.dem_participant.substep_dt()
        return 1 if not math.isfinite(h) else max(1, int(math.ceil(dt / h * (1 - 1e-9))))


# --------------------------------------------------------------------------- the run


def run_coupled(case: Any, out_dir: str | Path, *, fluid: Any = None, bodies: Any = None,
                progress: bool | None = None, callback: Any = None) -> dict[str, Any]:
    """Run a native coupled scene through the one loop (:class:`coupler.simulation.Simulation`).

    ``fluid`` / ``bodies``: models to drive instead of ``FluidModel.from_case`` and
    ``DemModel.from_case``; ``callback`` is called with the simulation after every step.
    """
    from coupler.native.participants import NativeDem, NativeFluid
    from coupler.simulation import Simulation

    if case.fluid is None or case.grains is None:
        raise CaseError(f"{case.source_path}: run_coupled needs both [fluid] and [grains]")
    fluid_part = NativeFluid(fluid, coupled=True, keep_stress=case.coupling.force_model == "stress")
    dem_part = NativeDem(bodies)
    callbacks = [callback] if callback is not None else []
    return Simulation(case, out_dir, fluid=fluid_part, dem=dem_part, progress=progress, callbacks=callbacks).run()
