"""Fractional step of the one-fluid equations (appendix A.3.1, A.4.1).

    du/dt + div(u u) = g + a_drive - (1/rho) grad P + (1/rho) div( mu_eff (grad u + grad u^T) )   (A.3.30)
    div u = 0

with the mixture density ``rho = alpha_s rho_s + (1 - alpha_s)(alpha rho_w + (1 - alpha) rho_a)``
(A.3.6) and ``mu_eff = mu_mixture + rho nu_t``. One step:

1. ``predict(dt)``: transport the water fraction (bounded VOF) with ``u^n``, update rho and mu,
   and form the explicit prediction ``u^F`` (A.4.1) with the pressure gradient of ``P^n``
   (incremental form, phi = P^{n+1} - P^n, A.4.2). With ``time_integration="rk2"`` (default)
   the prediction is Heun's second-order combination, whose inner stage is itself projected;
   ``"euler"`` is the thesis's single explicit Euler prediction.
2. ``project(dt)``: solve ``div((1/rho) grad phi) = div(u^F)/dt`` (A.4.3-A.4.9) and correct
   ``u = u^F - dt (1/rho) grad phi``; ``P += phi``.

Between the two the coupling (``coupler.native.solid``) may act; after ``project`` it applies
the A.3.70 reset and the force integral. ``step(dt)`` runs both and, for a fixed solid (a bed),
the A.3.70 reset to rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from coupler.errors import CaseError, CouplerError
from coupler.native import fluid_kernels as fk
from coupler.native.fluid_boundaries import FluidBoundaries, pad_cells, pad_faces
from coupler.native.free_surface import VolumeOfFluid, initial_water_fraction
from coupler.native.grid import Grid, divergence_ccc
from coupler.native.pressure import PoissonProblem, PressureReport, solve_pressure
from coupler.native.turbulence import Smagorinsky, turbulence_from_case
from coupler.native.wall_model import friction_velocity

__all__ = ["FluidModel", "Phase", "ADVECTION_SCHEMES", "TIME_INTEGRATIONS"]

FloatArray = npt.NDArray[np.float64]
ADVECTION_SCHEMES = {"central": fk.LIMITER_CENTRAL, "tvd": fk.LIMITER_VAN_LEER}
TIME_INTEGRATIONS = ("rk2", "euler")
PRESSURE_CHOICES = ("auto", "sor", "multigrid", "fft")
#: Relative residual of the pressure solve of the inner Heun stage (see FluidModel).
INNER_PRESSURE_TOLERANCE = 1e-5
#: Relative residual of the pressure solve that balances the body force at the start.
BALANCE_TOLERANCE = 1e-12


@dataclass(frozen=True)
class Phase:
    """A fluid phase: ``density`` (kg/m3) and kinematic ``viscosity`` (m2/s)."""

    density: float
    viscosity: float


class FluidModel:
    """Native one-fluid LES on a staggered grid.

    Parameters
    ----------
    grid : Grid
    boundaries : FluidBoundaries
    water, air : Phase
        Phase properties; without a free surface the box holds water only.
    gravity : (3,) float
        Gravity (m/s2).
    driving_acceleration : (3,) float
        Extra body force per unit mass (m/s2), e.g. to drive a periodic channel.
    alpha_ccc : array or None
        Initial water fraction; None means no free surface (no VOF is run).
    advection : {"central", "tvd"}
        Momentum advection: second-order central, or van Leer limited upwind-biased.
    turbulence : Smagorinsky or None
    pressure_solver : {"auto", "sor", "multigrid", "fft"}
        ``auto``: FFT when the density is uniform, multigrid-CG otherwise.
    pressure_tolerance : float
        Relative residual of each pressure solve that ends a step.
    inner_pressure_tolerance : float
        Relative residual of the solve that projects the inner Heun stage (``rk2``), at least
        ``pressure_tolerance``. That stage only feeds the second tendency evaluation, so its
        divergence error enters the step at ``dt`` times that error, far below the O(dt^2) error
        of the scheme; the final solve still meets ``pressure_tolerance``, and the pressure's
        error from the inner solve is corrected by the next step's increment.
    pressure_max_iterations : int
    sor_omega : float or None
    surface_tension : float
        Surface tension coefficient (N/m); 0 switches it off.
    cfl : float
        Target Courant number of :meth:`stable_dt`.
    max_velocity : float
        Blow-up bound (m/s): a faster cell stops the run.
    time_integration : {"rk2", "euler"}
    """

    def __init__(
        self,
        grid: Grid,
        boundaries: FluidBoundaries,
        *,
        water: Phase = Phase(998.2, 1.004e-6),
        air: Phase = Phase(1.204, 1.516e-5),
        gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
        driving_acceleration: tuple[float, float, float] = (0.0, 0.0, 0.0),
        alpha_ccc: FloatArray | None = None,
        advection: str = "tvd",
        turbulence: Smagorinsky | None = None,
        pressure_solver: str = "auto",
        pressure_tolerance: float = 1e-8,
        inner_pressure_tolerance: float = INNER_PRESSURE_TOLERANCE,
        pressure_max_iterations: int = 10000,
        sor_omega: float | None = None,
        surface_tension: float = 0.0,
        cfl: float = 0.5,
        max_velocity: float = 20.0,
        time_integration: str = "rk2",
    ) -> None:
        if grid.periodic != boundaries.periodic:
            raise CaseError(
                f"fluid: grid periodicity {grid.periodic} differs from the boundaries {boundaries.periodic}"
            )
        if advection not in ADVECTION_SCHEMES:
            raise CaseError(f"fluid.advection: '{advection}' is not one of {', '.join(ADVECTION_SCHEMES)}")
        if pressure_solver not in PRESSURE_CHOICES:
            raise CaseError(f"fluid.pressure_solver: '{pressure_solver}' is not one of {', '.join(PRESSURE_CHOICES)}")
        if time_integration not in TIME_INTEGRATIONS:
            raise CaseError(
                f"fluid: time_integration '{time_integration}' is not one of {', '.join(TIME_INTEGRATIONS)}"
            )
        self.grid = grid
        self.boundaries = boundaries
        self.water = water
        self.air = air
        self.body_force = tuple(float(g) + float(a) for g, a in zip(gravity, driving_acceleration, strict=True))
        self.gravity = tuple(float(g) for g in gravity)
        self.advection = advection
        self.limiter = ADVECTION_SCHEMES[advection]
        self.turbulence = turbulence
        self.pressure_solver = pressure_solver
        self.pressure_tolerance = pressure_tolerance
        self.inner_pressure_tolerance = max(inner_pressure_tolerance, pressure_tolerance)
        self.pressure_max_iterations = pressure_max_iterations
        self.sor_omega = sor_omega
        self.surface_tension = surface_tension
        self.cfl = cfl
        self.max_velocity = max_velocity
        self.time_integration = time_integration
        self.free_surface = alpha_ccc is not None
        self.vof = VolumeOfFluid(grid, boundaries) if self.free_surface else None
        self.alpha_ccc = (
            np.ascontiguousarray(alpha_ccc, dtype=np.float64).copy() if alpha_ccc is not None else np.ones(grid.shape)
        )
        self.u_fcc, self.v_cfc, self.w_ccf = grid.zeros_faces()
        self.p_ccc = grid.zeros_ccc()
        self.nu_t_ccc = grid.zeros_ccc()
        self.alpha_solid_ccc: FloatArray | None = None
        self.rho_solid = 0.0
        self.solid_at_rest = False
        self.time = 0.0
        self.steps = 0
        self.pressure_reports: list[PressureReport] = []
        self._phi_inner: FloatArray | None = None
        # last phi of each solve kind ("inner" Heun stage, "final"): the next solve starts from it
        self._phi_guess: dict[str, FloatArray] = {}
        self._problem_cache = None
        self._mass_flux: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._rho_advection: FloatArray | None = None
        self._update_properties()
        if pressure_solver == "fft" and not self._uniform_density():
            raise CaseError("fluid.pressure_solver: 'fft' needs a uniform density (no free surface, no solid)")
        self.balance_pressure()

    # --- construction ---------------------------------------------------------------

    @classmethod
    def from_case(cls, case: object, grid: Grid | None = None) -> FluidModel:
        """Build the model of ``case.fluid`` (initial water, velocity, boundaries, solvers)."""
        spec = case.fluid
        if spec is None:
            raise CaseError(f"{case.source_path}: fluid: the case has no [fluid] section")
        grid = Grid.from_case(case) if grid is None else grid
        boundaries = FluidBoundaries.from_case(case)
        alpha = None
        if spec.free_surface:
            region = None
            if spec.water_region is not None:
                region = (tuple(spec.water_region.lower), tuple(spec.water_region.upper))
            alpha = initial_water_fraction(grid, spec.water_depth, region)
        model = cls(
            grid,
            boundaries,
            water=Phase(case.fluids.water.density, case.fluids.water.viscosity),
            air=Phase(case.fluids.air.density, case.fluids.air.viscosity),
            gravity=tuple(case.domain.gravity),
            driving_acceleration=tuple(spec.driving_acceleration),
            alpha_ccc=alpha,
            advection=spec.advection,
            turbulence=turbulence_from_case(case),
            pressure_solver=spec.pressure_solver,
            pressure_tolerance=spec.pressure_tolerance,
            pressure_max_iterations=spec.pressure_max_iterations,
            sor_omega=spec.sor_omega,
            surface_tension=spec.surface_tension,
            cfl=case.time.cfl,
            max_velocity=spec.max_velocity,
        )
        model.set_uniform_velocity(tuple(spec.initial_velocity), spec.initial_velocity_above)
        return model

    def set_uniform_velocity(self, velocity: tuple[float, float, float], above: float | None = None) -> None:
        """Set every face velocity to ``velocity`` (m/s) (in water only with a free surface).

        ``above`` (m): only the faces whose centre lies above this elevation; the water below
        starts at rest. A velocity that varies with z only is divergence free, so a settled bed
        under a moving stream gets no start-up pressure impulse (its pores start at rest).
        """
        for axis, arr in enumerate((self.u_fcc, self.v_cfc, self.w_ccf)):
            arr[...] = velocity[axis]
            if above is not None:
                z = self.grid.faces(2) if axis == 2 else self.grid.centres(2)
                arr *= (z > above)[None, None, :]
        if self.free_surface and any(velocity):
            for axis, arr in enumerate((self.u_fcc, self.v_cfc, self.w_ccf)):
                arr *= self._face_average(self.alpha_ccc, axis)
        self.boundaries.apply_to_velocity(self.grid, self.u_fcc, self.v_cfc, self.w_ccf, self.time)

    # --- material properties --------------------------------------------------------

    def _uniform_density(self) -> bool:
        return not self.free_surface and self.alpha_solid_ccc is None

    def _update_properties(self) -> None:
        alpha = self.alpha_ccc
        rho_fluid = alpha * self.water.density + (1.0 - alpha) * self.air.density
        mu_water = self.water.density * self.water.viscosity
        mu_air = self.air.density * self.air.viscosity
        mu_fluid = alpha * mu_water + (1.0 - alpha) * mu_air
        if self.alpha_solid_ccc is not None:
            a_s = self.alpha_solid_ccc
            self.rho_ccc = a_s * self.rho_solid + (1.0 - a_s) * rho_fluid
            # inside a solid the mixture keeps the fluid viscosity (the reset imposes rigidity)
            self.mu_ccc = mu_fluid * self.rho_ccc / rho_fluid
        else:
            self.rho_ccc = rho_fluid
            self.mu_ccc = mu_fluid
        self.rho_fluid_ccc = rho_fluid

    @property
    def mu_eff_ccc(self) -> FloatArray:
        """Effective dynamic viscosity mu + rho nu_t at cell centres (Pa s)."""
        return self.mu_ccc + self.rho_ccc * self.nu_t_ccc

    def set_solid(self, alpha_solid_ccc: FloatArray, rho_solid: float, at_rest: bool = False) -> None:
        """Solid volume fraction (-) and density (kg/m3) entering the mixture density (A.3.6).

        Parameters
        ----------
        alpha_solid_ccc : (nx, ny, nz) array
        rho_solid : float
        at_rest : bool
            A fixed solid (bed): :meth:`step` then applies the A.3.70 reset with zero solid
            velocity. Moving grains leave it False and the coupling resets.
        """
        if self.pressure_solver == "fft":
            raise CaseError("fluid.pressure_solver: 'fft' needs a uniform density; a solid is present")
        self.alpha_solid_ccc = np.clip(np.asarray(alpha_solid_ccc, dtype=np.float64), 0.0, 1.0)
        self.rho_solid = float(rho_solid)
        self.solid_at_rest = at_rest
        self._update_properties()
        self._problem_cache = None  # a solid set between predict and project enters the projection

    # --- helpers ----------------------------------------------------------------------

    def _face_average(self, cell: FloatArray, axis: int) -> FloatArray:
        padded = pad_cells(cell, self.grid, self.boundaries)
        n = self.grid.shape[axis]
        lo = [slice(fk.G, -fk.G)] * 3
        hi = [slice(fk.G, -fk.G)] * 3
        lo[axis] = slice(fk.G - 1, fk.G + n)
        hi[axis] = slice(fk.G, fk.G + n + 1)
        return 0.5 * (padded[tuple(lo)] + padded[tuple(hi)])

    def _padded_velocity(self, u, v, w):
        g, b = self.grid, self.boundaries
        return pad_faces(u, 0, g, b), pad_faces(v, 1, g, b), pad_faces(w, 2, g, b)

    def tendency(self, u: FloatArray, v: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Explicit right side of (A.3.30) for each face velocity component (m/s2).

        With a free surface the advection is the mass-consistent form of
        :func:`coupler.native.fluid_kernels.momentum_tendency_x` with the mass fluxes of this
        step's water-fraction transport (set by :meth:`predict`); without one the velocities
        transport themselves.
        """
        grid = self.grid
        up, vp, wp = self._padded_velocity(u, v, w)
        if self.turbulence is not None:
            self.nu_t_ccc = self.turbulence.viscosity(grid, up, vp, wp)
        pp = pad_cells(self.p_ccc, grid, self.boundaries, dirichlet_negate=True)
        rhop = pad_cells(self.rho_ccc, grid, self.boundaries)
        mup = pad_cells(self.mu_ccc, grid, self.boundaries)
        nutp = pad_cells(self.nu_t_ccc, grid, self.boundaries)
        if self._mass_flux is not None:
            mxp, myp, mzp = self._mass_flux
            rho_adv = self._rho_advection
            mass_form = 1
        else:
            mxp, myp, mzp = up, vp, wp
            rho_adv = rhop
            mass_form = 0
        dx, dy, dz = grid.spacing
        fu, fv, fw = grid.zeros_faces()
        fk.momentum_tendency_x(
            up, vp, wp, mxp, myp, mzp, pp, rhop, rho_adv, mup, nutp, dx, dy, dz, self.body_force[0], self.limiter,
            mass_form, fu,
        )
        t = (1, 0, 2)
        fk.momentum_tendency_x(
            vp.transpose(t), up.transpose(t), wp.transpose(t), myp.transpose(t), mxp.transpose(t),
            mzp.transpose(t), pp.transpose(t), rhop.transpose(t), rho_adv.transpose(t), mup.transpose(t),
            nutp.transpose(t), dy, dx, dz, self.body_force[1], self.limiter, mass_form, fv.transpose(t),
        )
        t = (2, 0, 1)
        fk.momentum_tendency_x(
            wp.transpose(t), up.transpose(t), vp.transpose(t), mzp.transpose(t), mxp.transpose(t),
            myp.transpose(t), pp.transpose(t), rhop.transpose(t), rho_adv.transpose(t), mup.transpose(t),
            nutp.transpose(t), dz, dx, dy, self.body_force[2], self.limiter, mass_form, fw.transpose(t),
        )
        if self.surface_tension > 0.0 and self.vof is not None:
            forces = self.vof.surface_tension_force(self.alpha_ccc, self.surface_tension)
            for axis, (f, force) in enumerate(zip((fu, fv, fw), forces, strict=True)):
                f += force / self._face_average(self.rho_ccc, axis)
        self._wall_stress((u, v, w), (fu, fv, fw))
        return fu, fv, fw

    def _wall_stress(self, velocity: tuple[FloatArray, ...], tendency: tuple[FloatArray, ...]) -> None:
        """The log-law stress of the wall-function walls on their first momentum cells, in place
        (:mod:`coupler.native.wall_model`: ``du/dt -= u*^2 sign(u) / h``, h the cell across the wall)."""
        grid = self.grid
        nu_ccc = None
        for axis in range(3):
            for upper in (False, True):
                side = self.boundaries.side(axis, upper)
                if not side.wall_function:
                    continue
                if nu_ccc is None:
                    nu_ccc = self.mu_ccc / self.rho_ccc
                h = grid.spacing[axis]
                for comp in range(3):
                    if comp == axis:
                        continue
                    layer = [slice(None)] * 3
                    layer[axis] = grid.shape[axis] - 1 if upper else 0
                    layer = tuple(layer)
                    u = velocity[comp][layer]
                    nu = self._face_average(nu_ccc, comp)[layer]
                    ustar = friction_velocity(u, 0.5 * h, nu, side.roughness)
                    tendency[comp][layer] -= np.sign(u) * ustar * ustar / h

    def _set_mass_fluxes(self, velocity: tuple[FloatArray, ...], water_flux: tuple[FloatArray, ...]) -> None:
        """Face mass fluxes ``m = rho_w F + rho_a (u - F)`` (kg/m2/s) of the water-fraction step
        (``F`` its water volume flux), padded, and the new fluid density that divides the
        mass-form advection."""
        g, b = self.grid, self.boundaries
        rho_w, rho_a = self.water.density, self.air.density
        self._mass_flux = tuple(
            pad_faces(rho_a * vel + (rho_w - rho_a) * flux, axis, g, b)
            for axis, (vel, flux) in enumerate(zip(velocity, water_flux, strict=True))
        )
        self._rho_advection = pad_cells(self.rho_fluid_ccc, g, b)

    def _problem(self) -> PoissonProblem:
        return PoissonProblem.from_density(self.grid, self.rho_ccc, self.boundaries.pressure_dirichlet)

    def _solver_name(self, problem: PoissonProblem) -> str:
        if self.pressure_solver != "auto":
            return self.pressure_solver
        return "fft" if problem.uniform else "multigrid"

    def _projection(self, u, v, w, dt: float, problem: PoissonProblem, stage: str = "final") -> FloatArray:
        """Solve (A.4.1) for phi and correct ``u, v, w`` in place; returns phi (Pa).

        The iterative solvers start from the phi of the same ``stage`` of the previous step
        (warm start; the answer is the same to the solver tolerance, in fewer iterations).
        """
        rhs = divergence_ccc(self.grid, u, v, w) / dt
        solver = self._solver_name(problem)
        guess = self._phi_guess.get(stage)
        guess = guess.copy() if guess is not None and solver != "fft" else None
        tolerance = self.inner_pressure_tolerance if stage == "inner" else self.pressure_tolerance
        phi, report = solve_pressure(
            solver, problem, rhs, guess, tolerance,
            self.pressure_max_iterations, self.sor_omega,
        )
        self._phi_guess[stage] = phi
        report.stage = stage
        self.pressure_reports.append(report)
        grid = self.grid
        for axis, (vel, coeff) in enumerate(zip((u, v, w), (problem.cx, problem.cy, problem.cz), strict=True)):
            h = grid.spacing[axis]
            n = grid.shape[axis]
            lo = [slice(None)] * 3
            hi = [slice(None)] * 3
            inner = [slice(None)] * 3
            lo[axis] = slice(0, n - 1)
            hi[axis] = slice(1, n)
            inner[axis] = slice(1, n)
            inner = tuple(inner)
            vel[inner] -= dt * coeff[inner] * h * (phi[tuple(hi)] - phi[tuple(lo)])
            first = [slice(None)] * 3
            last = [slice(None)] * 3
            first[axis] = 0
            last[axis] = n
            cell_first = [slice(None)] * 3
            cell_last = [slice(None)] * 3
            cell_first[axis] = 0
            cell_last[axis] = n - 1
            first, last, cell_first, cell_last = map(tuple, (first, last, cell_first, cell_last))
            if grid.periodic[axis]:
                vel[first] -= dt * coeff[first] * h * (phi[cell_first] - phi[cell_last])
                vel[last] = vel[first]
            else:
                if problem.dirichlet[2 * axis]:
                    vel[first] -= dt * coeff[first] * h * (2.0 * phi[cell_first])
                if problem.dirichlet[2 * axis + 1]:
                    vel[last] -= dt * coeff[last] * h * (-2.0 * phi[cell_last])
        return phi

    def balance_pressure(self, tolerance: float = BALANCE_TOLERANCE) -> None:
        """Set ``P`` to the pressure that balances the body force on the current density (Pa).

        Solves ``div((1/rho) grad P) = div(g)`` (the projection (A.4.1) of a velocity ``dt g``
        from rest, with ``g`` zero on the walls, inflow and outflow faces) to the relative residual
        ``tolerance``. Resting water then starts in discrete hydrostatic balance: the first step
        no longer builds the whole hydrostatic pressure to ``pressure_tolerance`` (relative to that
        large right side), whose residual seeded velocities of 1e-7 m/s in a resting pool that
        grew to 2.3e-6 m/s over 1000 steps; from the balanced start they stay below 1e-10 m/s.
        Called at construction; call it again after changing the density (``set_solid``) before
        the first step if the start must be balanced with the solid.
        """
        body = self.body_force
        if not any(body):
            return
        grid = self.grid
        faces = []
        for axis, arr in enumerate(grid.zeros_faces()):
            arr[...] = body[axis]
            if not grid.periodic[axis]:
                for upper in (False, True):
                    if self.boundaries.side(axis, upper).type != "atmosphere":
                        end = [slice(None)] * 3
                        end[axis] = grid.shape[axis] if upper else 0
                        arr[tuple(end)] = 0.0
            faces.append(arr)
        rhs = divergence_ccc(grid, *faces)
        if not np.any(rhs):
            return
        problem = self._problem()
        solver = self._solver_name(problem)
        try:
            phi, _ = solve_pressure(
                solver, problem, rhs, None, min(tolerance, self.pressure_tolerance),
                self.pressure_max_iterations, self.sor_omega,
            )
        except CouplerError:
            # the solver stalls above the tight tolerance (round-off): the step's own tolerance
            phi, _ = solve_pressure(
                solver, problem, rhs, None, self.pressure_tolerance, self.pressure_max_iterations, self.sor_omega
            )
        self.p_ccc = phi

    # --- the step ---------------------------------------------------------------------

    def predict(self, dt: float) -> None:
        """Water-fraction transport and the explicit prediction u^F (A.4.1) over ``dt`` (s)."""
        self.pressure_reports = []
        u0, v0, w0 = self.u_fcc, self.v_cfc, self.w_ccf
        if self.vof is not None:
            self.alpha_ccc, water_flux = self.vof.advance(self.alpha_ccc, u0, v0, w0, dt)
            self._update_properties()
            # momentum is carried by the same mass fluxes (METHOD.md, known weak points)
            self._set_mass_fluxes((u0, v0, w0), water_flux)
        t_new = self.time + dt
        fu, fv, fw = self.tendency(u0, v0, w0)
        u1, v1, w1 = u0 + dt * fu, v0 + dt * fv, w0 + dt * fw
        self.boundaries.apply_to_velocity(self.grid, u1, v1, w1, t_new)
        self._problem_cache = self._problem()
        self._phi_inner = None
        if self.time_integration == "rk2":
            self._phi_inner = self._projection(u1, v1, w1, dt, self._problem_cache, "inner")
            self.boundaries.apply_to_velocity(self.grid, u1, v1, w1, t_new)
            fu, fv, fw = self.tendency(u1, v1, w1)
            u1 = 0.5 * (u0 + u1 + dt * fu)
            v1 = 0.5 * (v0 + v1 + dt * fv)
            w1 = 0.5 * (w0 + w1 + dt * fw)
            self.boundaries.apply_to_velocity(self.grid, u1, v1, w1, t_new)
        self.u_fcc, self.v_cfc, self.w_ccf = u1, v1, w1

    def project(self, dt: float) -> None:
        """Pressure solve and correction (A.4.1)-(A.4.9); ``P += phi``; advances the time."""
        problem = self._problem_cache if self._problem_cache is not None else self._problem()
        phi = self._projection(self.u_fcc, self.v_cfc, self.w_ccf, dt, problem)
        self.boundaries.apply_to_velocity(self.grid, self.u_fcc, self.v_cfc, self.w_ccf, self.time + dt)
        if self._phi_inner is not None:
            self.p_ccc = self.p_ccc + 0.5 * self._phi_inner + phi
        else:
            self.p_ccc = self.p_ccc + phi
        self._problem_cache = None
        self.time += dt
        self.steps += 1
        self.check_finite()

    def step(self, dt: float) -> None:
        """One full step: predict, project and (for a fixed solid) the reset to rest (A.3.70)."""
        self.predict(dt)
        self.project(dt)
        if self.solid_at_rest:
            self.reset_solid_at_rest()

    def reset_solid_at_rest(self) -> None:
        """A.3.70 with zero solid velocity: ``u = rho_f (1 - alpha_s) u / rho`` on each face."""
        if self.alpha_solid_ccc is None:
            return
        keep = (1.0 - self.alpha_solid_ccc) * self.rho_fluid_ccc / self.rho_ccc
        for axis, arr in enumerate((self.u_fcc, self.v_cfc, self.w_ccf)):
            arr *= self._face_average(keep, axis)
        self.boundaries.apply_to_velocity(self.grid, self.u_fcc, self.v_cfc, self.w_ccf, self.time)

    # --- diagnostics ------------------------------------------------------------------

    def max_speed(self) -> float:
        """Largest face-velocity magnitude component (m/s)."""
        return float(max(np.max(np.abs(a)) for a in (self.u_fcc, self.v_cfc, self.w_ccf)))

    def check_finite(self) -> None:
        """Raise CouplerError on NaN or a speed beyond ``max_velocity`` (blow-up)."""
        for name, arr in (("u", self.u_fcc), ("v", self.v_cfc), ("w", self.w_ccf)):
            if not np.all(np.isfinite(arr)):
                raise CouplerError(f"fluid: blow-up at t = {self.time:.6g} s (step {self.steps}): {name} is not finite")
            peak = float(np.max(np.abs(arr)))
            if peak > self.max_velocity:
                index = np.unravel_index(int(np.argmax(np.abs(arr))), arr.shape)
                raise CouplerError(
                    f"fluid: blow-up at t = {self.time:.6g} s (step {self.steps}): |{name}| = {peak:.4g} m/s at face "
                    f"{tuple(int(i) for i in index)} exceeds fluid.max_velocity = {self.max_velocity:g} m/s"
                )

    def stable_dt(self) -> float:
        """Largest stable step (s): ``cfl`` times the advective, viscous, gravity and capillary limits.

        Notes
        -----
        advective ``1 / max(|u|/dx + |v|/dy + |w|/dz)``; viscous ``1 / (2 nu_max sum 1/h^2)``;
        gravity ``sqrt(h_min / |g|)`` (only binds from rest); capillary
        ``sqrt((rho_w + rho_a) h^3 / (4 pi sigma))`` (Brackbill et al. 1992).
        """
        dx, dy, dz = self.grid.spacing
        ua = np.abs(self.u_fcc)
        va = np.abs(self.v_cfc)
        wa = np.abs(self.w_ccf)
        rate = (
            np.maximum(ua[1:], ua[:-1]) / dx
            + np.maximum(va[:, 1:], va[:, :-1]) / dy
            + np.maximum(wa[:, :, 1:], wa[:, :, :-1]) / dz
        )
        limits = []
        peak = float(np.max(rate))
        if peak > 0.0:
            limits.append(1.0 / peak)
        nu_max = float(np.max(self.mu_eff_ccc / self.rho_ccc))
        inverse_h2 = sum(1.0 / self.grid.spacing[a] ** 2 for a in range(3) if self.grid.shape[a] > 1)
        limits.append(1.0 / (2.0 * nu_max * inverse_h2))
        g = float(np.linalg.norm(self.body_force))
        h_min = min(self.grid.spacing[a] for a in range(3) if self.grid.shape[a] > 1)
        if g > 0.0:
            limits.append(np.sqrt(h_min / g))
        if self.surface_tension > 0.0:
            rho_sum = self.water.density + self.air.density
            limits.append(np.sqrt(rho_sum * h_min**3 / (4.0 * np.pi * self.surface_tension)))
        return self.cfl * min(limits)

    def water_volume(self) -> float:
        """Water volume (m3) (the whole box without a free surface)."""
        return float(np.sum(self.alpha_ccc)) * self.grid.cell_volume

    def divergence_ccc(self) -> FloatArray:
        """Divergence of the current face velocity (1/s)."""
        return divergence_ccc(self.grid, self.u_fcc, self.v_cfc, self.w_ccf)

    def cell_velocity(self) -> FloatArray:
        """Velocity at cell centres (m/s), shape (nx, ny, nz, 3), face means."""
        return np.stack(
            (
                0.5 * (self.u_fcc[1:] + self.u_fcc[:-1]),
                0.5 * (self.v_cfc[:, 1:] + self.v_cfc[:, :-1]),
                0.5 * (self.w_ccf[:, :, 1:] + self.w_ccf[:, :, :-1]),
            ),
            axis=-1,
        )

    # --- checkpoints ------------------------------------------------------------------

    def get_state(self) -> dict[str, object]:
        """Copy of everything that evolves (for checkpoints and retries)."""
        return {
            "time": self.time,
            "steps": self.steps,
            "u_fcc": self.u_fcc.copy(),
            "v_cfc": self.v_cfc.copy(),
            "w_ccf": self.w_ccf.copy(),
            "p_ccc": self.p_ccc.copy(),
            "alpha_ccc": self.alpha_ccc.copy(),
            "nu_t_ccc": self.nu_t_ccc.copy(),
            # warm starts of the pressure solves: a restored step then repeats bit for bit
            "phi_guess": {stage: phi.copy() for stage, phi in self._phi_guess.items()},
        }

    def set_state(self, state: dict[str, object]) -> None:
        """Restore a state of :meth:`get_state`."""
        self.time = float(state["time"])
        self.steps = int(state["steps"])
        for key in ("u_fcc", "v_cfc", "w_ccf", "p_ccc", "alpha_ccc", "nu_t_ccc"):
            setattr(self, key, np.array(state[key], dtype=np.float64))
        guesses = state.get("phi_guess", {})
        self._phi_guess = {stage: np.array(phi, dtype=np.float64) for stage, phi in guesses.items()}
        self._update_properties()
