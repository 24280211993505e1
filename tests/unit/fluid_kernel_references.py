"""Vectorised numpy transcriptions of the numba fluid kernels (:mod:`coupler.native.fluid_kernels`).

They live with the tests, not in the package: they restate the kernels' arithmetic array-wise, so
they catch indexing, threading and staggering slips of the loops. They share the kernels' formulas;
the oracles that do not are in ``tests/unit/test_fluid_oracles.py``.
"""

from __future__ import annotations

import numpy as np

from coupler.native.fluid_kernels import LIMITER_CENTRAL, LIMITER_VAN_LEER


def _limited_reference(q_upup, q_up, q_down, limiter):
    if limiter == LIMITER_CENTRAL:
        return 0.5 * (q_up + q_down)
    delta = q_down - q_up
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(delta != 0.0, (q_up - q_upup) / np.where(delta != 0.0, delta, 1.0), 0.0)
    if limiter == LIMITER_VAN_LEER:
        psi = (r + np.abs(r)) / (1.0 + np.abs(r))
    else:
        psi = np.maximum(0.0, np.maximum(np.minimum(2.0 * r, 1.0), np.minimum(r, 2.0)))
    return q_up + 0.5 * psi * delta


def _upwinded_reference(q_m2, q_m1, q_p1, q_p2, velocity, limiter):
    return np.where(
        velocity >= 0.0,
        _limited_reference(q_m2, q_m1, q_p1, limiter),
        _limited_reference(q_p2, q_p1, q_m1, limiter),
    )


def momentum_tendency_x_reference(
    up, vp, wp, mxp, myp, mzp, pp, rhop, rho_adv_p, mup, nutp, dx, dy, dz, body_x, limiter, mass_form
):
    """Vectorised numpy reference of :func:`momentum_tendency_x` (returns ``out``)."""
    nfx = up.shape[0] - 4
    ny = up.shape[1] - 4
    nz = up.shape[2] - 4

    def U(di, dj, dk):
        return up[2 + di : 2 + di + nfx, 2 + dj : 2 + dj + ny, 2 + dk : 2 + dk + nz]

    def V(di, dj, dk):
        return vp[2 + di : 2 + di + nfx, 2 + dj : 2 + dj + ny, 2 + dk : 2 + dk + nz]

    def W(di, dj, dk):
        return wp[2 + di : 2 + di + nfx, 2 + dj : 2 + dj + ny, 2 + dk : 2 + dk + nz]

    def C(arr, di, dj, dk):
        return arr[2 + di : 2 + di + nfx, 2 + dj : 2 + dj + ny, 2 + dk : 2 + dk + nz]

    def M(arr, di, dj, dk):
        return arr[2 + di : 2 + di + nfx, 2 + dj : 2 + dj + ny, 2 + dk : 2 + dk + nz]

    me = 0.5 * (M(mxp, 0, 0, 0) + M(mxp, 1, 0, 0))
    mw = 0.5 * (M(mxp, -1, 0, 0) + M(mxp, 0, 0, 0))
    fe = me * _upwinded_reference(U(-1, 0, 0), U(0, 0, 0), U(1, 0, 0), U(2, 0, 0), me, limiter)
    fw = mw * _upwinded_reference(U(-2, 0, 0), U(-1, 0, 0), U(0, 0, 0), U(1, 0, 0), mw, limiter)
    mn = 0.5 * (M(myp, -1, 1, 0) + M(myp, 0, 1, 0))
    ms = 0.5 * (M(myp, -1, 0, 0) + M(myp, 0, 0, 0))
    fn = mn * _upwinded_reference(U(0, -1, 0), U(0, 0, 0), U(0, 1, 0), U(0, 2, 0), mn, limiter)
    fs = ms * _upwinded_reference(U(0, -2, 0), U(0, -1, 0), U(0, 0, 0), U(0, 1, 0), ms, limiter)
    mt = 0.5 * (M(mzp, -1, 0, 1) + M(mzp, 0, 0, 1))
    mb = 0.5 * (M(mzp, -1, 0, 0) + M(mzp, 0, 0, 0))
    ft = mt * _upwinded_reference(U(0, 0, -1), U(0, 0, 0), U(0, 0, 1), U(0, 0, 2), mt, limiter)
    fb = mb * _upwinded_reference(U(0, 0, -2), U(0, 0, -1), U(0, 0, 0), U(0, 0, 1), mb, limiter)
    advection = (fe - fw) / dx + (fn - fs) / dy + (ft - fb) / dz
    if mass_form:
        mass_change = (me - mw) / dx + (mn - ms) / dy + (mt - mb) / dz
        rho_adv = 0.5 * (C(rho_adv_p, -1, 0, 0) + C(rho_adv_p, 0, 0, 0))
        advection = (advection - U(0, 0, 0) * mass_change) / rho_adv
    rho_face = 0.5 * (C(rhop, -1, 0, 0) + C(rhop, 0, 0, 0))
    mu = lambda di, dj, dk: C(mup, di, dj, dk) + rho_face * C(nutp, di, dj, dk)  # noqa: E731
    txx_e = 2 * mu(0, 0, 0) * (U(1, 0, 0) - U(0, 0, 0)) / dx
    txx_w = 2 * mu(-1, 0, 0) * (U(0, 0, 0) - U(-1, 0, 0)) / dx
    mu_n = 0.25 * (mu(-1, 0, 0) + mu(0, 0, 0) + mu(-1, 1, 0) + mu(0, 1, 0))
    mu_s = 0.25 * (mu(-1, -1, 0) + mu(0, -1, 0) + mu(-1, 0, 0) + mu(0, 0, 0))
    mu_t = 0.25 * (mu(-1, 0, 0) + mu(0, 0, 0) + mu(-1, 0, 1) + mu(0, 0, 1))
    mu_b = 0.25 * (mu(-1, 0, -1) + mu(0, 0, -1) + mu(-1, 0, 0) + mu(0, 0, 0))
    txy_n = mu_n * ((U(0, 1, 0) - U(0, 0, 0)) / dy + (V(0, 1, 0) - V(-1, 1, 0)) / dx)
    txy_s = mu_s * ((U(0, 0, 0) - U(0, -1, 0)) / dy + (V(0, 0, 0) - V(-1, 0, 0)) / dx)
    txz_t = mu_t * ((U(0, 0, 1) - U(0, 0, 0)) / dz + (W(0, 0, 1) - W(-1, 0, 1)) / dx)
    txz_b = mu_b * ((U(0, 0, 0) - U(0, 0, -1)) / dz + (W(0, 0, 0) - W(-1, 0, 0)) / dx)
    rho_face = 0.5 * (C(rhop, -1, 0, 0) + C(rhop, 0, 0, 0))
    viscous = ((txx_e - txx_w) / dx + (txy_n - txy_s) / dy + (txz_t - txz_b) / dz) / rho_face
    pressure = (C(pp, 0, 0, 0) - C(pp, -1, 0, 0)) / (dx * rho_face)
    return -advection + viscous + body_x - pressure


def smagorinsky_viscosity_reference(up, vp, wp, dx, dy, dz, length_squared):
    """Vectorised numpy reference of :func:`smagorinsky_viscosity`."""
    nx = up.shape[0] - 5
    ny = up.shape[1] - 4
    nz = up.shape[2] - 4
    sl = lambda a, n, d=0: slice(2 + a + d, 2 + a + d + n)  # noqa: E731
    s11 = (up[sl(1, nx), sl(0, ny), sl(0, nz)] - up[sl(0, nx), sl(0, ny), sl(0, nz)]) / dx
    s22 = (vp[sl(0, nx), sl(1, ny), sl(0, nz)] - vp[sl(0, nx), sl(0, ny), sl(0, nz)]) / dy
    s33 = (wp[sl(0, nx), sl(0, ny), sl(1, nz)] - wp[sl(0, nx), sl(0, ny), sl(0, nz)]) / dz
    s12sq = np.zeros((nx, ny, nz))
    s13sq = np.zeros((nx, ny, nz))
    s23sq = np.zeros((nx, ny, nz))
    for a in range(2):
        for b in range(2):
            s12 = 0.5 * (
                (up[sl(a, nx), sl(b, ny), sl(0, nz)] - up[sl(a, nx), sl(b - 1, ny), sl(0, nz)]) / dy
                + (vp[sl(a, nx), sl(b, ny), sl(0, nz)] - vp[sl(a - 1, nx), sl(b, ny), sl(0, nz)]) / dx
            )
            s13 = 0.5 * (
                (up[sl(a, nx), sl(0, ny), sl(b, nz)] - up[sl(a, nx), sl(0, ny), sl(b - 1, nz)]) / dz
                + (wp[sl(a, nx), sl(0, ny), sl(b, nz)] - wp[sl(a - 1, nx), sl(0, ny), sl(b, nz)]) / dx
            )
            s23 = 0.5 * (
                (vp[sl(0, nx), sl(a, ny), sl(b, nz)] - vp[sl(0, nx), sl(a, ny), sl(b - 1, nz)]) / dz
                + (wp[sl(0, nx), sl(a, ny), sl(b, nz)] - wp[sl(0, nx), sl(a - 1, ny), sl(b, nz)]) / dy
            )
            s12sq += 0.25 * s12**2
            s13sq += 0.25 * s13**2
            s23sq += 0.25 * s23**2
    return length_squared * np.sqrt(2.0 * (s11**2 + s22**2 + s33**2 + 2.0 * (s12sq + s13sq + s23sq)))


def vof_fct_update_reference(ap, u, v, w, dt, dx, dy, dz, limiter, periodic):
    """Vectorised numpy reference of :func:`vof_fct_update` (returns alpha^{n+1} and the three
    face fluxes)."""
    nx, ny, nz = ap.shape[0] - 4, ap.shape[1] - 4, ap.shape[2] - 4
    shape = (nx, ny, nz)
    lows, antis = [], []
    for axis, vel in enumerate((u, v, w)):
        def cells(offset, axis=axis):
            sl = [slice(2, 2 + nx), slice(2, 2 + ny), slice(2, 2 + nz)]
            sl[axis] = slice(2 + offset, 2 + offset + shape[axis] + 1)
            return ap[tuple(sl)]

        up_value = np.where(vel >= 0.0, cells(-1), cells(0))
        high = _upwinded_reference(cells(-2), cells(-1), cells(0), cells(1), vel, limiter)
        low = vel * up_value
        anti = vel * (high - up_value)
        if not periodic[axis]:
            edge = [slice(None)] * 3
            edge[axis] = [0, shape[axis]]
            anti[tuple(edge)] = 0.0
        lows.append(low)
        antis.append(anti)
    spacing = (dx, dy, dz)

    def div(fluxes):
        total = np.zeros(shape)
        for axis, f in enumerate(fluxes):
            total += np.diff(f, axis=axis) / spacing[axis]
        return total

    alpha = ap[2:-2, 2:-2, 2:-2]
    td = alpha * (1.0 + dt * div((u, v, w))) - dt * div(lows)
    hi = np.maximum(alpha, td)
    lo = np.minimum(alpha, td)
    for axis in range(3):
        for step in (-1, 1):
            sl = [slice(2, 2 + nx), slice(2, 2 + ny), slice(2, 2 + nz)]
            sl[axis] = slice(2 + step, 2 + step + shape[axis])
            hi = np.maximum(hi, ap[tuple(sl)])
            lo = np.minimum(lo, ap[tuple(sl)])
            if periodic[axis]:
                rolled = np.roll(td, -step, axis=axis)
                hi = np.maximum(hi, rolled)
                lo = np.minimum(lo, rolled)
            else:
                neighbour = np.roll(td, -step, axis=axis)
                valid = np.ones(shape, dtype=bool)
                edge = [slice(None)] * 3
                edge[axis] = shape[axis] - 1 if step > 0 else 0
                valid[tuple(edge)] = False
                hi = np.where(valid, np.maximum(hi, neighbour), hi)
                lo = np.where(valid, np.minimum(lo, neighbour), lo)
    hi = np.minimum(hi, 1.0)
    lo = np.maximum(lo, 0.0)
    into = np.zeros(shape)
    away = np.zeros(shape)
    for axis, anti in enumerate(antis):
        lower = np.take(anti, np.arange(shape[axis]), axis=axis)
        upper = np.take(anti, np.arange(1, shape[axis] + 1), axis=axis)
        into += dt * (np.maximum(lower, 0.0) - np.minimum(upper, 0.0)) / spacing[axis]
        away += dt * (np.maximum(upper, 0.0) - np.minimum(lower, 0.0)) / spacing[axis]
    with np.errstate(divide="ignore", invalid="ignore"):
        r_plus = np.where(into > 0.0, np.minimum(1.0, np.maximum(hi - td, 0.0) / into), 0.0)
        r_minus = np.where(away > 0.0, np.minimum(1.0, np.maximum(td - lo, 0.0) / away), 0.0)
    limited = []
    for axis, anti in enumerate(antis):
        n = shape[axis]
        idx_lower = (np.arange(n + 1) - 1) % n
        idx_upper = np.arange(n + 1) % n
        rp_l = np.take(r_plus, idx_lower, axis=axis)
        rp_u = np.take(r_plus, idx_upper, axis=axis)
        rm_l = np.take(r_minus, idx_lower, axis=axis)
        rm_u = np.take(r_minus, idx_upper, axis=axis)
        c = np.where(anti > 0.0, np.minimum(rp_u, rm_l), np.minimum(rp_l, rm_u))
        limited.append(c * anti)
    fluxes = tuple(low + anti for low, anti in zip(lows, limited, strict=True))
    return td - dt * div(limited), fluxes
