"""Numba kernels of the solid phase: volume fraction of clumps, rigid velocity, force integral.

Pure functions of arrays and scalars (no objects, no constants of physics). Each kernel has a
slow, obviously correct reference in ``tests/unit/test_solid_kernels.py`` (numpy brute force for
the dense kernels), ``tests/unit/test_solid_lattice.py`` and ``tests/unit/test_solid_sparse.py``
(the sparse kernels against the dense ones, bit for bit, and against brute force).

Two families: the first dense, serial kernels (:func:`union_solid_fraction`,
:func:`rigid_velocity_component`, :func:`integrate_component_force`), kept as references, and the
sparse ones the solid phase runs on: :func:`body_boxes` and :func:`body_fractions` (each body's
entries on its box, in parallel over bodies), :func:`merge_body_fractions` (body-order sums and
owners), :func:`merge_bed_fractions`, :func:`splice_contributions` (the cache), and the covered-only
:func:`sparse_rigid_velocity`, :func:`sparse_face_average`, :func:`sparse_solid_reset`,
:func:`sparse_component_force`.

A *location grid* is a regular lattice of sample locations (cell centres or one family of
staggered faces): location ``(i, j, k)`` sits at ``origin + (i, j, k) * spacing`` and owns the
control volume ``spacing[0] * spacing[1] * spacing[2]`` centred on it. ``wrap[a] > 0`` marks a
periodic axis with ``wrap[a]`` distinct locations and period ``wrap[a] * spacing[a]``; along a
periodic face axis the caller copies the first slab to the last.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = [
    "body_boxes",
    "body_fractions",
    "covered_field_reset",
    "integrate_component_force",
    "merge_bed_fractions",
    "merge_body_fractions",
    "overlay_bodies_on_bed",
    "owner_density_and_limit",
    "rigid_velocity_component",
    "sparse_component_force",
    "sparse_face_average",
    "sparse_rigid_velocity",
    "sparse_solid_reset",
    "splice_contributions",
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

    The first, serial, dense implementation; :func:`body_fractions` and
    :func:`merge_body_fractions` compute the same numbers (bit for bit) sparsely and in
    parallel. Kept as their reference (``tests/unit/test_solid_lattice.py``).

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


# --------------------------------------------------------------------------- sparse, per body


@njit(cache=True)
def body_boxes(
    origin: np.ndarray,
    spacing: np.ndarray,
    counts: np.ndarray,
    wrap: np.ndarray,
    sphere_centre: np.ndarray,
    sphere_radius: np.ndarray,
    body_start: np.ndarray,
    bodies: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index box of the locations each body can touch (that of :func:`union_solid_fraction`).

    Parameters
    ----------
    origin, spacing : (3,) float64
        Location grid (m).
    counts, wrap : (3,) int64
        Locations per axis; distinct locations along a periodic axis, 0 otherwise.
    sphere_centre : (S, 3) float64
        Sphere centres grouped by body (m).
    sphere_radius : (S,) float64
        Sphere radii (m).
    body_start : (N + 1,) int64
        Spheres of body ``b`` are ``body_start[b]:body_start[b + 1]``.
    bodies : (K,) int64
        The bodies to box.

    Returns
    -------
    lo, hi : (K, 3) int64
        Inclusive index range per axis (unwrapped along periodic axes).
    size : (K,) int64
        Locations in the box, 0 for a body without spheres or outside the grid.

    Notes
    -----
    The box of the sphere centres +- radius, rounded to the nearest location: a location whose
    control volume holds a sub-sample inside a sphere has its nearest-location index inside it.
    """
    n = bodies.shape[0]
    lo = np.zeros((n, 3), dtype=np.int64)
    hi = np.zeros((n, 3), dtype=np.int64)
    size = np.zeros(n, dtype=np.int64)
    for t in range(n):
        b = bodies[t]
        s0, s1 = body_start[b], body_start[b + 1]
        if s1 <= s0:
            continue
        vol = 1
        for a in range(3):
            cmin = 1e300
            cmax = -1e300
            for s in range(s0, s1):
                cmin = min(cmin, sphere_centre[s, a] - sphere_radius[s])
                cmax = max(cmax, sphere_centre[s, a] + sphere_radius[s])
            la = int(np.floor((cmin - origin[a]) / spacing[a] + 0.5))
            ha = int(np.floor((cmax - origin[a]) / spacing[a] + 0.5))
            if wrap[a] > 0:
                if ha - la + 1 > wrap[a]:
                    ha = la + wrap[a] - 1
            else:
                la = max(la, 0)
                ha = min(ha, counts[a] - 1)
            lo[t, a] = la
            hi[t, a] = ha
            vol *= max(ha - la + 1, 0)
        size[t] = vol
    return lo, hi, size


@njit(cache=True)
def _sample_cell(
    xc: float,
    yc: float,
    zc: float,
    hx: float,
    hy: float,
    hz: float,
    half_diag: float,
    period: np.ndarray,
    sphere_centre: np.ndarray,
    sphere_radius: np.ndarray,
    n_sub: int,
    sub_offset: np.ndarray,
    near: np.ndarray,
    m: int,
    qx: np.ndarray,
    qy: np.ndarray,
    qz: np.ndarray,
    rr2: np.ndarray,
    gap2: np.ndarray,
    with_margin: bool,
) -> tuple[int, float]:
    """Midpoints of one control volume inside the union of the ``m`` near spheres.

    Returns ``(hits, margin)``: the count of the ``n_sub**3`` midpoints inside, and (only
    ``with_margin``, else ``inf``) a lower bound (m) of the distance of any midpoint to any of
    these spheres' surfaces. Each midpoint test is the arithmetic of
    :func:`union_solid_fraction`, ``(dx*dx + dy*dy) + dz*dz <= r*r``, so the count is the same
    integer. A row of midpoints (fixed x and y) is a bit mask ORed over the spheres and counted
    at the end: no branch on the outcome of a test (the mispredicted branches of "inside, stop"
    cost twice the arithmetic near a surface).
    """
    for t in range(m):
        s = near[t]
        r = sphere_radius[s]
        rr2[t] = r * r
        cx, cy, cz = sphere_centre[s, 0], sphere_centre[s, 1], sphere_centre[s, 2]
        for si in range(n_sub):
            # sub_offset[si] = (si + 0.5) / n_sub - 0.5, the dense kernel's expression
            d = _image(xc + hx * sub_offset[si] - cx, period[0])
            qx[t, si] = d * d
            d = _image(yc + hy * sub_offset[si] - cy, period[1])
            qy[t, si] = d * d
            d = _image(zc + hz * sub_offset[si] - cz, period[2])
            qz[t, si] = d * d
    hits = 0
    margin = np.inf
    if n_sub > 62:
        # too many midpoints per row for a bit mask: one by one
        for si in range(n_sub):
            for sj in range(n_sub):
                for sk in range(n_sub):
                    for t in range(m):
                        if qx[t, si] + qy[t, sj] + qz[t, sk] <= rr2[t]:
                            hits += 1
                            break
        return hits, margin
    if not with_margin:
        for si in range(n_sub):
            for sj in range(n_sub):
                # midpoints of the row inside the union: the bits of mask (no data-dependent branch)
                mask = np.int64(0)
                for t in range(m):
                    q = qx[t, si] + qy[t, sj]
                    r2 = rr2[t]
                    for sk in range(n_sub):
                        mask |= np.int64(q + qz[t, sk] <= r2) << sk
                hits += _popcount(mask)
        return hits, margin
    for t in range(m):
        # smallest |d^2 - r^2| of sphere t over the midpoints
        gap2[t] = np.inf
    for si in range(n_sub):
        for sj in range(n_sub):
            mask = np.int64(0)
            for t in range(m):
                q = qx[t, si] + qy[t, sj]
                r2 = rr2[t]
                g = gap2[t]
                for sk in range(n_sub):
                    d2 = q + qz[t, sk]
                    mask |= np.int64(d2 <= r2) << sk
                    g = min(g, abs(d2 - r2))
                gap2[t] = g
            hits += _popcount(mask)
    for t in range(m):
        # |d - r| = |d^2 - r^2| / (d + r), and d < r + 2 h_d for a midpoint of a near sphere
        margin = min(margin, gap2[t] / (2.0 * sphere_radius[near[t]] + 2.0 * half_diag))
    return hits, margin


@njit(cache=True)
def _popcount(x: np.int64) -> int:
    """Number of set bits of a non-negative int64 (SWAR)."""
    x = x - ((x >> 1) & 0x5555555555555555)
    x = (x & 0x3333333333333333) + ((x >> 2) & 0x3333333333333333)
    x = (x + (x >> 4)) & 0x0F0F0F0F0F0F0F0F
    return int((x * 0x0101010101010101) >> 56) & 0xFF


@njit(cache=True)
def _one_body(
    s0: int,
    s1: int,
    lo: np.ndarray,
    hi: np.ndarray,
    origin: np.ndarray,
    spacing: np.ndarray,
    counts: np.ndarray,
    wrap: np.ndarray,
    period: np.ndarray,
    sphere_centre: np.ndarray,
    sphere_radius: np.ndarray,
    n_sub: int,
    base: int,
    out_index: np.ndarray,
    out_fraction: np.ndarray,
    with_margin: bool,
    cap: float,
) -> tuple[int, float]:
    """Entries of one body on its box (see :func:`body_fractions`): ``(count, margin)``.

    Notes
    -----
    A location is decided from its centre first, with squared distances and a relative slack of
    1e-12 that only ever sends a location to the exact test: wholly inside one sphere
    (``d^2 <= (r - h_d)^2``: every midpoint is inside by ``h_d / n_sub`` or more, fraction 1, as
    the dense kernel finds), or out of every sphere's reach ``r + h_d`` (no midpoint inside).
    The spheres in reach are narrowed per slab (``dx^2``) and per row (``dx^2 + dy^2``) of the
    box, so a location tests only the spheres near it.
    """
    hx, hy, hz = spacing[0], spacing[1], spacing[2]
    ny, nz = counts[1], counts[2]
    half_diag = 0.5 * np.sqrt(hx * hx + hy * hy + hz * hz)
    inv_n3 = 1.0 / (n_sub * n_sub * n_sub)
    m_all = s1 - s0
    reach2 = np.empty(m_all)
    inner2 = np.empty(m_all)
    for u in range(m_all):
        r = sphere_radius[s0 + u]
        reach2[u] = (r + half_diag) * (r + half_diag) * (1.0 + 1e-12)
        inner2[u] = (r - half_diag) * (r - half_diag) * (1.0 - 1e-12) if r > half_diag else -1.0
    list_x = np.empty(m_all, dtype=np.int64)
    q_x = np.empty(m_all)
    list_xy = np.empty(m_all, dtype=np.int64)
    q_xy = np.empty(m_all)
    near = np.empty(m_all, dtype=np.int64)
    rr2 = np.empty(m_all)
    gap2 = np.empty(m_all)
    qx = np.empty((m_all, n_sub))
    qy = np.empty((m_all, n_sub))
    qz = np.empty((m_all, n_sub))
    sub_offset = np.empty(n_sub)
    for si in range(n_sub):
        sub_offset[si] = (si + 0.5) / n_sub - 0.5
    count = 0
    margin = cap
    for ii in range(lo[0], hi[0] + 1):
        i = ii % wrap[0] if wrap[0] > 0 else ii
        xc = origin[0] + ii * hx
        n_x = 0
        for u in range(m_all):
            d = _image(xc - sphere_centre[s0 + u, 0], period[0])
            if d * d < reach2[u]:
                list_x[n_x] = u
                q_x[n_x] = d * d
                n_x += 1
        if n_x == 0:
            continue
        for jj in range(lo[1], hi[1] + 1):
            j = jj % wrap[1] if wrap[1] > 0 else jj
            yc = origin[1] + jj * hy
            n_xy = 0
            for v in range(n_x):
                u = list_x[v]
                d = _image(yc - sphere_centre[s0 + u, 1], period[1])
                q = q_x[v] + d * d
                if q < reach2[u]:
                    list_xy[n_xy] = u
                    q_xy[n_xy] = q
                    n_xy += 1
            if n_xy == 0:
                continue
            for kk in range(lo[2], hi[2] + 1):
                k = kk % wrap[2] if wrap[2] > 0 else kk
                zc = origin[2] + kk * hz
                m = 0
                full = False
                for v in range(n_xy):
                    u = list_xy[v]
                    d = _image(zc - sphere_centre[s0 + u, 2], period[2])
                    q = q_xy[v] + d * d
                    if q <= inner2[u]:
                        full = True
                        break
                    if q < reach2[u]:
                        near[m] = s0 + u
                        m += 1
                if full:
                    frac = 1.0
                elif m == 0:
                    continue
                else:
                    hits, gap = _sample_cell(
                        xc, yc, zc, hx, hy, hz, half_diag, period, sphere_centre, sphere_radius, n_sub,
                        sub_offset, near, m, qx, qy, qz, rr2, gap2, with_margin,
                    )  # fmt: skip
                    if gap < margin:
                        margin = gap
                    if hits == 0:
                        continue
                    frac = hits * inv_n3
                out_index[base + count] = (i * ny + j) * nz + k
                out_fraction[base + count] = frac
                count += 1
    return count, margin


@njit(parallel=True, cache=True)
def body_fractions(
    origin: np.ndarray,
    spacing: np.ndarray,
    counts: np.ndarray,
    wrap: np.ndarray,
    sphere_centre: np.ndarray,
    sphere_radius: np.ndarray,
    body_start: np.ndarray,
    bodies: np.ndarray,
    n_sub: int,
    box_lo: np.ndarray,
    box_hi: np.ndarray,
    offset: np.ndarray,
    out_index: np.ndarray,
    out_fraction: np.ndarray,
    out_count: np.ndarray,
    out_margin: np.ndarray,
    with_margin: bool,
) -> None:
    """Each body's solid fraction on the locations of its box, sparse, in parallel over bodies.

    Parameters
    ----------
    origin, spacing, counts, wrap, sphere_centre, sphere_radius, body_start
        As :func:`union_solid_fraction`.
    bodies : (K,) int64
        The bodies to compute.
    n_sub : int
        Sub-samples per axis and control volume.
    box_lo, box_hi : (K, 3) int64
        Their boxes, from :func:`body_boxes`.
    offset : (K,) int64
        Where body ``bodies[t]`` writes in ``out_index``/``out_fraction`` (room for its box).
    out_index : (E,) int64
        Flat (C order) location index of each covered location (written).
    out_fraction : (E,) float64
        The body's fraction there, > 0 (written).
    out_count : (K,) int64
        Entries written per body.
    out_margin : (K,) float64
        With ``with_margin``: a lower bound (m) of the distance between any sub-sample of any
        location and any sphere surface of the body; a rigid move by less leaves every
        sub-sample on its side of every sphere, so the body's entries are unchanged. Capped at
        ``min(spacing) / (2 n_sub)``, the distance of the sub-samples not tested to the spheres
        (outside the box, or decided from the control-volume centre). Valid while half a period
        exceeds the body's reach (minimum images stay the same).
    with_margin : bool
        Compute ``out_margin`` (the sub-sample loop then tests every near sphere).

    Notes
    -----
    Each location appears at most once per body (the box is at most one period wide), so the
    entries of different bodies can be merged in body order by :func:`merge_body_fractions`
    into exactly the sums and owners of :func:`union_solid_fraction`. No two bodies write the
    same entries: no races.
    """
    period = np.zeros(3)
    for a in range(3):
        period[a] = wrap[a] * spacing[a] if wrap[a] > 0 else 0.0
    cap = 0.5 * min(spacing[0], min(spacing[1], spacing[2])) / n_sub
    for t in prange(bodies.shape[0]):
        b = bodies[t]
        s0, s1 = body_start[b], body_start[b + 1]
        count = 0
        margin = cap
        if s1 > s0:
            count, margin = _one_body(
                s0, s1, box_lo[t], box_hi[t], origin, spacing, counts, wrap, period, sphere_centre,
                sphere_radius, n_sub, offset[t], out_index, out_fraction, with_margin, cap,
            )  # fmt: skip
        out_count[t] = count
        out_margin[t] = margin


@njit(cache=True)
def splice_contributions(
    old_offset: np.ndarray,
    old_index: np.ndarray,
    old_fraction: np.ndarray,
    recomputed: np.ndarray,
    new_start: np.ndarray,
    new_count: np.ndarray,
    new_index: np.ndarray,
    new_fraction: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-body entry lists with some bodies replaced, packed in body order.

    Parameters
    ----------
    old_offset : (N + 1,) int64
        Body ``b``'s old entries are ``old_offset[b]:old_offset[b + 1]``.
    old_index, old_fraction : (E,) arrays
        Old entries (flat location index, fraction).
    recomputed : (N,) int64
        ``t`` where body ``b`` was recomputed as task ``t``, -1 where its entries are kept.
    new_start, new_count : (K,) int64
        Task ``t``'s entries are ``new_start[t] : new_start[t] + new_count[t]``.
    new_index, new_fraction : arrays
        The recomputed entries.

    Returns
    -------
    offset, index, fraction
        The packed lists.
    """
    n = recomputed.shape[0]
    offset = np.zeros(n + 1, dtype=np.int64)
    for b in range(n):
        t = recomputed[b]
        c = new_count[t] if t >= 0 else old_offset[b + 1] - old_offset[b]
        offset[b + 1] = offset[b] + c
    index = np.empty(offset[n], dtype=np.int64)
    fraction = np.empty(offset[n])
    for b in range(n):
        t = recomputed[b]
        o = offset[b]
        if t >= 0:
            src = new_start[t]
            for e in range(new_count[t]):
                index[o + e] = new_index[src + e]
                fraction[o + e] = new_fraction[src + e]
        else:
            src = old_offset[b]
            for e in range(old_offset[b + 1] - old_offset[b]):
                index[o + e] = old_index[src + e]
                fraction[o + e] = old_fraction[src + e]
    return offset, index, fraction


@njit(cache=True)
def merge_body_fractions(
    offset: np.ndarray,
    index: np.ndarray,
    fraction: np.ndarray,
    counts: np.ndarray,
    wrap: np.ndarray,
    alpha_work: np.ndarray,
    best_work: np.ndarray,
    owner_work: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sum the bodies' entries in body order: alpha capped at 1, owner = largest share.

    Parameters
    ----------
    offset : (N + 1,) int64
        Body ``b``'s entries are ``offset[b]:offset[b + 1]``.
    index, fraction : (E,) arrays
        Flat location index and the body's fraction there.
    counts, wrap : (3,) int64
        Locations per axis; distinct locations along a periodic axis (0: not periodic).
    alpha_work, best_work : (L,) float64
        Zeros on entry, zeros again on return (work space the caller keeps).
    owner_work : (L,) int64
        -1 on entry, -1 again on return.

    Returns
    -------
    covered : (M,) int64
        Sorted flat indices of the locations with ``alpha > 0``; along a periodic face axis the
        last slab repeats the first (as the dense arrays of :func:`union_solid_fraction` after
        the caller's copy).
    alpha : (M,) float64
        ``min(1, sum_b alpha_b)``, summed in body order (the same float as the dense kernel).
    owner : (M,) int64
        The body with the largest share, the lowest index on a tie (strict ``>`` in body order).
    """
    n = offset.shape[0] - 1
    for b in range(n):
        for e in range(offset[b], offset[b + 1]):
            i = index[e]
            f = fraction[e]
            alpha_work[i] += f
            if f > best_work[i]:
                best_work[i] = f
                owner_work[i] = b
    nx, ny, nz = counts[0], counts[1], counts[2]
    # periodic face axis: the last slab repeats the first
    for a in range(3):
        if wrap[a] > 0 and counts[a] > wrap[a]:
            for p in range(counts[(a + 1) % 3]):
                for q in range(counts[(a + 2) % 3]):
                    idx0 = np.zeros(3, dtype=np.int64)
                    idx0[(a + 1) % 3] = p
                    idx0[(a + 2) % 3] = q
                    first = (idx0[0] * ny + idx0[1]) * nz + idx0[2]
                    idx0[a] = counts[a] - 1
                    last = (idx0[0] * ny + idx0[1]) * nz + idx0[2]
                    alpha_work[last] = alpha_work[first]
                    owner_work[last] = owner_work[first]
    total = nx * ny * nz
    m = 0
    for i in range(total):
        if alpha_work[i] > 0.0:
            m += 1
    covered = np.empty(m, dtype=np.int64)
    alpha = np.empty(m)
    owner = np.empty(m, dtype=np.int64)
    m = 0
    for i in range(total):
        a_i = alpha_work[i]
        if a_i > 0.0:
            covered[m] = i
            alpha[m] = 1.0 if a_i > 1.0 else a_i
            owner[m] = owner_work[i]
            m += 1
            alpha_work[i] = 0.0
            best_work[i] = 0.0
            owner_work[i] = -1
    return covered, alpha, owner


@njit(cache=True)
def merge_bed_fractions(
    grain_index: np.ndarray,
    grain_alpha: np.ndarray,
    grain_owner: np.ndarray,
    bed_index: np.ndarray,
    bed_alpha: np.ndarray,
    bed_owner: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Union of the grains' and the fixed bed's covered locations (both sorted).

    The bed owns a location where its alpha exceeds the grains' (``a_b > 0`` and ``a_b > a_g``);
    alpha is ``min(1, a_g + a_b)``, the rule of ``CoupledModel._solid``.

    Returns
    -------
    index, alpha, owner : (M,) arrays
        Sorted union.
    """
    ng, nb = grain_index.shape[0], bed_index.shape[0]
    index = np.empty(ng + nb, dtype=np.int64)
    alpha = np.empty(ng + nb)
    owner = np.empty(ng + nb, dtype=np.int64)
    g = 0
    k = 0
    m = 0
    while g < ng or k < nb:
        if k >= nb or (g < ng and grain_index[g] < bed_index[k]):
            index[m], alpha[m], owner[m] = grain_index[g], grain_alpha[g], grain_owner[g]
            g += 1
        elif g >= ng or bed_index[k] < grain_index[g]:
            a_b = bed_alpha[k]
            index[m] = bed_index[k]
            alpha[m] = min(1.0, 0.0 + a_b)
            owner[m] = bed_owner if a_b > 0.0 else -1
            k += 1
        else:
            a_g, a_b = grain_alpha[g], bed_alpha[k]
            index[m] = grain_index[g]
            alpha[m] = min(1.0, a_g + a_b)
            owner[m] = bed_owner if (a_b > 0.0 and a_b > a_g) else grain_owner[g]
            g += 1
            k += 1
        m += 1
    return index[:m].copy(), alpha[:m].copy(), owner[:m].copy()


@njit(parallel=True, cache=True)
def sparse_rigid_velocity(
    origin: np.ndarray,
    spacing: np.ndarray,
    period: np.ndarray,
    counts: np.ndarray,
    index: np.ndarray,
    owner: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    omega: np.ndarray,
    component: int,
) -> np.ndarray:
    """One component of ``u_s = v_G + omega x (x - x_G)`` (A.3.61) at covered locations only.

    Parameters
    ----------
    origin, spacing : (3,) float64
        Location grid (m).
    period : (3,) float64
        Period per axis (m), 0 where not periodic.
    counts : (3,) int64
        Locations per axis (to unravel the flat index).
    index, owner : (M,) int64
        Flat location index and owning body (>= 0).
    position, velocity, omega : (N, 3) float64
        Centre of mass (m), its velocity (m/s), angular velocity (rad/s).
    component : int
        0, 1 or 2.

    Returns
    -------
    (M,) float64
        The component (m/s), the same floats as :func:`rigid_velocity_component` there.
    """
    ny, nz = counts[1], counts[2]
    m = index.shape[0]
    out = np.empty(m)
    for e in prange(m):
        idx = index[e]
        b = owner[e]
        i = idx // (ny * nz)
        j = (idx // nz) % ny
        k = idx % nz
        rx = _image(origin[0] + i * spacing[0] - position[b, 0], period[0])
        ry = _image(origin[1] + j * spacing[1] - position[b, 1], period[1])
        rz = _image(origin[2] + k * spacing[2] - position[b, 2], period[2])
        wx, wy, wz = omega[b, 0], omega[b, 1], omega[b, 2]
        if component == 0:
            out[e] = velocity[b, 0] + wy * rz - wz * ry
        elif component == 1:
            out[e] = velocity[b, 1] + wz * rx - wx * rz
        else:
            out[e] = velocity[b, 2] + wx * ry - wy * rx
    return out


@njit(parallel=True, cache=True)
def sparse_face_average(field_ccc: np.ndarray, axis: int, periodic: bool, index: np.ndarray) -> np.ndarray:
    """Mean of a cell-centred field at the faces normal to ``axis`` with flat indices ``index``.

    The faces of :func:`coupler.native.solid.face_average` (boundary faces: the adjacent cell,
    periodic: the mean of the two cells that meet), there only.

    Parameters
    ----------
    field_ccc : (nx, ny, nz) float64
        Cell-centred field.
    axis : int
        Face normal, 0, 1 or 2.
    periodic : bool
        Whether ``axis`` is periodic.
    index : (M,) int64
        Flat (C order) indices into the face array of shape ``field_ccc.shape`` + 1 along ``axis``.

    Returns
    -------
    (M,) float64
        ``0.5 * (field[lower cell] + field[upper cell])``.
    """
    n = field_ccc.shape[axis]
    fshape = np.array(field_ccc.shape)
    fshape[axis] += 1
    fy, fz = fshape[1], fshape[2]
    m = index.shape[0]
    out = np.empty(m)
    for e in prange(m):
        idx = index[e]
        i = idx // (fy * fz)
        j = (idx // fz) % fy
        k = idx % fz
        f = i if axis == 0 else (j if axis == 1 else k)
        lo = f - 1
        hi = f
        if periodic:
            lo = lo % n
            hi = hi % n
        else:
            lo = max(lo, 0)
            hi = min(hi, n - 1)
        if axis == 0:
            a, b = field_ccc[lo, j, k], field_ccc[hi, j, k]
        elif axis == 1:
            a, b = field_ccc[i, lo, k], field_ccc[i, hi, k]
        else:
            a, b = field_ccc[i, j, lo], field_ccc[i, j, hi]
        out[e] = 0.5 * (a + b)
    return out


@njit(parallel=True, cache=True)
def covered_field_reset(
    u: np.ndarray,
    index: np.ndarray,
    alpha: np.ndarray,
    u_s: np.ndarray,
    rho_s: np.ndarray,
    rho_f: np.ndarray,
    limit: np.ndarray,
    before: np.ndarray,
) -> None:
    """The reset of Eq. (A.3.70) (or its limit) at the covered locations of per-location fields.

    Parameters
    ----------
    u : (L,) float64
        One velocity component, flat (m/s); reset in place at ``index``.
    index : (M,) int64
        The covered locations (flat, distinct): where ``alpha > 0``.
    alpha, u_s, rho_s, rho_f, limit : (L,) float64
        Flat per-location fields: solid fraction, rigid velocity of the owner (m/s), density of
        the owner (kg/m3), local fluid density (kg/m3) and the limit flag (> 0.5: ``u = u_s``).
    before : (M,) float64
        Written: ``u`` at ``index`` before the reset (m/s).

    Notes
    -----
    The fields are those the fluid participant is handed (``solid_fraction``, ``solid_velocity``,
    ``solid_density``, ``solid_limit``); :func:`sparse_solid_reset` does the same from owners. The
    blend ``(m_s u_s + m_f u) / (m_s + m_f)``, ``m_s = rho_s alpha``, ``m_f = rho_f (1 - alpha)``,
    in the order of :func:`coupler.native.solid.blend_solid_velocity`: the same floats.
    """
    for e in prange(index.shape[0]):
        i = index[e]
        before[e] = u[i]
        if limit[i] > 0.5:
            u[i] = u_s[i]
        else:
            a = alpha[i]
            m_s = rho_s[i] * a
            m_f = rho_f[i] * (1.0 - a)
            u[i] = (m_s * u_s[i] + m_f * u[i]) / (m_s + m_f)


@njit(parallel=True, cache=True)
def sparse_solid_reset(
    u: np.ndarray,
    index: np.ndarray,
    alpha: np.ndarray,
    owner: np.ndarray,
    u_s: np.ndarray,
    rho_f: np.ndarray,
    owner_density: np.ndarray,
    owner_limit: np.ndarray,
) -> None:
    """The reset of the velocity at covered locations (limit, or the blend of Eq. (A.3.70)).

    Parameters
    ----------
    u : (L,) float64
        One velocity component, flat (m/s); reset in place at ``index``.
    index, owner : (M,) int64
        Covered locations (flat, distinct) and their owner (>= 0).
    alpha : (M,) float64
        Solid fraction there.
    u_s : (M,) float64
        Rigid velocity of the owner there (m/s).
    rho_f : (M,) float64
        Local fluid density (kg/m3).
    owner_density : (K,) float64
        Density of each owner (kg/m3).
    owner_limit : (K,) bool
        Owners with the limit reset ``u = u_s``; the others blend
        ``u = (rho_s alpha u_s + rho_f (1 - alpha) u) / (rho_s alpha + rho_f (1 - alpha))``.
    """
    for e in prange(index.shape[0]):
        i = index[e]
        b = owner[e]
        if owner_limit[b]:
            u[i] = u_s[e]
        else:
            a = alpha[e]
            m_s = owner_density[b] * a
            m_f = rho_f[e] * (1.0 - a)
            u[i] = (m_s * u_s[e] + m_f * u[i]) / (m_s + m_f)


@njit(cache=True)
def sparse_component_force(
    origin: np.ndarray,
    spacing: np.ndarray,
    period: np.ndarray,
    counts: np.ndarray,
    skip_axis: int,
    skip_from: int,
    index: np.ndarray,
    weight: np.ndarray,
    owner: np.ndarray,
    force_density: np.ndarray,
    position: np.ndarray,
    component: int,
    force: np.ndarray,
    torque: np.ndarray,
) -> None:
    """One component's share of the force and torque per body, over covered locations only.

    Parameters
    ----------
    origin, spacing, period : (3,) float64
        Location grid and periods (m).
    counts : (3,) int64
        Locations per axis.
    skip_axis, skip_from : int
        Locations whose index along ``skip_axis`` is ``>= skip_from`` are left out (the duplicate
        last face of a periodic axis); ``skip_axis = -1``: none.
    index, owner : (M,) int64
        Covered locations, sorted, and their owner (``-1`` or ``>= len(force)``: not summed).
    weight : (M,) float64
        ``alpha`` (the A.3.43 integral) or 1.
    force_density : (M,) float64
        Component ``component`` of the force density at the locations (N/m3).
    position : (N, 3) float64
        Centres of mass (m).
    component : int
        0, 1 or 2.
    force, torque : (N, 3) float64
        Accumulated in place, in the order of ``index`` (C order: the sums of
        :func:`integrate_component_force`, bit for bit).
    """
    ny, nz = counts[1], counts[2]
    vol = spacing[0] * spacing[1] * spacing[2]
    n_owner = force.shape[0]
    for e in range(index.shape[0]):
        b = owner[e]
        if b < 0 or b >= n_owner:
            continue
        idx = index[e]
        i = idx // (ny * nz)
        j = (idx // nz) % ny
        k = idx % nz
        if skip_axis == 0 and i >= skip_from:
            continue
        if skip_axis == 1 and j >= skip_from:
            continue
        if skip_axis == 2 and k >= skip_from:
            continue
        fv = weight[e] * force_density[e] * vol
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


@njit(cache=True)
def overlay_bodies_on_bed(
    index: np.ndarray,
    alpha_bodies: np.ndarray,
    owner_bodies: np.ndarray,
    bed_alpha: np.ndarray,
    n_bodies: int,
    alpha_out: np.ndarray,
    owner_out: np.ndarray,
) -> None:
    """The bodies' sparse entries laid over the fixed bed, in place (flat arrays).

    ``alpha_out`` and ``owner_out`` hold the bed alone on entry (``min(1, alpha_bed)``, owner
    ``n_bodies`` where ``alpha_bed > 0``, else 0 and -1). At each covered location ``index[i]``
    of the bodies: ``alpha = min(1, alpha_bodies + alpha_bed)``, and the owner is the bed where
    its share is positive and larger than the bodies', else the bodies' owner. That is the dense
    merge of :meth:`coupler.coupling.solid_map.SolidMap.update` (bit for bit: elsewhere the bodies'
    fraction is 0 and ``0 + a = a``), visiting only the covered locations.
    """
    for i in range(index.shape[0]):
        at = index[i]
        a = alpha_bodies[i]
        b = bed_alpha[at]
        alpha_out[at] = min(1.0, a + b)
        owner_out[at] = n_bodies if (b > 0.0 and b > a) else owner_bodies[i]


@njit(cache=True)
def owner_density_and_limit(
    alpha: np.ndarray,
    owner: np.ndarray,
    owner_density: np.ndarray,
    limit_owner: np.ndarray,
    density_out: np.ndarray,
    limit_out: np.ndarray,
) -> None:
    """Per location (flat arrays, in place): the owner's density (kg/m3, 0 where none) and 1.0
    where the location is covered (``alpha > 0``) by an owner reset with the limit, else 0.0.

    ``owner_density`` and ``limit_owner`` have one entry per body plus the bed's (last).
    """
    for i in range(owner.shape[0]):
        o = owner[i]
        if o < 0:
            density_out[i] = 0.0
            limit_out[i] = 0.0
        else:
            density_out[i] = owner_density[o]
            limit_out[i] = 1.0 if (alpha[i] > 0.0 and limit_owner[o]) else 0.0
