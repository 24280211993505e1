"""Near-bed velocity profile against the rough-wall log law (thesis chapter-6 summary, Fig. 6-20 context).

.. math::  \\frac{u}{u_*} = \\frac{1}{\\kappa} \\ln\\frac{z - d}{k_s} + 8.5,\\qquad \\kappa = 0.41

u is the streamwise velocity averaged over the fluid of an x-y region (weight: the water fraction
times one minus the solid fraction) and over the snapshots of a time window, z the elevation,
d the zero-plane displacement, k_s the equivalent roughness height and u* the friction velocity,
here sqrt(tau / rho_w) with tau the Eq. (6.1) stress (:mod:`coupler.analysis.bed_stress`).

Two fits over the log layer (default: from the top of the bed to half the depth above it):

- **free**: u* given, d by a bounded one-dimensional search, and for each d the straight line
  u = A ln(z - d) + B by least squares; then kappa = u*/A and k_s = exp((8.5 u* - B)/A);
- **law**: kappa = 0.41 and k_s = ``ks_factor`` times the surface mean grain size
  (:mod:`coupler.analysis.surface_size`), d fitted; its log-layer error is the RMS of
  (u_law - u)/u over the layer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from coupler.analysis.bed_stress import surface_of_snapshot
from coupler.analysis.run import WHOLE_RUN, RunData, Window

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "KAPPA",
    "LogFit",
    "log_law",
    "fit_log_law",
    "mean_profile",
    "VelocityProfile",
    "velocity_profile_of_run",
    "plot_velocity_profile",
]

FloatArray = npt.NDArray[np.float64]
KAPPA = 0.41
B_ROUGH = 8.5


def log_law(z: npt.ArrayLike, u_star: float, k_s: float, d: float = 0.0, kappa: float = KAPPA) -> FloatArray:
    """u(z) = u* ((1/kappa) ln((z - d)/k_s) + 8.5)."""
    return u_star * (np.log((np.asarray(z, dtype=float) - d) / k_s) / kappa + B_ROUGH)


@dataclass
class LogFit:
    kappa: float
    k_s: float
    d: float
    rms_relative_error: float
    points: int


def _line(z: FloatArray, u: FloatArray, d: float) -> tuple[float, float, float]:
    lz = np.log(z - d)
    a, b = np.polyfit(lz, u, 1)
    res = u - (a * lz + b)
    return float(a), float(b), float(np.sum(res * res))


def fit_log_law(
    z: FloatArray, u: FloatArray, u_star: float, *, d_bounds: tuple[float, float], k_s: float | None = None
) -> LogFit:
    """Fit the log law to (z, u) points.

    With ``k_s`` None: the free fit (kappa, k_s, d) for the given u*; with ``k_s`` given: kappa = 0.41
    and only d is fitted (least squares in u). ``d_bounds`` (m) must lie below min(z).
    """
    from scipy.optimize import minimize_scalar

    z = np.asarray(z, dtype=float)
    u = np.asarray(u, dtype=float)
    hi = min(d_bounds[1], float(z.min()) - 1e-6 * max(1.0, abs(float(z.min()))))
    lo = min(d_bounds[0], hi - 1e-9)
    if k_s is None:
        if len(z) < 3:
            raise ValueError("the free log-law fit needs at least 3 points")
        opt = minimize_scalar(
            lambda d: _line(z, u, d)[2], bounds=(lo, hi), method="bounded", options={"xatol": 1e-10 * max(1.0, hi - lo)}
        )
        d = float(opt.x)
        a, b, _ = _line(z, u, d)
        kappa = u_star / a
        ks = float(np.exp((B_ROUGH * u_star - b) / a))
    else:
        kappa, ks = KAPPA, k_s

        def cost(dd: float) -> float:
            r = log_law(z, u_star, ks, dd, kappa) - u
            return float(np.sum(r * r))

        d = float(minimize_scalar(cost, bounds=(lo, hi), method="bounded").x)
    model = log_law(z, u_star, ks, d, kappa)
    rel = np.sqrt(np.mean(((model - u) / np.where(np.abs(u) > 0, u, 1.0)) ** 2))
    return LogFit(float(kappa), float(ks), d, float(rel), int(len(z)))


def mean_profile(
    velocity_x: FloatArray,
    weight: FloatArray,
    x: FloatArray,
    y: FloatArray,
    x_range: tuple[float, float] | None = None,
    y_range: tuple[float, float] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Fluid-weighted mean of u over an x-y region per z level: (u (nz,), mean fluid weight (nz,) in [0, 1])."""
    sx = np.ones(len(x), bool) if x_range is None else (x >= x_range[0]) & (x <= x_range[1])
    sy = np.ones(len(y), bool) if y_range is None else (y >= y_range[0]) & (y <= y_range[1])
    w = weight[sx][:, sy]
    uw = (velocity_x[sx][:, sy] * w).sum(axis=(0, 1))
    ws = w.sum(axis=(0, 1))
    return np.where(ws > 0, uw / np.where(ws > 0, ws, 1.0), np.nan), ws / max(1, w.shape[0] * w.shape[1])


@dataclass
class VelocityProfile:
    z: FloatArray
    u: FloatArray
    fluid_share: FloatArray
    layer: npt.NDArray[np.bool_]
    u_star: float
    surface_size: float | None
    free: LogFit | None
    law: LogFit | None
    bed: float
    surface: float
    note: str = ""

    def numbers(self) -> dict:
        def fit(f: LogFit | None) -> dict | None:
            if f is None:
                return None
            return {
                "kappa": f.kappa,
                "k_s_m": f.k_s,
                "zero_plane_displacement_m": f.d,
                "log_layer_rms_relative_error": f.rms_relative_error,
                "points": f.points,
            }

        return {
            "u_star_m_per_s": self.u_star,
            "bed_elevation_m": self.bed,
            "water_surface_m": self.surface,
            "surface_size_m": self.surface_size,
            "log_layer_z_m": self.z[self.layer].tolist(),
            "profile": {
                "z_m": self.z.tolist(),
                "u_m_per_s": [None if not np.isfinite(v) else float(v) for v in self.u],
            },
            "free_fit": fit(self.free),
            "law_fit_kappa_0.41": fit(self.law),
            "note": self.note,
        }


def velocity_profile_of_run(
    run: RunData,
    window: Window = WHOLE_RUN,
    *,
    u_star: float,
    surface_size: float | None,
    bed: float,
    ks_factor: float = 1.0,
    x_range: tuple[float, float] | None = None,
    y_range: tuple[float, float] | None = None,
    layer_top_fraction: float = 0.5,
) -> VelocityProfile:
    """The mean profile of a window and both log-law fits (see the module docstring)."""
    x, y, z = run.coordinates
    snaps = run.fluid_snapshots(window)
    if len(snaps) == 0:
        snaps = np.array([len(run.fluid_time) - 1])
    lower, _ = run.domain_bounds
    profiles, weights, surfaces = [], [], []
    for s in snaps:
        vel = run.fluid("velocity", s)
        solid = run.fluid("solid_fraction", s) if "solid_fraction" in run.fluid_fields else np.zeros(vel.shape[:3])
        aw = run.fluid("alpha_water", s) if "alpha_water" in run.fluid_fields else np.ones(vel.shape[:3])
        w = aw * (1.0 - solid)
        u, ws = mean_profile(vel[..., 0], w, x, y, x_range, y_range)
        profiles.append(u)
        weights.append(ws)
        try:
            surfaces.append(float(surface_of_snapshot(run, int(s))[0].mean()))
        except ValueError:
            surfaces.append(float(z[-1]))
    stack = np.array(profiles)
    seen = np.isfinite(stack)
    u = np.where(seen.any(axis=0), np.where(seen, stack, 0.0).sum(axis=0) / np.maximum(seen.sum(axis=0), 1), np.nan)
    share = np.mean(weights, axis=0)
    surface = float(np.mean(surfaces))
    top = bed + layer_top_fraction * (surface - bed)
    layer = (z > bed) & (z <= top) & np.isfinite(u) & (share > 0.5) & (u > 0)
    note = ""
    free = law = None
    if np.count_nonzero(layer) >= 3 and u_star > 0:
        free = fit_log_law(z[layer], u[layer], u_star, d_bounds=(float(lower[2]), bed))
    else:
        note = f"free fit skipped: {np.count_nonzero(layer)} log-layer points (needs 3) or u* <= 0"
    if np.count_nonzero(layer) >= 1 and u_star > 0 and surface_size is not None and np.isfinite(surface_size):
        law = fit_log_law(z[layer], u[layer], u_star, d_bounds=(float(lower[2]), bed), k_s=ks_factor * surface_size)
    return VelocityProfile(
        np.asarray(z, float), u, share, layer, float(u_star), surface_size, free, law, bed, surface, note
    )


def plot_velocity_profile(result: VelocityProfile) -> Figure:
    """The mean u(z) with the log-layer points and both fitted log laws."""
    from coupler.analysis.figures import new_figure

    fig, ax = new_figure(1, 1, size=(6.0, 5.0))
    ok = np.isfinite(result.u)
    ax.plot(result.u[ok], result.z[ok], "o-", color="0.5", ms=4, label="mean u (fluid cells)")
    ax.plot(result.u[result.layer], result.z[result.layer], "o", color="tab:blue", label="log layer")
    for fit, style, name in ((result.free, "r--", "free fit"), (result.law, "k-", "kappa = 0.41, k_s from D_s")):
        if fit is None:
            continue
        zz = np.linspace(max(fit.d + 1e-4, result.bed), result.surface, 100)
        ax.plot(
            log_law(zz, result.u_star, fit.k_s, fit.d, fit.kappa),
            zz,
            style,
            label=f"{name}: kappa {fit.kappa:.3g}, k_s {1e3 * fit.k_s:.3g} mm, d {fit.d:.3g} m",
        )
    ax.axhline(result.bed, color="tab:brown", lw=0.8, label="bed")
    ax.axhline(result.surface, color="tab:cyan", lw=0.8, label="water surface")
    ax.set(xlabel="u (m/s)", ylabel="z (m)", title=f"near-bed velocity profile, u* = {result.u_star:.3g} m/s")
    ax.legend(fontsize=7)
    return fig
