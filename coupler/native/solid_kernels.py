"""Numba kernels of the solid phase: volume fraction of clumps, rigid velocity, force integral.

Pure functions of arrays and scalars (no objects, no constants of physics). Each kernel has a
slow, obviously correct reference in ``tests/unit/test_solid_kernels.py``.

A *location grid* is a regular lattice of sample locations (cell centres or one family of
staggered faces): location ``(i, j, k)`` sits at ``origin + (i, j, k) * spacing`` and owns the
control volume ``spacing[0] * spacing[1] * spacing[2]`` centred on it. ``wrap[a] > 0`` marks a
periodic axis with ``wrap[a]`` distinct locations and period ``wrap[a] * spacing[a]``; along a
periodic face axis the caller copies the first slab to the last.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "integrate_component_force",
    "rigid_velocity_component",
    "union_solid_fraction",
]


@njit(cache=True)
def _image(d: float, period: float) -> float:
    """Minimum-image separation along one axis (``period <= 0``: not periodic)."""
    if period > 0.0:
        d -= period * np.floor(d / period + 0.5)
    return d


@njit(cache=True)
def union_solid_fraction(
    origin: np.ndarray,
    spacing: np.ndarray,
    counts: np.ndarray,
    wrap: np.ndarray,
    sphere_centre: np.ndarray,
    sphere_radius: np.ndarray,
    body_start: np.ndarray,
    n_sub: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Solid fraction of a union of sphere clumps on a location grid, by sub-cell sampling.

    Parameters
    ----------
    origin : (3,) float64
        Position of location (0, 0, 0) (m).
    spacing : (3,) float64
        Control-volume edge lengths (m).
    counts : (3,) int64
        Number of locations per axis.
    wrap : (3,) int64
        Distinct locations along a periodic axis (its period is ``wrap * spacing``), 0 otherwise.
    sphere_centre : (S, 3) float64
        Sphere centres, grouped by body (m).
    sphere_radius : (S,) float64
        Sphere radii (m).
    body_start : (N + 1,) int64
        Spheres of body ``b`` are ``body_start[b]:body_start[b + 1]``.
    n_sub : int
        Sub-samples per axis and control volume (``n_sub**3`` midpoints).

    Returns
    -------
    alpha : (nx, ny, nz) float64
        Solid fraction, the sum over bodies capped at 1. Within one body a point inside several
        spheres counts once (union).
    owner : (nx, ny, nz) int64
        Body with the largest fraction in the control volume, -1 where ``alpha == 0``.

    Notes
    -----
    Each body's fraction is the midpoint rule on the indicator of its union,
    ``alpha_b = (1/n^3) sum_s 1[x_s in body]``; control volumes wholly inside one sphere or
    wholly outside all of a body's spheres are decided without sampling. The error per
    partially covered control volume is of order the surface area crossing it times
    ``spacing / n_sub``, and cancels on average over a smooth surface (test in
    ``tests/unit/test_solid_fraction.py``).
    """
    nx, ny, nz = counts[0], counts[1], counts[2]
    alpha = np.zeros((nx, ny, nz))
    best = np.zeros((nx, ny, nz))
    owner = -np.ones((nx, ny, nz), dtype=np.int64)
    period = np.zeros(3)
    for a in range(3):
        period[a] = wrap[a] * spacing[a] if wrap[a] > 0 else 0.0
    n_body = body_start.shape[0] - 1
    inv_n3 = 1.0 / (n_sub * n_sub * n_sub)
    hx, hy, hz = spacing[0], spacing[1], spacing[2]
    half_diag = 0.5 * np.sqrt(hx * hx + hy * hy + hz * hz)
    lo = np.zeros(3, dtype=np.int64)
    hi = np.zeros(3, dtype=np.int64)
    for b in range(n_body):
        s0, s1 = body_start[b], body_start[b + 1]
        if s1 <= s0:
            continue
        # index range of the body's bounding box (half a control volume of margin)
        for a in range(3):
            cmin = 1e300
            cmax = -1e300
            for s in range(s0, s1):
                cmin = min(cmin, sphere_centre[s, a] - sphere_radius[s])
                cmax = max(cmax, sphere_centre[s, a] + sphere_radius[s])
            lo[a] = int(np.floor((cmin - origin[a]) / spacing[a] + 0.5))
            hi[a] = int(np.floor((cmax - origin[a]) / spacing[a] + 0.5))
            if wrap[a] > 0:
                if hi[a] - lo[a] + 1 > wrap[a]:
                    hi[a] = lo[a] + wrap[a] - 1
            else:
                lo[a] = max(lo[a], 0)
                hi[a] = min(hi[a], counts[a] - 1)
        for ii in range(lo[0], hi[0] + 1):
            i = ii % wrap[0] if wrap[0] > 0 else ii
            xc = origin[0] + ii * hx
            for jj in range(lo[1], hi[1] + 1):
                j = jj % wrap[1] if wrap[1] > 0 else jj
                yc = origin[1] + jj * hy
                for kk in range(lo[2], hi[2] + 1):
                    k = kk % wrap[2] if wrap[2] > 0 else kk
                    zc = origin[2] + kk * hz
                    # quick decisions from the control-volume centre
                    inside_one = False
                    near_any = False
                    for s in range(s0, s1):
                        dx = _image(xc - sphere_centre[s, 0], period[0])
                        dy = _image(yc - sphere_centre[s, 1], period[1])
                        dz = _image(zc - sphere_centre[s, 2], period[2])
                        dist = np.sqrt(dx * dx + dy * dy + dz * dz)
                        r = sphere_radius[s]
                        if dist + half_diag <= r:
                            inside_one = True
                            break
                        if dist - half_diag < r:
                            near_any = True
                    if inside_one:
                        frac = 1.0
                    elif not near_any:
                        continue
                    else:
                        hits = 0
                        for si in range(n_sub):
                            px = xc + hx * ((si + 0.5) / n_sub - 0.5)
                            for sj in range(n_sub):
                                py = yc + hy * ((sj + 0.5) / n_sub - 0.5)
                                for sk in range(n_sub):
                                    pz = zc + hz * ((sk + 0.5) / n_sub - 0.5)
                                    for s in range(s0, s1):
                                        dx = _image(px - sphere_centre[s, 0], period[0])
                                        dy = _image(py - sphere_centre[s, 1], period[1])
                                        dz = _image(pz - sphere_centre[s, 2], period[2])
                                        r = sphere_radius[s]
                                        if dx * dx + dy * dy + dz * dz <= r * r:
                                            hits += 1
                                            break
                        frac = hits * inv_n3
                    if frac <= 0.0:
                        continue
                    alpha[i, j, k] += frac
                    if frac > best[i, j, k]:
                        best[i, j, k] = frac
                        owner[i, j, k] = b
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if alpha[i, j, k] > 1.0:
                    alpha[i, j, k] = 1.0
    return alpha, owner


@njit(cache=True)
def rigid_velocity_component(
    origin: np.ndarray,
    spacing: np.ndarray,
    period: np.ndarray,
    owner: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    omega: np.ndarray,
    component: int,
) -> np.ndarray:
    """One component of the rigid velocity ``u_s = v_G + omega x (x - x_G)`` (A.3.61).

    Parameters
    ----------
    origin, spacing : (3,) float64
        Location grid (m).
    period : (3,) float64
        Period per axis (m), 0 where not periodic (minimum image of ``x - x_G``).
    owner : (nx, ny, nz) int64
        Owning body per location, -1 for none.
    position, velocity, omega : (N, 3) float64
        Centre of mass (m), its velocity (m/s), angular velocity in the world frame (rad/s).
    component : int
        0, 1 or 2 (x, y, z).

    Returns
    -------
    (nx, ny, nz) float64
        ``u_s`` component (m/s) at owned locations, 0 elsewhere.
    """
    nx, ny, nz = owner.shape
    out = np.zeros((nx, ny, nz))
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                b = owner[i, j, k]
                if b < 0:
                    continue
                rx = _image(origin[0] + i * spacing[0] - position[b, 0], period[0])
                ry = _image(origin[1] + j * spacing[1] - position[b, 1], period[1])
                rz = _image(origin[2] + k * spacing[2] - position[b, 2], period[2])
                wx, wy, wz = omega[b, 0], omega[b, 1], omega[b, 2]
                if component == 0:
                    out[i, j, k] = velocity[b, 0] + wy * rz - wz * ry
                elif component == 1:
                    out[i, j, k] = velocity[b, 1] + wz * rx - wx * rz
                else:
                    out[i, j, k] = velocity[b, 2] + wx * ry - wy * rx
    return out


@njit(cache=True)
def integrate_component_force(
    origin: np.ndarray,
    spacing: np.ndarray,
    period: np.ndarray,
    alpha: np.ndarray,
    owner: np.ndarray,
    force_density: np.ndarray,
    position: np.ndarray,
    component: int,
    force: np.ndarray,
    torque: np.ndarray,
) -> None:
    """Add one component's share of the fluid force and torque on each body (A.3.43, A.3.56).

    Parameters
    ----------
    origin, spacing : (3,) float64
        Location grid of this component (m).
    period : (3,) float64
        Period per axis (m), 0 where not periodic.
    alpha : (nx, ny, nz) float64
        Solid fraction at the locations.
    owner : (nx, ny, nz) int64
        Owning body, -1 for none.
    force_density : (nx, ny, nz) float64
        Component ``component`` of ``f = -grad P + div(2 mu S)`` at the locations (N/m3).
    position : (N, 3) float64
        Centres of mass (m).
    component : int
        0, 1 or 2.
    force, torque : (N, 3) float64
        Accumulated in place: ``F_b += sum alpha f V e_c``, ``N_b += sum alpha (x - x_G) x f e_c V``.
    """
    nx, ny, nz = owner.shape
    vol = spacing[0] * spacing[1] * spacing[2]
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                b = owner[i, j, k]
                if b < 0:
                    continue
                fv = alpha[i, j, k] * force_density[i, j, k] * vol
                rx = _image(origin[0] + i * spacing[0] - position[b, 0], period[0])
                ry = _image(origin[1] + j * spacing[1] - position[b, 1], period[1])
                rz = _image(origin[2] + k * spacing[2] - position[b, 2], period[2])
                force[b, component] += fv
                if component == 0:
                    torque[b, 1] += rz * fv
                    torque[b, 2] -= ry * fv
                elif component == 1:
                    torque[b, 2] += rx * fv
                    torque[b, 0] -= rz * fv
                else:
                    torque[b, 0] += ry * fv
                    torque[b, 1] -= rx * fv
