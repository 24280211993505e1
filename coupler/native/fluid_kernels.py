"""numba kernels of the one-fluid momentum equation, the Smagorinsky viscosity and the VOF flux.

All kernels take *padded* arrays with ``G = 2`` ghost layers on every side (filled by
:mod:`coupler.native.fluid_boundaries`): a face array ``u_fcc`` of shape ``(nx+1, ny, nz)``
is padded to ``(nx+5, ny+4, nz+4)`` and face ``i`` sits at padded index ``i + 2``; a cell
array ``(nx, ny, nz)`` is padded to ``(nx+4, ny+4, nz+4)`` and cell ``i`` sits at ``i + 2``.
So for the x-face ``i`` its lower cell ``i-1`` is padded ``I-1`` and its upper cell is ``I``.

The momentum kernel is written for the x-component; the y- and z-components are computed by
the same kernel on axis-permuted views (see :mod:`coupler.native.fluid`).

Each kernel is held by the unit tests to a numpy transcription (``tests/unit/fluid_kernel_references.py``)
and to oracles that do not share its formulas (exact answers on linear and quadratic fields).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = [
    "G",
    "LIMITER_CENTRAL",
    "LIMITER_VAN_LEER",
    "LIMITER_SUPERBEE",
    "limited_face_value",
    "momentum_tendency_x",
    "smagorinsky_viscosity",
    "vof_fct_update",
]

G = 2
LIMITER_CENTRAL = 0
LIMITER_VAN_LEER = 1
LIMITER_SUPERBEE = 2


@njit(cache=True, inline="always")
def limited_face_value(q_upup, q_up, q_down, limiter):
    """Face value reconstructed from the upwind side: ``q_up + psi(r) (q_down - q_up) / 2``.

    ``r = (q_up - q_upup) / (q_down - q_up)``; ``psi`` = 1 (central, no limiting), van Leer
    ``(r + |r|) / (1 + |r|)`` or superbee ``max(0, min(2r, 1), min(r, 2))``.
    """
    if limiter == LIMITER_CENTRAL:
        return 0.5 * (q_up + q_down)
    delta = q_down - q_up
    if delta == 0.0:
        return q_up
    r = (q_up - q_upup) / delta
    if limiter == LIMITER_VAN_LEER:
        psi = (r + abs(r)) / (1.0 + abs(r))
    else:
        psi = max(0.0, min(2.0 * r, 1.0), min(r, 2.0))
    return q_up + 0.5 * psi * delta


@njit(cache=True, inline="always")
def _upwinded(q_m2, q_m1, q_p1, q_p2, velocity, limiter):
    """Value at the face between q_m1 and q_p1, upwinded by the sign of ``velocity``."""
    if velocity >= 0.0:
        return limited_face_value(q_m2, q_m1, q_p1, limiter)
    return limited_face_value(q_p2, q_p1, q_m1, limiter)


@njit(cache=True, parallel=True)
def gather_ghosted(field, index0, index1, index2, sign0, sign1, sign2, out):  # pragma: no cover - numba
    """``out[a, b, c] = field[index0[a], index1[b], index2[c]] * sign0[a] * sign1[b] * sign2[c]``.

    The ghost-layer gather of :func:`coupler.native.fluid_boundaries.pad_cells` / ``pad_faces`` (wrap on
    periodic axes, mirror with a sign elsewhere) in one pass; bit for bit the open-mesh fancy index times
    the sign product (the signs are +-1, so the order of the products does not round).
    """
    n0, n1, n2 = index0.size, index1.size, index2.size
    for a in prange(n0):
        ia = index0[a]
        for b in range(n1):
            ib = index1[b]
            sab = sign0[a] * sign1[b]
            for c in range(n2):
                out[a, b, c] = field[ia, ib, index2[c]] * sab * sign2[c]
    return out


@njit(cache=True, parallel=True)
def momentum_tendency_x(
    up, vp, wp, mxp, myp, mzp, pp, rhop, rho_adv_p, mup, nutp, dx, dy, dz, body_x, limiter, mass_form, out
):
    """Explicit right side of the x-momentum equation (Eq. (A.3.30)) at every x-face.

    Parameters
    ----------
    up, vp, wp : padded face velocities (m/s)
    mxp, myp, mzp : padded transporting face fluxes at x-, y- and z-faces of the cells: the mass
        fluxes ``rho u`` (kg/m2/s) of the water-fraction transport when ``mass_form``, else the
        velocities themselves (m/s, then pass ``up, vp, wp``)
    pp : padded cell pressure P^n (Pa)
    rhop : padded cell mixture density (kg/m3)
    rho_adv_p : padded cell density (kg/m3) whose face mean divides the mass-form advection
        (the fluid density after the water-fraction step; unused unless ``mass_form``)
    mup : padded cell dynamic (molecular, mixture) viscosity mu (Pa s)
    nutp : padded cell sub-grid kinematic viscosity nu_t (m2/s)
    dx, dy, dz : float
        Cell sizes (m).
    body_x : float
        Body force per unit mass along x (gravity + driving acceleration) (m/s2).
    limiter : int
        LIMITER_CENTRAL, LIMITER_VAN_LEER or LIMITER_SUPERBEE for the advected velocity.
    mass_form : int
        1: mass-consistent advection ``(div(m u) - u div m) / rho_face``; 0: ``div(u u)``.
    out : (nx+1, ny, nz) array
        ``-adv + (1/rho) div(mu (grad u + grad u^T)) + g - (1/rho) dP/dx`` (m/s2).

    Notes
    -----
    Advection in flux form on the momentum cell of the face: the transporting fluxes on its
    faces are two-point means of the cell-face fluxes, the transported velocities are
    ``limited_face_value`` reconstructions upwinded by the sign of the transporting flux.
    With ``mass_form`` the transporting fluxes are the mass fluxes ``m`` of the bounded VOF step
    (Rudman 1998; Raessi & Pitsch 2012): the momentum cell is the union of two half cells, so
    its mass changes by the same fluxes as the cell masses, and
    ``rho_f^{n+1} (u* - u^n) = -dt (div(m u_f) - u^n div m)`` is the conservative update
    ``(rho u)^{n+1} = (rho u)^n - dt div(m u_f)`` written for the velocity: a uniform velocity
    stays uniform across the 1:830 air/water density jump, and air at the interface is not
    accelerated by water momentum carried with the wrong mass.
    Viscous stresses use cell-centred ``mu`` for the normal stress and the mean of the four
    surrounding cells on the edges. The face density is ``(rho_{i-1} + rho_i) / 2``, the one of
    the pressure equation (A.4.3). The sub-grid stress of the face's momentum cell is
    ``2 rho_face nu_t S`` with the same cell and edge means of ``nu_t``: its acceleration is
    ``div(2 nu_t S)``. Weighting ``nu_t`` with each cell's own density instead (``mu + rho nu_t``
    per cell) let an air face next to the water diffuse with the water's ``rho_w nu_t`` over
    the air's density, up to ``rho_w / (4 rho_a) = 200`` times its own ``nu_t``: an explicit
    diffusion number far above one, which blew up the open channel at C_s = 0.14 in two steps.
    """
    nfx, ny, nz = out.shape
    for i in prange(nfx):
        I = i + 2
        for j in range(ny):
            J = j + 2
            for k in range(nz):
                K = k + 2
                u0 = up[I, J, K]
                # transporting fluxes on the x-faces of the momentum cell (cells I and I-1)
                me = 0.5 * (mxp[I, J, K] + mxp[I + 1, J, K])
                mw = 0.5 * (mxp[I - 1, J, K] + mxp[I, J, K])
                fe = me * _upwinded(up[I - 1, J, K], u0, up[I + 1, J, K], up[I + 2, J, K], me, limiter)
                fw = mw * _upwinded(up[I - 2, J, K], up[I - 1, J, K], u0, up[I + 1, J, K], mw, limiter)
                # y-fluxes at the edges j+1/2 (north) and j-1/2 (south)
                mn = 0.5 * (myp[I - 1, J + 1, K] + myp[I, J + 1, K])
                ms = 0.5 * (myp[I - 1, J, K] + myp[I, J, K])
                fn = mn * _upwinded(up[I, J - 1, K], u0, up[I, J + 1, K], up[I, J + 2, K], mn, limiter)
                fs = ms * _upwinded(up[I, J - 2, K], up[I, J - 1, K], u0, up[I, J + 1, K], ms, limiter)
                # z-fluxes at the edges k+1/2 (top) and k-1/2 (bottom)
                mt = 0.5 * (mzp[I - 1, J, K + 1] + mzp[I, J, K + 1])
                mb = 0.5 * (mzp[I - 1, J, K] + mzp[I, J, K])
                ft = mt * _upwinded(up[I, J, K - 1], u0, up[I, J, K + 1], up[I, J, K + 2], mt, limiter)
                fb = mb * _upwinded(up[I, J, K - 2], up[I, J, K - 1], u0, up[I, J, K + 1], mb, limiter)
                advection = (fe - fw) / dx + (fn - fs) / dy + (ft - fb) / dz
                if mass_form:
                    mass_change = (me - mw) / dx + (mn - ms) / dy + (mt - mb) / dz
                    rho_adv = 0.5 * (rho_adv_p[I - 1, J, K] + rho_adv_p[I, J, K])
                    advection = (advection - u0 * mass_change) / rho_adv
                # viscous stresses: molecular mu plus rho_face nu_t
                rho_face = 0.5 * (rhop[I - 1, J, K] + rhop[I, J, K])
                q = 0.25 * rho_face
                m_e = mup[I, J, K] + rho_face * nutp[I, J, K]
                m_w = mup[I - 1, J, K] + rho_face * nutp[I - 1, J, K]
                txx_e = 2.0 * m_e * (up[I + 1, J, K] - u0) / dx
                txx_w = 2.0 * m_w * (u0 - up[I - 1, J, K]) / dx
                mu_n = 0.25 * (mup[I - 1, J, K] + mup[I, J, K] + mup[I - 1, J + 1, K] + mup[I, J + 1, K])
                mu_n += q * (nutp[I - 1, J, K] + nutp[I, J, K] + nutp[I - 1, J + 1, K] + nutp[I, J + 1, K])
                mu_s = 0.25 * (mup[I - 1, J - 1, K] + mup[I, J - 1, K] + mup[I - 1, J, K] + mup[I, J, K])
                mu_s += q * (nutp[I - 1, J - 1, K] + nutp[I, J - 1, K] + nutp[I - 1, J, K] + nutp[I, J, K])
                txy_n = mu_n * ((up[I, J + 1, K] - u0) / dy + (vp[I, J + 1, K] - vp[I - 1, J + 1, K]) / dx)
                txy_s = mu_s * ((u0 - up[I, J - 1, K]) / dy + (vp[I, J, K] - vp[I - 1, J, K]) / dx)
                mu_t = 0.25 * (mup[I - 1, J, K] + mup[I, J, K] + mup[I - 1, J, K + 1] + mup[I, J, K + 1])
                mu_t += q * (nutp[I - 1, J, K] + nutp[I, J, K] + nutp[I - 1, J, K + 1] + nutp[I, J, K + 1])
                mu_b = 0.25 * (mup[I - 1, J, K - 1] + mup[I, J, K - 1] + mup[I - 1, J, K] + mup[I, J, K])
                mu_b += q * (nutp[I - 1, J, K - 1] + nutp[I, J, K - 1] + nutp[I - 1, J, K] + nutp[I, J, K])
                txz_t = mu_t * ((up[I, J, K + 1] - u0) / dz + (wp[I, J, K + 1] - wp[I - 1, J, K + 1]) / dx)
                txz_b = mu_b * ((u0 - up[I, J, K - 1]) / dz + (wp[I, J, K] - wp[I - 1, J, K]) / dx)
                viscous = ((txx_e - txx_w) / dx + (txy_n - txy_s) / dy + (txz_t - txz_b) / dz) / rho_face
                pressure = (pp[I, J, K] - pp[I - 1, J, K]) / (dx * rho_face)
                out[i, j, k] = -advection + viscous + body_x - pressure


@njit(cache=True, parallel=True)
def smagorinsky_viscosity(up, vp, wp, dx, dy, dz, length_squared, out):
    """Smagorinsky sub-grid viscosity ``nu_t = (C_s Delta)^2 sqrt(2 S_ij S_ij)`` at cell centres.

    Parameters
    ----------
    up, vp, wp : padded face velocities (m/s)
    dx, dy, dz : float
        Cell sizes (m).
    length_squared : float
        ``(C_s Delta)^2`` (m2).
    out : (nx, ny, nz) array
        nu_t (m2/s).

    Notes
    -----
    Diagonal rates from the two faces of the cell; the shear rates are evaluated on the
    four cell edges of each plane and their squares averaged to the centre.
    """
    nx, ny, nz = out.shape
    for i in prange(nx):
        I = i + 2
        for j in range(ny):
            J = j + 2
            for k in range(nz):
                K = k + 2
                s11 = (up[I + 1, J, K] - up[I, J, K]) / dx
                s22 = (vp[I, J + 1, K] - vp[I, J, K]) / dy
                s33 = (wp[I, J, K + 1] - wp[I, J, K]) / dz
                s12sq = 0.0
                s13sq = 0.0
                s23sq = 0.0
                for a in range(2):
                    for b in range(2):
                        # xy-edge at x-face I+a, y-face J+b
                        s12 = 0.5 * (
                            (up[I + a, J + b, K] - up[I + a, J + b - 1, K]) / dy
                            + (vp[I + a, J + b, K] - vp[I + a - 1, J + b, K]) / dx
                        )
                        s12sq += 0.25 * s12 * s12
                        s13 = 0.5 * (
                            (up[I + a, J, K + b] - up[I + a, J, K + b - 1]) / dz
                            + (wp[I + a, J, K + b] - wp[I + a - 1, J, K + b]) / dx
                        )
                        s13sq += 0.25 * s13 * s13
                        s23 = 0.5 * (
                            (vp[I, J + a, K + b] - vp[I, J + a, K + b - 1]) / dz
                            + (wp[I, J + a, K + b] - wp[I, J + a - 1, K + b]) / dy
                        )
                        s23sq += 0.25 * s23 * s23
                norm = 2.0 * (s11 * s11 + s22 * s22 + s33 * s33 + 2.0 * (s12sq + s13sq + s23sq))
                out[i, j, k] = length_squared * np.sqrt(norm)


@njit(cache=True, parallel=True)
def _face_fluxes(ap, u, v, w, limiter, low_x, low_y, low_z, anti_x, anti_y, anti_z, interior):
    """Low-order (upwind) and antidiffusive (limited high order minus upwind) face fluxes (m/s)."""
    nx, ny, nz = ap.shape[0] - 4, ap.shape[1] - 4, ap.shape[2] - 4
    for i in prange(nx + 1):
        for j in range(ny):
            for k in range(nz):
                I, J, K = i + 2, j + 2, k + 2
                vel = u[i, j, k]
                up_value = ap[I - 1, J, K] if vel >= 0.0 else ap[I, J, K]
                high = _upwinded(ap[I - 2, J, K], ap[I - 1, J, K], ap[I, J, K], ap[I + 1, J, K], vel, limiter)
                low_x[i, j, k] = vel * up_value
                anti_x[i, j, k] = vel * (high - up_value) if (interior[0] or 0 < i < nx) else 0.0
    for i in prange(nx):
        for j in range(ny + 1):
            for k in range(nz):
                I, J, K = i + 2, j + 2, k + 2
                vel = v[i, j, k]
                up_value = ap[I, J - 1, K] if vel >= 0.0 else ap[I, J, K]
                high = _upwinded(ap[I, J - 2, K], ap[I, J - 1, K], ap[I, J, K], ap[I, J + 1, K], vel, limiter)
                low_y[i, j, k] = vel * up_value
                anti_y[i, j, k] = vel * (high - up_value) if (interior[1] or 0 < j < ny) else 0.0
    for i in prange(nx):
        for j in range(ny):
            for k in range(nz + 1):
                I, J, K = i + 2, j + 2, k + 2
                vel = w[i, j, k]
                up_value = ap[I, J, K - 1] if vel >= 0.0 else ap[I, J, K]
                high = _upwinded(ap[I, J, K - 2], ap[I, J, K - 1], ap[I, J, K], ap[I, J, K + 1], vel, limiter)
                low_z[i, j, k] = vel * up_value
                anti_z[i, j, k] = vel * (high - up_value) if (interior[2] or 0 < k < nz) else 0.0


@njit(cache=True, parallel=True)
def vof_fct_update(ap, u, v, w, dt, dx, dy, dz, limiter, periodic, out, flux_x, flux_y, flux_z):
    """Bounded, conservative volume-fraction transport: flux-corrected transport (Zalesak 1979).

    Parameters
    ----------
    ap : padded water fraction alpha^n (-), ghosts filled by the boundary conditions
    u, v, w : face velocities (m/s), shapes (nx+1, ny, nz), (nx, ny+1, nz), (nx, ny, nz+1)
    dt : float
        Time step (s).
    dx, dy, dz : float
        Cell sizes (m).
    limiter : int
        Limiter of the high-order flux (LIMITER_SUPERBEE is compressive).
    periodic : (3,) int array
        Along a periodic axis the end faces get the antidiffusive flux too.
    out : (nx, ny, nz) array
        alpha^{n+1}.
    flux_x, flux_y, flux_z : face arrays, shapes of ``u, v, w``
        The water volume fluxes of the step (m/s): ``alpha^{n+1} = alpha_td - dt div(F - F_low)``
        with ``F = F_low + C A``; the momentum transport builds its mass fluxes from them.

    Notes
    -----
    ``alpha_td = alpha (1 + dt div u) - dt div(F_low)`` with upwind fluxes (bounded for Courant
    sums <= 1 even where the velocity is not solenoidal, e.g. after the reset in a solid; the
    dilatation term vanishes with div u and is at the pressure tolerance elsewhere);
    antidiffusive fluxes ``A = F_high - F_low`` are scaled face by face by
    ``C = min(R+_receiver, R-_donor)`` so that every cell stays inside the local extrema of
    ``alpha^n`` and ``alpha_td`` clipped to [0, 1]. Every flux leaves one cell and enters the
    next, so the water volume changes only by the boundary fluxes (MULES in OpenFOAM works
    the same way).
    """
    nx, ny, nz = out.shape
    low_x = np.empty((nx + 1, ny, nz))
    low_y = np.empty((nx, ny + 1, nz))
    low_z = np.empty((nx, ny, nz + 1))
    anti_x = np.empty((nx + 1, ny, nz))
    anti_y = np.empty((nx, ny + 1, nz))
    anti_z = np.empty((nx, ny, nz + 1))
    _face_fluxes(ap, u, v, w, limiter, low_x, low_y, low_z, anti_x, anti_y, anti_z, periodic)
    td = np.empty((nx, ny, nz))
    for i in prange(nx):
        for j in range(ny):
            for k in range(nz):
                dilatation = (
                    (u[i + 1, j, k] - u[i, j, k]) / dx
                    + (v[i, j + 1, k] - v[i, j, k]) / dy
                    + (w[i, j, k + 1] - w[i, j, k]) / dz
                )
                td[i, j, k] = ap[i + 2, j + 2, k + 2] * (1.0 + dt * dilatation) - dt * (
                    (low_x[i + 1, j, k] - low_x[i, j, k]) / dx
                    + (low_y[i, j + 1, k] - low_y[i, j, k]) / dy
                    + (low_z[i, j, k + 1] - low_z[i, j, k]) / dz
                )
    r_plus = np.empty((nx, ny, nz))
    r_minus = np.empty((nx, ny, nz))
    for i in prange(nx):
        for j in range(ny):
            for k in range(nz):
                I, J, K = i + 2, j + 2, k + 2
                hi = max(ap[I, J, K], td[i, j, k])
                lo = min(ap[I, J, K], td[i, j, k])
                for di, dj, dk in ((-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1)):
                    a = ap[I + di, J + dj, K + dk]
                    hi = max(hi, a)
                    lo = min(lo, a)
                    ii, jj, kk = i + di, j + dj, k + dk
                    if periodic[0]:
                        ii %= nx
                    if periodic[1]:
                        jj %= ny
                    if periodic[2]:
                        kk %= nz
                    if 0 <= ii < nx and 0 <= jj < ny and 0 <= kk < nz:
                        hi = max(hi, td[ii, jj, kk])
                        lo = min(lo, td[ii, jj, kk])
                hi = min(hi, 1.0)
                lo = max(lo, 0.0)
                into = dt * (
                    max(anti_x[i, j, k], 0.0) / dx
                    - min(anti_x[i + 1, j, k], 0.0) / dx
                    + max(anti_y[i, j, k], 0.0) / dy
                    - min(anti_y[i, j + 1, k], 0.0) / dy
                    + max(anti_z[i, j, k], 0.0) / dz
                    - min(anti_z[i, j, k + 1], 0.0) / dz
                )
                away = dt * (
                    max(anti_x[i + 1, j, k], 0.0) / dx
                    - min(anti_x[i, j, k], 0.0) / dx
                    + max(anti_y[i, j + 1, k], 0.0) / dy
                    - min(anti_y[i, j, k], 0.0) / dy
                    + max(anti_z[i, j, k + 1], 0.0) / dz
                    - min(anti_z[i, j, k], 0.0) / dz
                )
                q_plus = max(hi - td[i, j, k], 0.0)
                q_minus = max(td[i, j, k] - lo, 0.0)
                r_plus[i, j, k] = min(1.0, q_plus / into) if into > 0.0 else 0.0
                r_minus[i, j, k] = min(1.0, q_minus / away) if away > 0.0 else 0.0
    _limit_axis(anti_x, r_plus, r_minus, 0, periodic[0])
    _limit_axis(anti_y, r_plus, r_minus, 1, periodic[1])
    _limit_axis(anti_z, r_plus, r_minus, 2, periodic[2])
    _add_into(low_x, anti_x, flux_x)
    _add_into(low_y, anti_y, flux_y)
    _add_into(low_z, anti_z, flux_z)
    for i in prange(nx):
        for j in range(ny):
            for k in range(nz):
                out[i, j, k] = td[i, j, k] - dt * (
                    (anti_x[i + 1, j, k] - anti_x[i, j, k]) / dx
                    + (anti_y[i, j + 1, k] - anti_y[i, j, k]) / dy
                    + (anti_z[i, j, k + 1] - anti_z[i, j, k]) / dz
                )


@njit(cache=True)
def _add_into(a, b, out):
    """``out = a + b`` for 3-D arrays of one shape."""
    sx, sy, sz = out.shape
    for i in range(sx):
        for j in range(sy):
            for k in range(sz):
                out[i, j, k] = a[i, j, k] + b[i, j, k]


@njit(cache=True)
def _limit_axis(anti, r_plus, r_minus, axis, periodic):
    """Scale the antidiffusive fluxes of one axis in place by Zalesak's face factor."""
    nx, ny, nz = r_plus.shape
    n = (nx, ny, nz)[axis]
    sx, sy, sz = anti.shape
    for i in range(sx):
        for j in range(sy):
            for k in range(sz):
                a = anti[i, j, k]
                if a == 0.0:
                    continue
                face = (i, j, k)[axis]
                lower = face - 1
                upper = face
                if lower < 0 or upper > n - 1:
                    if not periodic:
                        anti[i, j, k] = 0.0
                        continue
                    lower %= n
                    upper %= n
                if axis == 0:
                    il, jl, kl, iu, ju, ku = lower, j, k, upper, j, k
                elif axis == 1:
                    il, jl, kl, iu, ju, ku = i, lower, k, i, upper, k
                else:
                    il, jl, kl, iu, ju, ku = i, j, lower, i, j, upper
                if a > 0.0:
                    c = min(r_plus[iu, ju, ku], r_minus[il, jl, kl])
                else:
                    c = min(r_plus[il, jl, kl], r_minus[iu, ju, ku])
                anti[i, j, k] = c * a
