"""The solid phase of the one-fluid model: grains as clumps of spheres on the fluid grid.

Three operations join the native DEM and the native fluid (METHOD.md, "Solid in the fluid"):

* :func:`solid_fraction`: the solid volume fraction ``alpha`` of the union of each body's spheres
  at cell centres and at the three staggered velocity locations, with the owning body of each
  location;
* :func:`rigid_velocity` and :func:`blend_solid_velocity`: the rigid velocity
  ``u_s = v_G + omega x (x - x_G)`` (Eq. (A.3.61)) and the mass-weighted reset
  ``u = (rho_s alpha u_s + rho_f (1 - alpha) u^p) / rho`` (Eq. (A.3.70));
* :func:`fluid_force_density` and :func:`integrate_fluid_force`: the force and torque on each
  body, the alpha-weighted volume integral of ``f = -grad P + div(2 mu_eff S)`` (Eqs. (A.3.43),
  (A.3.56)).

Locations follow :mod:`coupler.native.grid`: ``ccc`` cell centres, ``fcc`` x-faces, ``cfc``
y-faces, ``ccf`` z-faces; along a periodic axis the last face equals the first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from coupler.errors import CouplerError
from coupler.native.grid import Grid
from coupler.native.solid_kernels import (
    integrate_component_force,
    rigid_velocity_component,
    union_solid_fraction,
)

__all__ = [
    "LOCATIONS",
    "SolidFraction",
    "blend_solid_velocity",
    "face_average",
    "fluid_force_density",
    "integrate_fluid_force",
    "pressure_force_density",
    "rigid_velocity",
    "solid_fraction",
    "viscous_force_density",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: The four location families, in the order cell centre, x-, y-, z-faces.
LOCATIONS = ("ccc", "fcc", "cfc", "ccf")


def _location_lattice(grid: Grid, location: str) -> tuple[FloatArray, FloatArray, IntArray, IntArray]:
    """Origin, spacing, counts and periodic wrap of one location family."""
    spacing = np.asarray(grid.spacing, dtype=np.float64)
    origin = np.empty(3)
    counts = np.empty(3, dtype=np.int64)
    wrap = np.zeros(3, dtype=np.int64)
    for a in range(3):
        face = location[a] == "f"
        origin[a] = grid.lower[a] + (0.0 if face else 0.5 * spacing[a])
        counts[a] = grid.shape[a] + (1 if face else 0)
        if grid.periodic[a]:
            wrap[a] = grid.shape[a]
    return origin, spacing, counts, wrap


def _period(grid: Grid) -> FloatArray:
    return np.array(
        [grid.shape[a] * grid.spacing[a] if grid.periodic[a] else 0.0 for a in range(3)], dtype=np.float64
    )


@dataclass(frozen=True)
class SolidFraction:
    """Solid fraction and owning body at the four location families of a grid.

    Attributes
    ----------
    grid : Grid
        The fluid grid.
    alpha : dict of str to ndarray
        ``alpha["ccc"]`` (nx, ny, nz), ``alpha["fcc"]`` (nx+1, ny, nz), ``alpha["cfc"]``,
        ``alpha["ccf"]``: solid volume fraction of the control volume centred on each location,
        in [0, 1].
    owner : dict of str to ndarray
        Index of the body with the largest share of each control volume, -1 where none.
    n_bodies : int
        Number of bodies.
    """

    grid: Grid
    alpha: dict[str, FloatArray]
    owner: dict[str, IntArray]
    n_bodies: int

    def solid_volume(self) -> float:
        """Total solid volume seen by the grid, ``sum alpha_ccc V_c`` (m3)."""
        return float(self.alpha["ccc"].sum() * self.grid.cell_volume)

    def body_volume(self) -> FloatArray:
        """Volume per body from the cells it owns, ``sum_{owner = b} alpha_ccc V_c`` (m3)."""
        own = self.owner["ccc"]
        mask = own >= 0
        return np.bincount(own[mask], weights=self.alpha["ccc"][mask], minlength=self.n_bodies) * (
            self.grid.cell_volume
        )


def solid_fraction(
    grid: Grid,
    sphere_position: FloatArray,
    sphere_radius: FloatArray,
    sphere_body: IntArray,
    n_bodies: int,
    n_sub: int = 4,
    locations: tuple[str, ...] = LOCATIONS,
) -> SolidFraction:
    """Solid fraction of the union of each body's spheres, by sub-cell sampling.

    Parameters
    ----------
    grid : Grid
        The fluid grid.
    sphere_position : (S, 3) ndarray
        Sphere centres in the world frame (m).
    sphere_radius : (S,) ndarray
        Sphere radii (m).
    sphere_body : (S,) ndarray of int
        Body of each sphere, in ``0 .. n_bodies - 1``.
    n_bodies : int
        Number of bodies.
    n_sub : int, optional
        Sub-samples per axis of each control volume (``n_sub**3`` points), default 4.
    locations : tuple of str, optional
        Which of ``"ccc", "fcc", "cfc", "ccf"`` to compute.

    Returns
    -------
    SolidFraction

    Notes
    -----
    Within one body a point covered by several spheres counts once (the union); the sum over
    bodies is capped at 1. With ``n_sub = 4`` and 8 or more cells per diameter the volume of a
    sphere is within 0.5 % and at 16 cells per diameter within 0.1 %
    (``tests/unit/test_solid_fraction.py``), so the buoyancy of Eq. (A.3.43) carries that error.
    """
    pos = np.ascontiguousarray(sphere_position, dtype=np.float64).reshape(-1, 3)
    rad = np.ascontiguousarray(sphere_radius, dtype=np.float64).reshape(-1)
    body = np.asarray(sphere_body, dtype=np.int64).reshape(-1)
    if not (pos.shape[0] == rad.shape[0] == body.shape[0]):
        raise CouplerError(
            f"solid_fraction: {pos.shape[0]} positions, {rad.shape[0]} radii, {body.shape[0]} body ids"
        )
    if body.size and (body.min() < 0 or body.max() >= n_bodies):
        raise CouplerError(f"solid_fraction: sphere body ids must lie in 0..{n_bodies - 1}")
    if n_sub < 1:
        raise CouplerError(f"solid_fraction: n_sub must be >= 1, got {n_sub}")
    order = np.argsort(body, kind="stable")
    pos, rad = pos[order], rad[order]
    body_start = np.zeros(n_bodies + 1, dtype=np.int64)
    np.cumsum(np.bincount(body, minlength=n_bodies), out=body_start[1:])
    alpha: dict[str, FloatArray] = {}
    owner: dict[str, IntArray] = {}
    for loc in locations:
        if loc not in LOCATIONS:
            raise CouplerError(f"solid_fraction: unknown location {loc!r}, valid: {', '.join(LOCATIONS)}")
        origin, spacing, counts, wrap = _location_lattice(grid, loc)
        a_loc, o_loc = union_solid_fraction(origin, spacing, counts, wrap, pos, rad, body_start, int(n_sub))
        for ax in range(3):
            if wrap[ax] > 0 and counts[ax] > wrap[ax]:
                first = [slice(None)] * 3
                last = [slice(None)] * 3
                first[ax], last[ax] = 0, -1
                a_loc[tuple(last)] = a_loc[tuple(first)]
                o_loc[tuple(last)] = o_loc[tuple(first)]
        alpha[loc], owner[loc] = a_loc, o_loc
    return SolidFraction(grid=grid, alpha=alpha, owner=owner, n_bodies=int(n_bodies))


def rigid_velocity(
    solid: SolidFraction, position: FloatArray, velocity: FloatArray, omega: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rigid velocity of the owning body at the staggered velocity locations (Eq. (A.3.61)).

    Parameters
    ----------
    solid : SolidFraction
        With ``fcc``, ``cfc`` and ``ccf`` computed.
    position : (N, 3) ndarray
        Centres of mass (m).
    velocity : (N, 3) ndarray
        Velocities of the centres of mass (m/s).
    omega : (N, 3) ndarray
        Angular velocities in the world frame (rad/s).

    Returns
    -------
    us_fcc, vs_cfc, ws_ccf : ndarray
        ``u_s = v_G + omega x (x - x_G)`` components (m/s), 0 where no body owns the location.
    """
    grid = solid.grid
    period = _period(grid)
    pos = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
    vel = np.ascontiguousarray(velocity, dtype=np.float64).reshape(-1, 3)
    om = np.ascontiguousarray(omega, dtype=np.float64).reshape(-1, 3)
    out = []
    for comp, loc in enumerate(("fcc", "cfc", "ccf")):
        origin, spacing, _, _ = _location_lattice(grid, loc)
        out.append(rigid_velocity_component(origin, spacing, period, solid.owner[loc], pos, vel, om, comp))
    return out[0], out[1], out[2]


def blend_solid_velocity(
    u_p: FloatArray, u_s: FloatArray, alpha: FloatArray, rho_s: FloatArray | float, rho_f: FloatArray
) -> FloatArray:
    """Mass-weighted reset of the velocity towards the rigid velocity (Eq. (A.3.70)).

    Parameters
    ----------
    u_p : ndarray
        Velocity component after the pressure correction (m/s).
    u_s : ndarray
        Rigid velocity of the owning body at the same locations (m/s).
    alpha : ndarray
        Solid fraction at the same locations.
    rho_s : ndarray or float
        Density of the owning body (kg/m3).
    rho_f : ndarray
        Local fluid mixture density, water or air or between (kg/m3).

    Returns
    -------
    ndarray
        ``u = (rho_s alpha u_s + rho_f (1 - alpha) u_p) / (rho_s alpha + rho_f (1 - alpha))`` (m/s).

    Notes
    -----
    The reset is the stress of the solid (rigidity, contact) acting on the mixture
    (Eqs. (A.3.57)-(A.3.64)); at ``alpha = 1`` it imposes ``u_s``, at ``alpha = 0`` it leaves
    ``u_p``.
    """
    m_s = rho_s * alpha
    m_f = rho_f * (1.0 - alpha)
    return (m_s * u_s + m_f * u_p) / (m_s + m_f)


def _pad(arr: FloatArray, axis: int, periodic: bool) -> FloatArray:
    """One ghost layer on each side of a cell-centred axis: periodic copy or zero gradient."""
    width = [(0, 0)] * arr.ndim
    width[axis] = (1, 1)
    return np.pad(arr, width, mode="wrap" if periodic else "edge")


def face_average(grid: Grid, field_ccc: FloatArray, axis: int) -> FloatArray:
    """Arithmetic mean of a cell-centred field on the faces normal to ``axis``.

    Boundary faces take the adjacent cell (zero gradient) or, along a periodic axis, the mean
    of the two cells that meet there.
    """
    padded = _pad(field_ccc, axis, grid.periodic[axis])
    lo = [slice(None)] * 3
    hi = [slice(None)] * 3
    lo[axis], hi[axis] = slice(0, -1), slice(1, None)
    return 0.5 * (padded[tuple(lo)] + padded[tuple(hi)])


def viscous_force_density(
    grid: Grid, u_fcc: FloatArray, v_cfc: FloatArray, w_ccf: FloatArray, mu_ccc: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Viscous force per unit volume ``div(2 mu_eff S)`` at the three face families (N/m3).

    Parameters
    ----------
    grid : Grid
        The fluid grid.
    u_fcc, v_cfc, w_ccf : ndarray
        Face velocities (m/s).
    mu_ccc : ndarray
        Effective dynamic viscosity ``rho (nu + nu_t)`` at cell centres (Pa s).

    Returns
    -------
    fx_fcc, fy_cfc, fz_ccf : ndarray

    Notes
    -----
    ``f_a = d/dx_b [ mu (du_a/dx_b + du_b/dx_a) ]`` on the MAC stencil: the normal stress
    ``2 mu du_a/dx_a`` at cell centres, the shear stresses at cell edges with ``mu`` the mean
    of the four cells around the edge. Outside a wall the velocity is continued with zero
    gradient, and faces on a wall get no force (grains never occupy wall faces' control volumes
    with a significant fraction there; the wall is a DEM plane).
    """
    h = grid.spacing
    per = grid.periodic
    vel = (u_fcc, v_cfc, w_ccf)
    out = []
    for a in range(3):
        ua = vel[a]
        shape = ua.shape
        f = np.zeros(shape)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a], hi[a] = slice(0, -1), slice(1, None)
        tau_aa = 2.0 * mu_ccc * (ua[tuple(hi)] - ua[tuple(lo)]) / h[a]
        if per[a]:
            tp = _pad(tau_aa, a, True)
            f += (tp[tuple(hi)] - tp[tuple(lo)]) / h[a]
        else:
            inner = [slice(None)] * 3
            inner[a] = slice(1, -1)
            f[tuple(inner)] += (tau_aa[tuple(hi)] - tau_aa[tuple(lo)]) / h[a]
        for b in range(3):
            if b == a:
                continue
            lob = [slice(None)] * 3
            hib = [slice(None)] * 3
            lob[b], hib[b] = slice(0, -1), slice(1, None)
            up = _pad(ua, b, per[b])
            dua_db = (up[tuple(hib)] - up[tuple(lob)]) / h[b]
            vp = _pad(vel[b], a, per[a])
            dub_da = (vp[tuple(hi)] - vp[tuple(lo)]) / h[a]
            mp = _pad(_pad(mu_ccc, a, per[a]), b, per[b])
            mu_a = 0.5 * (mp[tuple(hi)] + mp[tuple(lo)])
            mu_e = 0.5 * (mu_a[tuple(hib)] + mu_a[tuple(lob)])
            tau_ab = mu_e * (dua_db + dub_da)
            f += (tau_ab[tuple(hib)] - tau_ab[tuple(lob)]) / h[b]
        if not per[a]:
            first = [slice(None)] * 3
            last = [slice(None)] * 3
            first[a], last[a] = 0, -1
            f[tuple(first)] = 0.0
            f[tuple(last)] = 0.0
        out.append(f)
    return out[0], out[1], out[2]


def pressure_force_density(grid: Grid, p_ccc: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``-grad P`` at the three face families (N/m3); 0 on wall faces."""
    out = []
    for a in range(3):
        h = grid.spacing[a]
        shape = grid.face_shape(a)
        f = np.zeros(shape)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a], hi[a] = slice(0, -1), slice(1, None)
        if grid.periodic[a]:
            pp = _pad(p_ccc, a, True)
            f[...] = -(pp[tuple(hi)] - pp[tuple(lo)]) / h
        else:
            inner = [slice(None)] * 3
            inner[a] = slice(1, -1)
            f[tuple(inner)] = -(p_ccc[tuple(hi)] - p_ccc[tuple(lo)]) / h
        out.append(f)
    return out[0], out[1], out[2]


def fluid_force_density(
    grid: Grid,
    p_ccc: FloatArray,
    u_fcc: FloatArray | None = None,
    v_cfc: FloatArray | None = None,
    w_ccf: FloatArray | None = None,
    mu_ccc: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fluid force per unit volume ``f = -grad P + div(2 mu_eff S)`` at the faces (Eq. (A.3.43)).

    Parameters
    ----------
    grid : Grid
        The fluid grid.
    p_ccc : ndarray
        Pressure (Pa), including the hydrostatic part, so that buoyancy comes out of it.
    u_fcc, v_cfc, w_ccf : ndarray, optional
        Face velocities (m/s); with ``mu_ccc`` they add the viscous part.
    mu_ccc : ndarray, optional
        Effective dynamic viscosity (Pa s).

    Returns
    -------
    fx_fcc, fy_cfc, fz_ccf : ndarray
    """
    fx, fy, fz = pressure_force_density(grid, p_ccc)
    if mu_ccc is not None and u_fcc is not None and v_cfc is not None and w_ccf is not None:
        vx, vy, vz = viscous_force_density(grid, u_fcc, v_cfc, w_ccf, mu_ccc)
        fx, fy, fz = fx + vx, fy + vy, fz + vz
    return fx, fy, fz


def integrate_fluid_force(
    solid: SolidFraction,
    fx_fcc: FloatArray,
    fy_cfc: FloatArray,
    fz_ccf: FloatArray,
    position: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Fluid force and torque on each body, the alpha-weighted volume integral (A.3.43, A.3.56).

    Parameters
    ----------
    solid : SolidFraction
        With ``fcc``, ``cfc`` and ``ccf`` computed.
    fx_fcc, fy_cfc, fz_ccf : ndarray
        Force density components at their faces (N/m3), e.g. from :func:`fluid_force_density`.
    position : (N, 3) ndarray
        Centres of mass (m).

    Returns
    -------
    force, torque : (N, 3) ndarray
        ``F_b = sum alpha f V`` (N) and ``N_b = sum alpha (x - x_G) x f V`` (N m) over the
        locations the body owns.

    Notes
    -----
    Each component is summed at its own staggered location, so no interpolation enters; along a
    periodic axis the duplicate last face is left out.
    """
    grid = solid.grid
    period = _period(grid)
    pos = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
    force = np.zeros((pos.shape[0], 3))
    torque = np.zeros((pos.shape[0], 3))
    for comp, (loc, f) in enumerate((("fcc", fx_fcc), ("cfc", fy_cfc), ("ccf", fz_ccf))):
        origin, spacing, _, _ = _location_lattice(grid, loc)
        alpha, owner, dens = solid.alpha[loc], solid.owner[loc], f
        if grid.periodic[comp]:
            cut = [slice(None)] * 3
            cut[comp] = slice(0, -1)
            alpha, owner, dens = alpha[tuple(cut)], owner[tuple(cut)], dens[tuple(cut)]
        integrate_component_force(
            origin,
            spacing,
            period,
            np.ascontiguousarray(alpha),
            np.ascontiguousarray(owner),
            np.ascontiguousarray(dens, dtype=np.float64),
            pos,
            comp,
            force,
            torque,
        )
    return force, torque
