"""Fluid force on the grain layer per unit bed area, Eq. (6.1) (thesis 6.3.7, Figs. 6-42 to 6-44).

.. math::

    \\tau_{f,x} = \\frac{\\iiint \\alpha \\left\\{ -\\frac{\\partial P}{\\partial x}
        + \\rho \\frac{\\partial}{\\partial x_j} \\left[ 2 (\\nu + \\nu_t) S_{1j} \\right] \\right\\}
        \\,dx\\,dy\\,dz}{\\iint dx\\,dy}                                          \\qquad (6.1)

alpha is the solid volume fraction, P the pressure, rho the one-fluid mixture density
(Eq. (A.3.6)), nu the water's kinematic viscosity, nu_t the LES sub-grid viscosity and
S_1j = (du/dx_j + du_j/dx) / 2. The integral runs from the flume floor to the top of the
moving layer: the alpha weight is zero above the highest grain, so the whole column is summed.
The thesis integrates over a strip y in [-0.15, 0.15] m (a large grain's width) and one fluid
cell (0.01 m) in x; here each x cell of the stored grid is one bin and the strip is ``y_range``
(default the whole width).

Discretisation (cell centres of the stored snapshot): second-order central differences in the
interior and second-order one-sided at the box faces (``numpy.gradient``, ``edge_order=2``), so
a pressure linear in x gives its gradient exactly. The bin's stress is
sum_{j,k} alpha f_x dy dz / (sum_j dy), f_x the bracket above. Without a stored ``nu_t`` the
viscous term uses nu alone and the result says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from coupler.analysis.run import WHOLE_RUN, RunData, Window

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "BedStress",
    "force_density_x",
    "bed_stress_profile",
    "bed_stress_of_run",
    "water_surface",
    "plot_bed_stress",
]

FloatArray = npt.NDArray[np.float64]


def _spacing(c: FloatArray) -> float | FloatArray:
    return float(c[1] - c[0]) if len(c) > 1 else 1.0


def _grad(f: FloatArray, coord: FloatArray, axis: int) -> FloatArray:
    if f.shape[axis] < 2:
        return np.zeros_like(f)
    order = 2 if f.shape[axis] >= 3 else 1
    return np.gradient(f, coord, axis=axis, edge_order=order)


def force_density_x(
    x: FloatArray,
    y: FloatArray,
    z: FloatArray,
    pressure: FloatArray,
    velocity: FloatArray,
    density: FloatArray,
    nu_eff: FloatArray,
) -> FloatArray:
    """The x force density of Eq. (6.1), -dP/dx + rho d/dx_j (2 nu_eff S_1j), at cell centres (N/m3).

    Parameters
    ----------
    x, y, z : 1-D float
        m, cell-centre coordinates.
    pressure : (nx, ny, nz) float
        Pa.
    velocity : (nx, ny, nz, 3) float
        m/s.
    density : (nx, ny, nz) float
        kg/m3, mixture density.
    nu_eff : (nx, ny, nz) float
        m2/s, nu + nu_t.
    """
    coords = (x, y, z)
    u = velocity[..., 0]
    grad_u = [_grad(u, coords[j], j) for j in range(3)]
    visc = np.zeros_like(pressure, dtype=np.float64)
    for j in range(3):
        du_j_dx = _grad(velocity[..., j], x, 0)
        s_1j = 0.5 * (grad_u[j] + du_j_dx)
        visc += _grad(2.0 * nu_eff * s_1j, coords[j], j)
    return -_grad(pressure, x, 0) + density * visc


def bed_stress_profile(
    y: FloatArray,
    z: FloatArray,
    alpha: FloatArray,
    force_x: FloatArray,
    *,
    y_range: tuple[float, float] | None = None,
    z_range: tuple[float, float] | None = None,
) -> FloatArray:
    """tau(x) of Eq. (6.1) per x cell (Pa): sum over the strip of alpha f_x dy dz over the strip width."""
    dy = _spacing(y)
    dz = _spacing(z)
    sel_y = np.ones(len(y), bool) if y_range is None else (y >= y_range[0]) & (y <= y_range[1])
    sel_z = np.ones(len(z), bool) if z_range is None else (z >= z_range[0]) & (z <= z_range[1])
    integrand = (alpha * force_x)[:, sel_y][:, :, sel_z]
    width = dy * np.count_nonzero(sel_y)
    return integrand.sum(axis=(1, 2)) * dy * dz / width


def water_surface(z: FloatArray, alpha_water: FloatArray, z_lower: float) -> FloatArray:
    """Water-surface elevation (m) per (x, y) column: z_lower + sum_k alpha_water dz."""
    return z_lower + alpha_water.sum(axis=-1) * _spacing(z)


def hydrostatic_surface(z: FloatArray, pressure: FloatArray, density: float, g: float) -> FloatArray:
    """Water-surface elevation (m) per column from the gauge pressure: z_k + P_k / (rho g) at the highest
    cell k whose pressure exceeds half a cell of water (exact for a hydrostatic column, P = 0 at the
    surface), at most the top of the box."""
    dz = _spacing(z)
    top = float(np.asarray(z)[-1]) + 0.5 * dz
    above = pressure > 0.5 * density * g * dz
    k = np.where(above.any(axis=-1), pressure.shape[-1] - 1 - np.argmax(above[..., ::-1], axis=-1), 0)
    p_k = np.take_along_axis(pressure, k[..., None], axis=-1)[..., 0]
    return np.minimum(np.asarray(z)[k] + np.clip(p_k, 0.0, None) / (density * g), top)


def surface_of_snapshot(run: RunData, snapshot: int) -> tuple[FloatArray, str]:
    """The water surface (nx, ny) of a snapshot and where it came from.

    The top of the box when the case has no free surface (a rigid lid); from ``alpha_water``
    (column integral) when it is stored and not 1 everywhere; otherwise from the pressure
    (:func:`hydrostatic_surface`). A free-surface run whose alpha_water is 1 in every
    cell has not stored its water fraction (the native coupled path did so up to this version).
    """
    x, y, z = run.coordinates
    lower, upper = run.domain_bounds
    fluid_spec = getattr(run.case, "fluid", None)
    if fluid_spec is not None and not fluid_spec.free_surface:
        return np.full((len(x), len(y)), float(upper[2])), "the top of the box (no free surface: a lid)"
    if "alpha_water" in run.fluid_fields:
        aw = run.fluid("alpha_water", snapshot)
        if float(aw.min()) < 0.999:
            return water_surface(z, aw, float(lower[2])), "alpha_water column integral"
    if "pressure" in run.fluid_fields:
        g = float(np.linalg.norm(run.gravity))
        return hydrostatic_surface(z, run.fluid("pressure", snapshot), run.water[0], g), (
            "hydrostatic from the pressure (alpha_water absent or 1 in every cell)"
        )
    raise ValueError("neither alpha_water nor pressure is stored")


@dataclass
class BedStress:
    """Eq. (6.1) over a window.

    Attributes
    ----------
    x : (nx,) float
        m, bin centres (the stored cell centres).
    tau : (nx,) float
        Pa, time mean over the snapshots of the window.
    tau_snapshots : (F, nx) float
        Pa, per snapshot.
    water_surface : (nx,) float or None
        m, cross-stream and time mean surface elevation.
    """

    x: FloatArray
    tau: FloatArray
    tau_snapshots: FloatArray
    snapshot_times: FloatArray
    water_surface: FloatArray | None
    has_nu_t: bool
    y_range: tuple[float, float]
    water_density: float
    surface_source: str = ""
    periodic: bool = False

    @property
    def interior(self) -> npt.NDArray[np.bool_]:
        """The bins of the middle 80 % of the flume (the inlet and outlet 10 % left out; all of a periodic one)."""
        if self.periodic:
            return np.ones(len(self.x), dtype=bool)
        lo, hi = self.x[0], self.x[-1]
        span = hi - lo
        return (self.x >= lo + 0.1 * span - 1e-12) & (self.x <= hi - 0.1 * span + 1e-12)

    @property
    def mean(self) -> float:
        """Pa, mean over the interior bins (:attr:`interior`) and time: the bed stress of theta and u*."""
        return float(np.mean(self.tau[self.interior]))

    @property
    def friction_velocity(self) -> float:
        """m/s, u* = sqrt(|tau| / rho_w) of the mean stress."""
        return float(np.sqrt(abs(self.mean) / self.water_density))

    def numbers(self) -> dict:
        return {
            "snapshot_times_s": self.snapshot_times.tolist(),
            "y_range_m": list(self.y_range),
            "nu_t_stored": self.has_nu_t,
            "water_surface_source": self.surface_source,
            "tau_mean_Pa": self.mean,
            "tau_mean_over_all_x_Pa": float(np.mean(self.tau)),
            "interior_x_range_m": [float(self.x[self.interior][0]), float(self.x[self.interior][-1])],
            "friction_velocity_m_per_s": self.friction_velocity,
            "profile": {"x_m": self.x.tolist(), "tau_Pa": self.tau.tolist()},
        }


def bed_stress_of_run(
    run: RunData, window: Window = WHOLE_RUN, y_range: tuple[float, float] | None = None
) -> BedStress:
    """Eq. (6.1) for every fluid snapshot of a window (needs pressure, velocity and solid_fraction)."""
    x, y, z = run.coordinates
    rho_w, nu_w = run.water
    rho_a, _ = run.air
    rho_s = float(np.mean(run.grain_density)) if run.has_bodies else 2650.0
    lower, _upper = run.domain_bounds
    has_nu_t = "nu_t" in run.fluid_fields
    snaps = run.fluid_snapshots(window)
    if len(snaps) == 0:
        snaps = np.array([len(run.fluid_time) - 1])
    profiles = []
    surfaces = []
    surface_source = "none"
    for s in snaps:
        p = run.fluid("pressure", s)
        vel = run.fluid("velocity", s)
        alpha = run.fluid("solid_fraction", s)
        aw = run.fluid("alpha_water", s) if "alpha_water" in run.fluid_fields else np.ones_like(alpha)
        density = alpha * rho_s + (1.0 - alpha) * (aw * rho_w + (1.0 - aw) * rho_a)
        nu_eff = nu_w + (run.fluid("nu_t", s) if has_nu_t else 0.0)
        fx = force_density_x(x, y, z, p, vel, density, np.broadcast_to(nu_eff, p.shape))
        profiles.append(bed_stress_profile(y, z, alpha, fx, y_range=y_range))
        try:
            surf, surface_source = surface_of_snapshot(run, int(s))
            surfaces.append(surf.mean(axis=1))
        except ValueError:
            surface_source = "none"
    yr = (float(y[0]), float(y[-1])) if y_range is None else y_range
    tau_s = np.array(profiles)
    return BedStress(
        x=np.asarray(x, dtype=float),
        tau=tau_s.mean(axis=0),
        tau_snapshots=tau_s,
        snapshot_times=run.fluid_time[snaps],
        water_surface=np.mean(surfaces, axis=0) if surfaces else None,
        has_nu_t=has_nu_t,
        y_range=yr,
        water_density=rho_w,
        surface_source=surface_source,
        periodic=run.x_period is not None,
    )


def plot_bed_stress(result: BedStress, bed_x=None, bed_elevation=None, size_x=None, surface_size=None) -> Figure:
    """Fig. 6-42/6-43: bed elevation and water surface (top), Eq. (6.1) stress (middle), surface size (bottom)."""
    from coupler.analysis.figures import new_figure

    fig, (ax_h, ax_tau, ax_d) = new_figure(3, 1, size=(8.0, 7.0))
    if result.water_surface is not None:
        ax_h.plot(result.x, result.water_surface, color="tab:blue", label="water surface")
    if bed_elevation is not None:
        ax_h.plot(bed_x, bed_elevation, color="tab:brown", label="bed (top of the grains)")
    ax_h.set(ylabel="z (m)", title="water surface and bed elevation (cross-stream mean)")
    ax_h.legend(fontsize=7)
    ax_tau.plot(result.x, result.tau, color="k", marker=".")
    ax_tau.axhline(result.mean, color="tab:red", lw=0.8, ls="--", label=f"mean {result.mean:.3g} Pa")
    ax_tau.set(ylabel="tau_f,x (Pa)", title="fluid force on the grain layer per unit bed area, Eq. (6.1)")
    ax_tau.legend(fontsize=7)
    if surface_size is not None:
        ax_d.plot(size_x, 1e3 * np.asarray(surface_size), "o-", color="tab:brown")
    ax_d.set(xlabel="x (m)", ylabel="surface mean D (mm)")
    for ax in (ax_h, ax_tau, ax_d):
        ax.set_xlim(result.x[0], result.x[-1])
    return fig
