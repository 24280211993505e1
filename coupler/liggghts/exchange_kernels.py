"""numba kernels of the per-body exchange with LIGGGHTS: orientation, angular velocity, spheres.

Pure functions of arrays (numpy and numba only). Their references are the numpy
functions :func:`coupler.liggghts.library.quaternion_from_axes`,
:func:`coupler.liggghts.library.omega_from_angular_momentum` and
:func:`coupler.liggghts.run.sphere_centres`; ``tests/unit/test_liggghts_exchange.py``
holds them together.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["omega_from_axes", "quaternions_from_axes", "spheres_from_axes"]


@njit(cache=True)
def quaternions_from_axes(ex, ey, ez, out):  # noqa: ANN001, ANN201
    """Unit quaternions (w, x, y, z), w >= 0, of the rotations R = [ex ey ez] (columns).

    Parameters
    ----------
    ex, ey, ez : (N, 3) float64
        Body axes in the world frame (columns of the body-to-world rotation).
    out : (N, 4) float64
        Written.

    Notes
    -----
    Shepperd's method: the branch of the largest of tr R, R_00, R_11, R_22 divides by the
    largest quaternion component, s = 4 |q_k|.
    """
    for b in range(ex.shape[0]):
        r00, r10, r20 = ex[b, 0], ex[b, 1], ex[b, 2]
        r01, r11, r21 = ey[b, 0], ey[b, 1], ey[b, 2]
        r02, r12, r22 = ez[b, 0], ez[b, 1], ez[b, 2]
        t = r00 + r11 + r22
        k = 0
        best = t
        if r00 > best:
            k, best = 1, r00
        if r11 > best:
            k, best = 2, r11
        if r22 > best:
            k = 3
        if k == 0:
            s = 2.0 * np.sqrt(1.0 + t)
            w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
        elif k == 1:
            s = 2.0 * np.sqrt(1.0 + 2.0 * r00 - t)
            w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
        elif k == 2:
            s = 2.0 * np.sqrt(1.0 + 2.0 * r11 - t)
            w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
        else:
            s = 2.0 * np.sqrt(1.0 + 2.0 * r22 - t)
            w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
        norm = np.sqrt(w * w + x * x + y * y + z * z)
        if w < 0.0:
            norm = -norm
        out[b, 0] = w / norm
        out[b, 1] = x / norm
        out[b, 2] = y / norm
        out[b, 3] = z / norm


@njit(cache=True)
def omega_from_axes(angmom, ex, ey, ez, inertia, out):  # noqa: ANN001, ANN201
    """World angular velocity omega = sum_k (L . e_k / I_k) e_k (rad/s); a zero moment gives 0.

    Parameters
    ----------
    angmom : (N, 3) float64
        World angular momentum (kg m2/s).
    ex, ey, ez : (N, 3) float64
        Principal axes in the world frame.
    inertia : (N, 3) float64
        Principal moments (kg m2) along ex, ey, ez.
    out : (N, 3) float64
        Written.
    """
    for b in range(angmom.shape[0]):
        for c in range(3):
            out[b, c] = 0.0
        for k in range(3):
            if k == 0:
                e = ex
            elif k == 1:
                e = ey
            else:
                e = ez
            moment = inertia[b, k]
            if moment <= 0.0:
                continue
            p = (angmom[b, 0] * e[b, 0] + angmom[b, 1] * e[b, 1] + angmom[b, 2] * e[b, 2]) / moment
            for c in range(3):
                out[b, c] += p * e[b, c]


@njit(cache=True)
def spheres_from_axes(xcm, ex, ey, ez, sphere_body, offset, lower, length, periodic, out):  # noqa: ANN001, ANN201
    """Sphere centres r_i = r_G + R r_i* with R = [ex ey ez], wrapped on periodic axes (m).

    Parameters
    ----------
    xcm : (N, 3) float64
        Centres of mass (m).
    ex, ey, ez : (N, 3) float64
        Body axes in the world frame (the columns of R(q)).
    sphere_body : (S,) int64
        Body of each sphere.
    offset : (S, 3) float64
        Body-frame sphere offsets r_i* (m).
    lower, length : (3,) float64
        Box origin and edge lengths (m).
    periodic : (3,) bool
        Periodic axes: centres are wrapped into [lower, lower + length).
    out : (S, 3) float64
        Written.
    """
    for s in range(sphere_body.shape[0]):
        b = sphere_body[s]
        for c in range(3):
            x = xcm[b, c] + offset[s, 0] * ex[b, c] + offset[s, 1] * ey[b, c] + offset[s, 2] * ez[b, c]
            if periodic[c]:
                x = lower[c] + (x - lower[c]) - length[c] * np.floor((x - lower[c]) / length[c])
            out[s, c] = x
