"""numba kernels of the per-body exchange with LIGGGHTS: orientation, angular velocity, spheres,
and the worker's side of a coupling step (the third body axis, the half kick of a load change).

Pure functions of arrays (numpy and numba only). Their references are the numpy
functions :func:`coupler.liggghts.library.quaternion_from_axes`,
:func:`coupler.liggghts.library.omega_from_angular_momentum` and
:func:`coupler.liggghts.run.sphere_centres`, ``np.cross`` and the numpy form of the kick in
``tests/unit/test_liggghts_exchange.py``, which holds them together.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["load_change_kick", "omega_from_axes", "quaternions_from_axes", "spheres_from_axes", "third_axis"]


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


@njit(cache=True)
def third_axis(ex, ey, ez):  # noqa: ANN001, ANN201
    """``ez = ex x ey`` per body, in place: the third axis of a right-handed orthonormal frame.

    Parameters
    ----------
    ex, ey : (N, 3) float64
        The first two body axes in the world frame.
    ez : (N, 3) float64
        Written (it may not alias ``ex`` or ``ey``).

    Notes
    -----
    The same floats as ``np.cross(ex, ey)`` (each component one difference of two products),
    without its temporaries (about 30 us for 1000 bodies on this machine against 1 us).
    """
    for i in range(ex.shape[0]):
        ez[i, 0] = ex[i, 1] * ey[i, 2] - ex[i, 2] * ey[i, 1]
        ez[i, 1] = ex[i, 2] * ey[i, 0] - ex[i, 0] * ey[i, 2]
        ez[i, 2] = ex[i, 0] * ey[i, 1] - ex[i, 1] * ey[i, 0]


@njit(cache=True)
def load_change_kick(force, torque, held_force, held_torque, mass, half_dt, vcm, angmom,  # noqa: ANN001, ANN201
                     kick_v, kick_l):
    """The half kick of a change of the held fluid load, applied to ``vcm`` and ``angmom`` in place.

    Parameters
    ----------
    force, torque : (N, 3) float64
        The new fluid force (N) and torque (N m).
    held_force, held_torque : (N, 3) float64
        The load held so far; overwritten with the new one.
    mass : (N,) float64
        Body masses (kg).
    half_dt : float
        Half the DEM step (s).
    vcm, angmom : (N, 3) float64
        Centre-of-mass velocity (m/s) and angular momentum (kg m2/s), kicked in place.
    kick_v, kick_l : (N, 3) float64
        Written: the kicks added, ``half_dt (F - F_held) / m`` and ``half_dt (T - T_held)``.

    Notes
    -----
    The first half kick of LIGGGHTS's velocity Verlet step uses the force of the last force
    evaluation, so a load set now enters the coming step whole only with this kick added
    (:meth:`coupler.liggghts.library.LiggghtsLibrary.set_fluid_loads`). Floats as numpy's
    ``half_dt * (F - F_held) / m[:, None]``.
    """
    for i in range(force.shape[0]):
        for k in range(3):
            dv = half_dt * (force[i, k] - held_force[i, k]) / mass[i]
            dl = half_dt * (torque[i, k] - held_torque[i, k])
            kick_v[i, k] = dv
            kick_l[i, k] = dl
            vcm[i, k] += dv
            angmom[i, k] += dl
            held_force[i, k] = force[i, k]
            held_torque[i, k] = torque[i, k]
