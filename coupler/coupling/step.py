"""One explicit coupled step between any fluid participant and any DEM participant.

The order (the native scheme's; METHOD.md, "Solid in the fluid"), the same on every pairing:

1. the fluid advances step ``n`` with the solid last written (``alpha^n``, ``u_s^n``, Eq.
   (A.3.61)): prediction, the reset of Eq. (A.3.70) (or its limit), projection;
2. the fluid force and torque on each body are summed over the locations it owns (the union of
   its spheres; the owner of a location is the body with the largest share there, never a
   sphere), by default from the momentum the reset took out (``force_model = "exchange"``, see
   :class:`CoupledStep`), or from the stress integral of Eq. (A.3.43) (``"stress"``);
3. the DEM advances ``k`` DEM steps with them held (Eqs. (A.3.45), (A.3.55));
4. ``alpha^{n+1}`` and ``u_s^{n+1}`` at the new poses are mapped onto the fluid's locations
   (:class:`coupler.coupling.solid_map.SolidMap`) and written to the fluid for the next step.

The coupling meets the engines only through :mod:`coupler.coupling.participant`.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.coupling.participant import DemParticipant, FluidParticipant
from coupler.coupling.solid_map import SolidMap, bed_from_case
from coupler.errors import CaseError, CouplerError

__all__ = [
    "FORCE_MODELS",
    "PHASES",
    "LIMIT_MIN_CELLS_PER_D",
    "MIN_DENSITY_RATIO",
    "RESETS",
    "CoupledStep",
    "check_density_ratio",
    "quaternion_rotation",
]

FloatArray = npt.NDArray[np.float64]

FORCE_MODELS = ("exchange", "stress")
#: Phases of :meth:`CoupledStep.step` whose wall time is kept in ``timings``.
PHASES = ("fluid", "force", "dem", "bodies", "solid_map", "solid_write")
#: How the reset (A.3.70) treats partly covered locations; see coupler.native.simulation.
RESETS = ("auto", "limit", "blend")
#: Smallest volume-equivalent D/dx at which ``reset="auto"`` forces a grain with the limit reset.
LIMIT_MIN_CELLS_PER_D = 5.0
#: Smallest grain-to-water density ratio the explicit coupling accepts: 1 + C_m, C_m = 1/2.
MIN_DENSITY_RATIO = 1.5


def check_density_ratio(case: Any) -> float:
    """Refuse grains lighter than :data:`MIN_DENSITY_RATIO` times the water density.

    Returns
    -------
    float
        The smallest ``rho_s / rho_water`` of the case's grain classes.

    Raises
    ------
    CaseError
        When the smallest ratio is below the bound (the explicit coupling would be unstable:
        the lagged added-mass reaction ``(1 + C_m) rho_f V a^n`` exceeds the grain's inertia).
    """
    if case.grains is None:
        return math.inf
    rho_w = case.fluids.water.density
    ratios = []
    for k, spec in enumerate(case.grains.classes):
        rho_s = spec.density if spec.density is not None else case.grains.density
        ratios.append((rho_s / rho_w, k))
    ratio, k = min(ratios)
    if ratio < MIN_DENSITY_RATIO:
        key = f"grains.classes[{k}].density" if case.grains.classes[k].density is not None else "grains.density"
        raise CaseError(
            f"{case.source_path}: {key}: density ratio rho_s/rho_water = {ratio:.4g} is below "
            f"{MIN_DENSITY_RATIO} (explicit coupling with added mass is unstable for light grains)"
        )
    return ratio


def quaternion_rotation(q: FloatArray) -> FloatArray:
    """Rotation matrices of unit quaternions ``(w, x, y, z)``, ``(N, 3, 3)`` (body -> world)."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=1,
    )


def _case_body_density(case: Any, n: int) -> FloatArray:
    from coupler.placement import initial_bodies

    init = initial_bodies(case)
    dens = np.array([g.density for g in init.templates], dtype=np.float64)
    out = dens[init.class_index] if len(init.class_index) else np.zeros(0)
    if len(out) != n:
        raise CouplerError(f"coupled step: {n} bodies in the DEM participant, {len(out)} in the case")
    return out


class CoupledStep:
    """The explicit coupled step of a fluid and a DEM participant (order in the module docstring).

    Parameters
    ----------
    case : coupler.case.Case
        The scene (a fluid and grains).
    fluid : FluidParticipant
        Initialized; it applies the reset with the solid written to it.
    dem : DemParticipant
        Initialized.
    force_model : {"exchange", "stress"}
    reset : {"auto", "limit", "blend"}
        ``"limit"``: ``u = u_s`` at every covered location; ``"blend"``: Eq. (A.3.70) as written;
        ``"auto"``: the limit for grains of at least :data:`LIMIT_MIN_CELLS_PER_D` cells per
        volume-equivalent diameter, the blend for coarser grains and the fixed bed.
    body_density : (N,) ndarray, optional
        kg/m3 per body; default from the case's classes.

    Notes
    -----
    ``"exchange"`` evaluates Eq. (A.3.43) through the momentum the reset took out of the fluid,
    the solid-stress term of Eq. (A.3.64) (Uhlmann 2005, J. Comput. Phys. 209, 448, Eq. (32)):

        F = sum_loc rho_f (u^p - u^r) V / dt  -  g sum alpha rho_f V  +  m_v (v^n - v^{n-1}) / dt

    (``u^r`` the reset velocity; the second term is the buoyancy of the displaced fluid; the third
    returns the momentum spent on accelerating the fluid the reset moves with the grain, ``m_v``:
    with the limit reset the fluid of every covered location per velocity component, with the
    blend the fluid filling the grain ``sum alpha rho_f V``; the torque alike, with the world
    inertia scaled by ``m_v / m``). ``"stress"`` is ``F = sum alpha f V`` with the fluid's
    ``force_density`` ``f = -grad p + div(2 mu S)`` (plus any driving body force).
    """

    def __init__(
        self,
        case: Any,
        fluid: FluidParticipant,
        dem: DemParticipant,
        force_model: str = "exchange",
        reset: str = "auto",
        body_density: npt.ArrayLike | None = None,
    ) -> None:
        if force_model not in FORCE_MODELS:
            raise CouplerError(f"coupled step: force_model {force_model!r} unknown, valid: {', '.join(FORCE_MODELS)}")
        if reset not in RESETS:
            raise CouplerError(f"coupled step: reset {reset!r} unknown, valid: {', '.join(RESETS)}")
        self.case = case
        self.fluid_participant = fluid
        self.dem_participant = dem
        self.force_model = force_model
        self.reset = reset
        self.gravity = np.asarray(case.domain.gravity, dtype=np.float64)
        n = int(dem.n_bodies)
        self.n_bodies = n
        self.body_density = (_case_body_density(case, n) if body_density is None
                             else np.asarray(body_density, dtype=np.float64))
        self.mass = np.asarray(dem.read("mass"), dtype=np.float64)
        self.inertia_principal = np.asarray(dem.read("inertia"), dtype=np.float64)
        lattices = fluid.lattices()
        self.min_spacing = min(float(min(lat.spacing)) for lat in lattices.values())
        self.map = SolidMap(lattices, dem.read("sphere_radius"), dem.read("sphere_body"), self.body_density,
                            bed=bed_from_case(case), limit_owner=self._limit_owners())
        self.time = 0.0
        self.steps = 0
        self.fluid_force = np.zeros((n, 3))
        self.fluid_torque = np.zeros((n, 3))
        self.timings = dict.fromkeys(PHASES, 0.0)
        self._read_bodies()
        self._previous = (self.velocity.copy(), self.omega.copy())
        self.map.update(self.sphere_position, self.active)
        self._write_solid()

    # ------------------------------------------------------------------ helpers
    def _limit_owners(self) -> npt.NDArray[np.bool_]:
        n = self.n_bodies
        out = np.zeros(n + 1, dtype=bool)
        if self.reset == "limit":
            out[:n] = True
        elif self.reset == "auto" and n:
            d_eq = np.cbrt(6.0 * (self.mass / self.body_density) / math.pi)
            out[:n] = d_eq / self.min_spacing >= LIMIT_MIN_CELLS_PER_D * (1.0 - 1e-9)
        return out

    def _read_bodies(self) -> None:
        dem = self.dem_participant
        self.position = np.asarray(dem.read("position"), dtype=np.float64)
        self.velocity = np.asarray(dem.read("velocity"), dtype=np.float64)
        self.omega = np.asarray(dem.read("omega"), dtype=np.float64)
        self.quaternion = np.asarray(dem.read("quaternion"), dtype=np.float64)
        self.sphere_position = np.asarray(dem.read("sphere_position"), dtype=np.float64)
        self.active = np.asarray(dem.read("active"), dtype=bool)

    def _write_solid(self) -> None:
        for name, values in self.map.fluid_fields(self.position, self.velocity, self.omega).items():
            self.fluid_participant.write(name, values)

    def _exchange_force(self, dt: float) -> tuple[FloatArray, FloatArray]:
        fluid, smap = self.fluid_participant, self.map
        rho = fluid.read("fluid_density")
        force, torque = smap.reduce(fluid.read("reset_force"), self.position, weight="covered", per_volume=False)
        # the weight of the displaced fluid, per velocity component where the fluid carries one
        staggered = [name for name, lat in smap.lattices.items() if lat.component is not None]
        if staggered:
            buoyancy = {name: -np.asarray(rho[name]) * self.gravity[smap.lattices[name].component]
                        for name in staggered}
        else:
            buoyancy = {smap.collocated: -np.asarray(rho[smap.collocated])[..., None] * self.gravity}
        f_b, t_b = smap.reduce(buoyancy, self.position, weight="alpha")
        force += f_b
        torque += t_b
        v_prev, w_prev = self._previous
        m_axis = smap.moved_fluid_mass(rho, limit_weights=self.reset != "blend")
        force += m_axis * (self.velocity - v_prev) / dt
        m_v = m_axis.mean(axis=1)
        ratio = m_v / self.mass
        rot = quaternion_rotation(self.quaternion)
        inertia = np.einsum("bij,bj,bkj->bik", rot, self.inertia_principal, rot)
        torque += ratio[:, None] * np.einsum("bij,bj->bi", inertia, self.omega - w_prev) / dt
        return force, torque

    def _stress_force(self) -> tuple[FloatArray, FloatArray]:
        return self.map.reduce(self.fluid_participant.read("force_density"), self.position, weight="alpha")

    # ------------------------------------------------------------------ the step
    def step(self, dt: float) -> None:
        """Advance fluid and bodies by ``dt`` (s), a whole number of the DEM's steps.

        The wall time of each phase accumulates in :attr:`timings` (s): ``fluid`` (the fluid
        participant's advance: for OpenFOAM its solve and the exchange round trip), ``force``
        (reading the fluid's arrays and the per-body sums), ``dem`` (writing the loads and the
        DEM's advance), ``bodies`` (reading the new poses), ``solid_map`` (the solid fraction and
        rigid velocity at the new poses) and ``solid_write`` (handing them to the fluid).
        """
        clock = time.perf_counter
        t0 = clock()
        self.fluid_participant.advance(dt)
        t1 = clock()
        self.timings["fluid"] += t1 - t0
        if self.n_bodies:
            if self.force_model == "exchange":
                self.fluid_force, self.fluid_torque = self._exchange_force(dt)
            else:
                self.fluid_force, self.fluid_torque = self._stress_force()
            if not (np.all(np.isfinite(self.fluid_force)) and np.all(np.isfinite(self.fluid_torque))):
                raise CouplerError(f"coupled run: the fluid force became NaN/inf at t = {self.time + dt:.6g} s")
            self._previous = (self.velocity.copy(), self.omega.copy())
            t2 = clock()
            self.dem_participant.write("fluid_force", self.fluid_force)
            self.dem_participant.write("fluid_torque", self.fluid_torque)
            self.dem_participant.advance(dt)
            t3 = clock()
            was_active = self.active
            self._read_bodies()
            entered = self.active & ~was_active
            if entered.any():
                # a fed grain (grains.feed) enters with its velocity: no added-mass kick from its jump from rest
                self._previous[0][entered] = self.velocity[entered]
                self._previous[1][entered] = self.omega[entered]
            t4 = clock()
            self.map.update(self.sphere_position, self.active)
            t5 = clock()
            self._write_solid()
            t6 = clock()
            for key, span in (("force", t2 - t1), ("dem", t3 - t2), ("bodies", t4 - t3), ("solid_map", t5 - t4),
                              ("solid_write", t6 - t5)):
                self.timings[key] += span
        self.time += dt
        self.steps += 1

    def get_state(self) -> dict[str, Any]:
        """The coupling's own state (the engines keep theirs): clock, held loads, last velocities."""
        return {"time": self.time, "steps": self.steps, "fluid_force": self.fluid_force.copy(),
                "fluid_torque": self.fluid_torque.copy(),
                "previous": (self._previous[0].copy(), self._previous[1].copy())}

    def set_state(self, state: dict[str, Any]) -> None:
        """Return to :meth:`get_state` once the engines are back; the solid is mapped and sent again."""
        self.time, self.steps = float(state["time"]), int(state["steps"])
        self.fluid_force = np.array(state["fluid_force"], dtype=np.float64)
        self.fluid_torque = np.array(state["fluid_torque"], dtype=np.float64)
        self._previous = tuple(np.array(v, dtype=np.float64) for v in state["previous"])
        self._read_bodies()
        self.map.update(self.sphere_position, self.active)
        self._write_solid()

    def body_cfl(self, dt: float) -> float:
        """Largest body displacement per step over the smallest cell size."""
        if self.n_bodies == 0:
            return 0.0
        return float(np.abs(self.velocity).max() * dt / self.min_spacing)
