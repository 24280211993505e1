"""Contact forces between spheres of clumps, fixed bed spheres and wall planes.

Pure numba kernels. One contact law, two stiffness models:

* ``model = 0`` (Hooke, the thesis's Voigt model): normal spring ``k_n``, tangential
  spring ``k_t``, dashpots ``c = 2 zeta sqrt(k m_eff)`` with
  ``zeta = -ln e / sqrt(pi^2 + ln^2 e)``, Coulomb slider ``|F_t| <= mu |F_n|``.
* ``model = 1`` (Hertz-Mindlin, the LIGGGHTS default ``model hertz tangential history``):
  ``k_n = 4/3 E* sqrt(R* delta)``, ``k_t = 8 G* sqrt(R* delta)``,
  ``gamma = -2 sqrt(5/6) beta sqrt(S m_eff)``, ``beta = ln e / sqrt(ln^2 e + pi^2)``,
  ``S_n = 2 E* sqrt(R* delta)``, ``S_t = k_t``.

Notes
-----
Sign conventions follow the thesis (A.3.103-A.3.115): ``xi`` points from sphere i to
sphere j (A.3.74), the relative displacement is counted positive when it compresses
(A.3.105), forces ``F_hat`` are positive in compression and are taken back to the
global frame with the inverse transform (A.3.114-A.3.115): the force on i is
``-(F_xi e_xi + F_eta e_eta + F_zeta e_zeta)``.

The normal elastic force is ``k_n delta`` (the sum of the increments of A.3.104,
evaluated without accumulated round-off). The tangential displacement history
``s`` (m) is kept per contact pair across steps as a global vector in the tangent
plane; at each step it is carried into the current tangent plane (projection on the
current ``e_eta``, ``e_zeta``, length preserved), then incremented by the local
components of the relative displacement (A.3.107) of the contact points. The contact
point velocities include the rotation ``omega x a`` with lever arm ``a`` from the body
centre through the sphere centre to the contact point; this is the rotational part of
A.3.111-A.3.113 (``r_i dphi_i + r_j dphi_j``) with the lever arm from each sphere
centre ``a_i = r_i - delta/2`` (the middle of the overlap) instead of ``r_i``. With
that single contact point, pair forces exert no net torque: angular momentum is
conserved to round-off with friction too.

Vertical normals: the thesis frame takes ``e_eta`` horizontal (A.3.88), undefined when
``l^2 + m^2 = 0``. There we take the limit ``theta = 0``: ``e_eta = e_y``,
``e_zeta = -n e_x`` (right-handed). The choice cannot change the force, because the
history is stored as a global vector and the tangential force is the vector
``k_t s + c_t u_t`` whatever basis of the tangent plane is used to write it.

References
----------
Thesis appendix A.3.4, Eqs. (A.3.71)-(A.3.115).
Di Renzo & Di Maio (2004), Chem. Eng. Sci. 59, 525 (Hertz-Mindlin no-slip, as in LIGGGHTS).
"""

import numpy as np
from numba import njit, prange

from .clumps_kernels import BLOCK

__all__ = [
    "HISTORY",
    "SUBSTEPS",
    "local_frame",
    "normal_force",
    "hertz_pair_motion",
    "normal_force_step",
    "contact_force",
    "sphere_pair_forces",
    "gather_body_forces",
    "body_contact_sum",
    "rolling_torque",
]


@njit(cache=True)
def local_frame(nx, ny, nz):  # pragma: no cover - numba
    """Thesis local basis ``e_eta``, ``e_zeta`` for the unit normal ``e_xi = (l, m, n)``.

    Eqs. (A.3.87)-(A.3.89); for ``l^2 + m^2 = 0`` the limit ``theta = 0`` (see module notes).

    Returns
    -------
    tuple of 6 floats
        ``(eta_x, eta_y, eta_z, zeta_x, zeta_y, zeta_z)``.
    """
    h = np.sqrt(nx * nx + ny * ny)
    if h < 1e-12:
        return 0.0, 1.0, 0.0, -nz, 0.0, 0.0
    inv = 1.0 / h
    return -ny * inv, nx * inv, 0.0, -nx * nz * inv, -ny * nz * inv, h


#: Columns of a contact's history: the tangential displacement (3, m, global vector) and the
#: step state of the normal force (:func:`normal_force_step`): the overlap of the previous step
#: (m, > 0), 0 for a new contact, -1 once the contact has been closed within a step.
HISTORY = 4

#: RK4 sub-steps per DEM step of the Hertz onset and separation integrals
#: (:func:`hertz_pair_motion`; 1.5 and 2 steps long).
SUBSTEPS = 16


@njit(cache=True)
def normal_force(delta, un, m_eff, r_eff, model, kn, damping, e_star):  # pragma: no cover - numba
    """Instantaneous normal force (N, compression positive) of the Voigt / Hertz law.

    ``k_n delta + c_n u_n``: Hooke ``c_n = 2 zeta sqrt(k_n m*)``; Hertz ``k_n = 4/3 E* sqrt(R* delta)``,
    ``c_n = damping sqrt(2 E* sqrt(R* delta) m*)`` (A.3.104 plus the dashpot).
    """
    if model == 0:
        return kn * delta + 2.0 * damping * np.sqrt(kn * m_eff) * un
    sq = np.sqrt(r_eff * delta)
    return 4.0 / 3.0 * e_star * sq * delta + damping * np.sqrt(2.0 * e_star * sq * m_eff) * un


@njit(cache=True)
def hertz_pair_motion(delta, un, duration, n_sub, m_eff, r_eff, damping, e_star):  # pragma: no cover - numba
    """Normal motion of an isolated Hertz pair, ``m* delta'' = -F(delta, delta')``, by ``n_sub`` RK4 steps.

    From overlap ``delta`` (m) and approach speed ``un`` (m/s) over ``duration`` (s), stopping where
    a separating pair reaches zero overlap (the crossing interpolated within the sub-step).

    Returns
    -------
    tuple (bool, float)
        ``(closed, speed)``: whether the overlap reached zero, and the approach speed (m/s)
        there or at the end of ``duration``.
    """
    h = duration / n_sub
    d = delta
    u = un
    inv_m = 1.0 / m_eff
    for _ in range(n_sub):
        a1 = -normal_force(max(d, 0.0), u, m_eff, r_eff, 1, 0.0, damping, e_star) * inv_m
        d2 = d + 0.5 * h * u
        u2 = u + 0.5 * h * a1
        a2 = -normal_force(max(d2, 0.0), u2, m_eff, r_eff, 1, 0.0, damping, e_star) * inv_m
        d3 = d + 0.5 * h * u2
        u3 = u + 0.5 * h * a2
        a3 = -normal_force(max(d3, 0.0), u3, m_eff, r_eff, 1, 0.0, damping, e_star) * inv_m
        d4 = d + h * u3
        u4 = u + h * a3
        a4 = -normal_force(max(d4, 0.0), u4, m_eff, r_eff, 1, 0.0, damping, e_star) * inv_m
        d_new = d + h / 6.0 * (u + 2.0 * u2 + 2.0 * u3 + u4)
        u_new = u + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        if d_new <= 0.0 and u_new < 0.0 and d > 0.0:
            return True, u + d / (d - d_new) * (u_new - u)
        d = d_new
        u = u_new
    return False, u


@njit(cache=True)
def onset_previous_overlap(delta, un, zw, wd, dt):  # pragma: no cover - numba
    """Overlap one step before, on the linear spring-dashpot solution that starts at speed ``un``.

    The solution from onset is ``un phi(tau)``, ``phi = exp(-zw tau) sin(wd tau) / wd``; ``sigma`` with
    ``un phi(sigma) = delta`` (Newton from ``delta / un``, from below since ``phi`` is concave there)
    places the onset on the step; the return value ``un phi(sigma - dt)`` (negative before onset,
    the analytic continuation) is what the exact recursion needs as the previous overlap.
    """
    sigma = delta / un
    for _ in range(4):
        ex = np.exp(-zw * sigma)
        sn = np.sin(wd * sigma)
        cs = np.cos(wd * sigma)
        slope = un * ex * (cs - zw * sn / wd)
        if slope <= 0.0:
            break
        sigma -= (un * ex * sn / wd - delta) / slope
    t = sigma - dt
    return un * np.exp(-zw * t) * np.sin(wd * t) / wd


@njit(cache=True)
def exit_speed(delta, previous, zw, wd, dt):  # pragma: no cover - numba
    """Normal speed (m/s, < 0: separating) at which the linear spring-dashpot solution through
    ``previous`` (one step before) and ``delta`` (now) reaches zero overlap.

    ``delta(tau) = exp(-zw tau) (C1 cos(wd tau) + C2 sin(wd tau))``, ``C1 = delta``; its first
    zero ``wd tau_e = atan2(C1, -C2)`` in (0, pi) and the speed there, in closed form.
    """
    b = wd * dt
    c2 = (delta * np.cos(b) - previous * np.exp(-zw * dt)) / np.sin(b)
    theta = np.arctan2(delta, -c2)
    return np.exp(-zw * theta / wd) * wd * (c2 * np.cos(theta) - delta * np.sin(theta))


@njit(cache=True)
def normal_force_step(delta, un, history, m_eff, r_eff, dt, model, kn, damping, e_star):  # pragma: no cover
    """Normal force (N, compression positive) of one step of the explicit scheme; updates ``history[3]``.

    The force of a step is an impulse ``F dt``: velocity Verlet is the leapfrog
    ``d_{n+1} - 2 d_n + d_{n-1} = -dt^2 F_n / m*`` for the overlap of an isolated pair. The plain
    law ``k d_n + c u_n`` makes the restitution depend on where the onset falls within a step,
    because the dashpot force jumps there (error up to 20 % at t_c/20, e = 0.1). Here:

    * **Interior** (exact for the linear spring-dashpot at any step): the solutions of
      ``m* d'' + c d' + k d = 0`` obey ``d_{n+1} = A d_n + B d_{n-1}``, ``A = 2 exp(-zeta w0 dt)
      cos(w_d dt)``, ``B = -exp(-2 zeta w0 dt)``, so the force
      ``F_n = m*/dt^2 [(1 - A - B) d_n + (1 + B)(d_n - d_{n-1})]`` reproduces them exactly
      (a spring ``k (1 + O(dt^2))`` and a dashpot on the step's mean speed). Hertz: the same
      with the local tangent stiffness ``S = 2 E* sqrt(R* d)`` and damping ratio ``damping/2``,
      the elastic part scaled from ``4/3 E* sqrt(R* d) d``.
    * **Onset** (the previous step had no overlap and the pair approaches, ``d < u_n dt``):
      Hooke: the previous overlap is taken on the exact solution through ``d_n`` that starts at
      the approach speed (:func:`onset_previous_overlap`), so the trajectory is a time-shifted
      exact one; Hertz: the impulse from the onset (``d / u_n`` before now) to half a step after
      now, integrated along the isolated pair (:func:`hertz_pair_motion`).
    * **Separation**: the impulse that leaves the pair at its exit speed, and ``history[3] = -1``
      so that a residual overlap of the next step carries no tension. Hooke: when the recursion
      puts the next overlap below zero, the exit speed of the solution through ``d_{n-1}, d_n``
      (:func:`exit_speed`, closed form). Hertz: when the recursion puts the next overlap below
      half a step of travel, the isolated pair integrated from the mid-step state
      ``((d_n + d_{n-1}) / 2, (d_n - d_{n-1}) / dt)``; if it closes within two steps.

    ``dt = 0`` (the force of the initial state) or a history without the step column: the plain
    law. The previous overlap is the one of the previous call: a changed ``dt`` between calls
    costs one step of dashpot error.

    Parameters
    ----------
    delta : float
        Overlap, m (> 0).
    un : float
        Approach speed (m/s, > 0 compressing), the predicted end-of-step one.
    history : (3,) or (HISTORY,) float64
        Contact history; ``history[3]`` is the step state (see :data:`HISTORY`), updated.
    m_eff, r_eff, dt, model, kn, damping, e_star
        See :func:`contact_force`.

    References
    ----------
    The recursion is the exact difference scheme of the damped linear oscillator (Mickens (1994),
    Nonstandard Finite Difference Models of Differential Equations, World Scientific); the onset
    and separation treatments are this module's. Thesis Eq. (A.3.104) for the force law.
    """
    if dt <= 0.0 or history.shape[0] < HISTORY:
        if history.shape[0] >= HISTORY:
            history[3] = delta
        return normal_force(delta, un, m_eff, r_eff, model, kn, damping, e_star)
    previous = history[3]
    if previous < 0.0 and un <= 0.0:
        # closed within the last step and still separating: no tension from the residual overlap
        return max(0.0, normal_force(delta, un, m_eff, r_eff, model, kn, damping, e_star))
    if model == 0:
        k_loc = kn
        zeta = damping
        spring = kn * delta
    else:
        k_loc = 2.0 * e_star * np.sqrt(r_eff * delta)
        zeta = 0.5 * damping
        spring = 2.0 / 3.0 * k_loc * delta
    w0 = np.sqrt(k_loc / m_eff)
    zw = zeta * w0
    wd = w0 * np.sqrt(1.0 - zeta * zeta)
    ea = np.exp(-zw * dt)
    a = 2.0 * ea * np.cos(wd * dt)
    b = -ea * ea
    scale = m_eff / (dt * dt)
    if previous > 0.0:
        d_actual = previous
        d_curve = previous
    elif un > 0.0 and delta < un * dt:
        d_actual = delta - un * dt
        if model != 0:
            # the impulse from the onset (delta / un ago) to half a step ahead, along the isolated pair
            history[3] = delta
            _, u_end = hertz_pair_motion(0.0, un, delta / un + 0.5 * dt, (3 * SUBSTEPS) // 2, m_eff, r_eff,
                                         damping, e_star)
            return m_eff * (un - u_end) / dt
        d_curve = onset_previous_overlap(delta, un, zw, wd, dt)
    else:
        # overlap older than a step without a record (initial overlap, re-approach after a close)
        d_actual = delta - un * dt
        d_curve = d_actual
    f = (1.0 - a - b) * scale / k_loc * spring + scale * ((delta - d_actual) + b * (delta - d_curve))
    mean_speed = (delta - d_actual) / dt
    d_next = delta + dt * (mean_speed - dt * f / m_eff)
    if model == 0:
        if d_next < 0.0:
            history[3] = -1.0
            return m_eff / dt * (mean_speed - exit_speed(delta, d_curve, zw, wd, dt))
    elif mean_speed < 0.0 and d_next < -0.5 * mean_speed * dt:
        # near the exit: the isolated pair from the mid-step state, up to half a step past the next one
        closed, u_exit = hertz_pair_motion(0.5 * (delta + d_actual), mean_speed, 2.0 * dt, 2 * SUBSTEPS, m_eff,
                                           r_eff, damping, e_star)
        if closed:
            history[3] = -1.0
            return m_eff / dt * (mean_speed - u_exit)
    history[3] = delta
    return f


@njit(cache=True)
def contact_force(nx, ny, nz, delta, ux, uy, uz, shear, m_eff, r_eff, dt,
                  model, kn, kt, damping, e_star, g_star, mu, cap=0):  # pragma: no cover - numba
    """Voigt / Hertz-Mindlin force on sphere i of one contact; updates ``shear`` in place.

    Parameters
    ----------
    nx, ny, nz : float
        Unit normal from i to j (``e_xi``, A.3.74).
    delta : float
        Overlap, m (> 0).
    ux, uy, uz : float
        Velocity of i's contact point relative to j's, m/s (compression positive along n).
    shear : (3,) or (HISTORY,) float64
        Contact history, updated: the tangential displacement, m (global vector), and, with
        :data:`HISTORY` entries, the step state of the normal force (:func:`normal_force_step`;
        with 3 entries the normal force is the plain law).
    m_eff : float
        Effective mass, kg.
    r_eff : float
        Effective radius, m (Hertz only).
    dt : float
        Time step, s.
    model : int
        0 Hooke (Voigt), 1 Hertz-Mindlin.
    kn, kt : float
        Hooke stiffnesses, N/m.
    damping : float
        Hooke: damping ratio zeta; Hertz: ``-2 sqrt(5/6) beta``.
    e_star, g_star : float
        Hertz effective Young's and shear moduli, Pa.
    mu : float
        Coulomb friction coefficient.
    cap : int
        Coulomb cap. 0 (``tangential_cap = "total"``): ``|k_t s + c_t u_t| <= mu |F_n|``,
        the spring rescaled so that spring + dashpot equals the capped force (LAMMPS
        ``granular``). 1 (``"spring"``, LIGGGHTS 3.8 ``tangential history``): only the
        spring force ``k_t |s|`` is compared with ``mu |F_n|``; above it the force is
        ``mu |F_n|`` along the spring, ``s`` is rescaled to ``mu |F_n| / k_t`` and the
        dashpot is dropped; below it the force is spring + dashpot, uncapped.

    Returns
    -------
    tuple of 3 floats
        Force on sphere i, N, global frame (A.3.115).
    """
    un = ux * nx + uy * ny + uz * nz
    if model == 0:
        ktt = kt
        ct = 2.0 * damping * np.sqrt(kt * m_eff)
    else:
        ktt = 8.0 * g_star * np.sqrt(r_eff * delta)
        ct = damping * np.sqrt(ktt * m_eff)
    f_xi = normal_force_step(delta, un, shear, m_eff, r_eff, dt, model, kn, damping, e_star)  # A.3.104 + dashpot
    ex, ey, ez, zx, zy, zz = local_frame(nx, ny, nz)
    # carry the history into the current tangent plane, keeping its length
    s_eta = shear[0] * ex + shear[1] * ey + shear[2] * ez
    s_zeta = shear[0] * zx + shear[1] * zy + shear[2] * zz
    old2 = shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2]
    new2 = s_eta * s_eta + s_zeta * s_zeta
    if new2 > 0.0:
        scale = np.sqrt(old2 / new2)
        s_eta *= scale
        s_zeta *= scale
    u_eta = ux * ex + uy * ey + uz * ez
    u_zeta = ux * zx + uy * zy + uz * zz
    s_eta += u_eta * dt  # A.3.107 / A.3.113 increments
    s_zeta += u_zeta * dt
    fmax = mu * abs(f_xi)
    if cap == 1:
        # LIGGGHTS 3.8 tangential history: cap the spring alone, no dashpot while sliding
        f_eta = ktt * s_eta
        f_zeta = ktt * s_zeta
        fs = np.sqrt(f_eta * f_eta + f_zeta * f_zeta)
        if fs > fmax:
            r = fmax / fs
            f_eta *= r
            f_zeta *= r
            s_eta *= r
            s_zeta *= r
        else:
            f_eta += ct * u_eta
            f_zeta += ct * u_zeta
        shear[0] = s_eta * ex + s_zeta * zx
        shear[1] = s_eta * ey + s_zeta * zy
        shear[2] = s_eta * ez + s_zeta * zz
        return (-(f_xi * nx + f_eta * ex + f_zeta * zx),
                -(f_xi * ny + f_eta * ey + f_zeta * zy),
                -(f_xi * nz + f_eta * ez + f_zeta * zz))
    f_eta = ktt * s_eta + ct * u_eta
    f_zeta = ktt * s_zeta + ct * u_zeta
    ft = np.sqrt(f_eta * f_eta + f_zeta * f_zeta)
    if ft > fmax:
        # Coulomb slider: cap, and keep the spring consistent with the capped force
        r = fmax / ft
        f_eta *= r
        f_zeta *= r
        if ktt > 0.0:
            s_eta = (f_eta - ct * u_eta) / ktt
            s_zeta = (f_zeta - ct * u_zeta) / ktt
        else:
            s_eta = 0.0
            s_zeta = 0.0
    shear[0] = s_eta * ex + s_zeta * zx
    shear[1] = s_eta * ey + s_zeta * zy
    shear[2] = s_eta * ez + s_zeta * zz
    return (-(f_xi * nx + f_eta * ex + f_zeta * zx),
            -(f_xi * ny + f_eta * ey + f_zeta * zy),
            -(f_xi * nz + f_eta * ez + f_zeta * zz))


@njit(cache=True)
def rolling_torque(nx, ny, nz, f_normal, wx, wy, wz, r_eff, inertia_eff, dt, mu_roll):  # pragma: no cover
    """Constant-directional-torque rolling resistance on i (N m): ``-mu_r F_n R* w_t / |w_t|``.

    ``w`` is the angular velocity of i relative to j (rad/s), ``w_t`` its part normal to
    ``n``. The magnitude is capped at ``inertia_eff |w_t| / dt`` so that one step can stop
    the relative rolling but never reverse it (no chattering at rest). Not part of the
    thesis model (``mu_roll = 0`` turns it off); without it a clump sphere wedged between
    two contacts can spin for ever about the axis through them, since no contact slips.
    """
    if mu_roll <= 0.0 or f_normal <= 0.0:
        return 0.0, 0.0, 0.0
    wn = wx * nx + wy * ny + wz * nz
    tx = wx - wn * nx
    ty = wy - wn * ny
    tz = wz - wn * nz
    w_t = np.sqrt(tx * tx + ty * ty + tz * tz)
    if w_t == 0.0:
        return 0.0, 0.0, 0.0
    mag = min(mu_roll * f_normal * r_eff, inertia_eff * w_t / dt) if dt > 0.0 else mu_roll * f_normal * r_eff
    return -mag * tx / w_t, -mag * ty / w_t, -mag * tz / w_t


@njit(cache=True)
def _min_image(d, length, periodic):  # pragma: no cover - numba
    if periodic:
        return d - length * np.floor(d / length + 0.5)
    return d


@njit(cache=True)
def _min3(a, row):  # pragma: no cover - numba
    """Smallest of ``a[row, 0:3]``."""
    return min(a[row, 0], min(a[row, 1], a[row, 2]))


@njit(cache=True, parallel=True)
def sphere_pair_forces(sphere_position, sphere_radius, sphere_body, n_moving,
                       position, velocity, omega, mass, active,
                       row_start, neighbour, shear, pair_force, pair_torque_arm, in_contact,
                       box_length, periodic, dt,
                       model, kn, kt, damping, e_star, g_star, mu, inertia, mu_roll, cap=0):
    """Forces of all listed sphere pairs (moving-moving and moving-fixed).

    Parameters
    ----------
    sphere_position : (S + M, 3) float64, m
        Moving sphere centres followed by the M fixed bed spheres.
    sphere_radius : (S + M,) float64, m
    sphere_body : (S + M,) int64
        Body of each sphere, -1 for fixed spheres.
    n_moving : int
        S, number of moving spheres (rows of the list).
    position, velocity, omega : (N, 3) float64
        Body centre of mass (m), velocity (m/s), world angular velocity (rad/s).
    mass : (N,) float64, kg
    active : (N,) bool
    row_start : (S + 1,) int64
        CSR row pointers of the Verlet list (pairs i < j).
    neighbour : (K,) int64
        Partner j of each listed pair.
    shear : (K, HISTORY) float64
        History per pair (tangential displacement, m, and the normal step state), updated.
    pair_force : (K, 3) float64, N
        Output: force on i.
    pair_torque_arm : (K, 8) float64
        Output: ``n x F`` (3 components, N), the lever arms ``a_i, a_j`` (m) from the sphere
        centres to the contact point, and the rolling-resistance couple on i (3, N m).
    in_contact : (K,) bool
        Output.
    box_length : (3,) float64, m
        Domain lengths (used on periodic axes).
    periodic : (3,) bool
    dt : float, s
    model, kn, kt, damping, e_star, g_star, mu
        Contact law, see :func:`contact_force`.
    inertia : (N, 3) float64, kg m^2
        Principal moments (for the rolling-resistance cap).
    mu_roll : float
        Rolling friction coefficient (0: off, the thesis model), see :func:`rolling_torque`.
    cap : int
        Coulomb cap variant (0 total, 1 spring), see :func:`contact_force`.
    """
    for i in prange(n_moving):
        bi = sphere_body[i]
        ri = sphere_radius[i]
        for k in range(row_start[i], row_start[i + 1]):
            j = neighbour[k]
            bj = sphere_body[j]
            rj = sphere_radius[j]
            dx = _min_image(sphere_position[j, 0] - sphere_position[i, 0], box_length[0], periodic[0])
            dy = _min_image(sphere_position[j, 1] - sphere_position[i, 1], box_length[1], periodic[1])
            dz = _min_image(sphere_position[j, 2] - sphere_position[i, 2], box_length[2], periodic[2])
            d2 = dx * dx + dy * dy + dz * dz
            rsum = ri + rj
            alive = active[bi] and (bj < 0 or active[bj])
            if d2 >= rsum * rsum or not alive or d2 == 0.0:
                # most listed pairs are apart and stay so: write only what is not zero yet (the force
                # is zero off contact; a history may be non-zero after a list rebuild)
                if in_contact[k]:
                    in_contact[k] = False
                    for c in range(3):
                        pair_force[k, c] = 0.0
                for c in range(shear.shape[1]):
                    if shear[k, c] != 0.0:
                        shear[k, c] = 0.0
                continue
            dist = np.sqrt(d2)
            nx = dx / dist
            ny = dy / dist
            nz = dz / dist
            delta = rsum - dist
            ai = ri - 0.5 * delta
            aj = rj - 0.5 * delta
            axi = sphere_position[i, 0] - position[bi, 0] + ai * nx
            ayi = sphere_position[i, 1] - position[bi, 1] + ai * ny
            azi = sphere_position[i, 2] - position[bi, 2] + ai * nz
            ux = velocity[bi, 0] + omega[bi, 1] * azi - omega[bi, 2] * ayi
            uy = velocity[bi, 1] + omega[bi, 2] * axi - omega[bi, 0] * azi
            uz = velocity[bi, 2] + omega[bi, 0] * ayi - omega[bi, 1] * axi
            if bj >= 0:
                axj = sphere_position[j, 0] - position[bj, 0] - aj * nx
                ayj = sphere_position[j, 1] - position[bj, 1] - aj * ny
                azj = sphere_position[j, 2] - position[bj, 2] - aj * nz
                ux -= velocity[bj, 0] + omega[bj, 1] * azj - omega[bj, 2] * ayj
                uy -= velocity[bj, 1] + omega[bj, 2] * axj - omega[bj, 0] * azj
                uz -= velocity[bj, 2] + omega[bj, 0] * ayj - omega[bj, 1] * axj
                m_eff = mass[bi] * mass[bj] / (mass[bi] + mass[bj])
                wrx = omega[bi, 0] - omega[bj, 0]
                wry = omega[bi, 1] - omega[bj, 1]
                wrz = omega[bi, 2] - omega[bj, 2]
                i_eff = 0.5 * min(_min3(inertia, bi), _min3(inertia, bj))
            else:
                m_eff = mass[bi]
                wrx = omega[bi, 0]
                wry = omega[bi, 1]
                wrz = omega[bi, 2]
                i_eff = _min3(inertia, bi)
            r_eff = ri * rj / rsum
            fx, fy, fz = contact_force(nx, ny, nz, delta, ux, uy, uz, shear[k], m_eff, r_eff, dt,
                                       model, kn, kt, damping, e_star, g_star, mu, cap)
            pair_force[k, 0] = fx
            pair_force[k, 1] = fy
            pair_force[k, 2] = fz
            pair_torque_arm[k, 0] = ny * fz - nz * fy
            pair_torque_arm[k, 1] = nz * fx - nx * fz
            pair_torque_arm[k, 2] = nx * fy - ny * fx
            pair_torque_arm[k, 3] = ai
            pair_torque_arm[k, 4] = aj
            rx, ry, rz = rolling_torque(nx, ny, nz, -(fx * nx + fy * ny + fz * nz), wrx, wry, wrz, r_eff, i_eff,
                                        dt, mu_roll)
            pair_torque_arm[k, 5] = rx
            pair_torque_arm[k, 6] = ry
            pair_torque_arm[k, 7] = rz
            in_contact[k] = True


@njit(cache=True, parallel=True)
def gather_body_forces(body_sphere_start, sphere_position, sphere_radius,
                       position, velocity, omega, mass, active,
                       row_start, reverse_start, reverse_pair, pair_force, pair_torque_arm, in_contact,
                       wall_point, wall_normal, wall_mu, wall_shear, wall_force, wall_touch, dt,
                       model, kn, kt, damping, e_star, g_star,
                       body_force, body_torque, inertia, mu_roll, cap=0):
    """Sum pair forces per body and add the sphere-wall contacts (one thread per body).

    Parameters
    ----------
    body_sphere_start : (N + 1,) int64
        Spheres of body b are ``body_sphere_start[b] : body_sphere_start[b + 1]``.
    reverse_start, reverse_pair : int64 arrays
        Transposed list: the pairs in which sphere s is the partner j.
    wall_point, wall_normal : (W, 3) float64
        A point of each wall plane (m) and its unit normal into the domain.
    wall_mu : (W,) float64
        Friction coefficient of each wall.
    wall_shear : (S, W, HISTORY) float64
        History of sphere-wall contacts (as ``shear``), updated.
    wall_force : (S, W, 3) float64, N
        Output: force of each wall on each sphere.
    wall_touch : (S, W) bool
        Sphere s touches wall w (updated); the history and force of a pair are zeroed
        once, when it separates, instead of being rewritten every step.
    body_force, body_torque : (N, 3) float64
        Output: contact force (N) and torque about the centre of mass (N m), world frame.
    inertia, mu_roll
        Principal moments (kg m^2) and rolling friction, see :func:`sphere_pair_forces`.
    cap : int
        Coulomb cap variant (0 total, 1 spring), see :func:`contact_force`.

    Notes
    -----
    Torque of a pair on sphere i about its centre: ``a_i n x F``; on j: ``a_j n x F`` (the
    force on j is -F at the same contact point). The body torque adds ``(c_s - x_G) x F_s``.
    """
    n_bodies = position.shape[0]
    for chunk in prange((n_bodies + BLOCK - 1) // BLOCK):
        body_contact_sum(chunk * BLOCK, min(n_bodies, (chunk + 1) * BLOCK),
                         body_sphere_start, sphere_position, sphere_radius, position, velocity, omega, mass, active,
                         row_start, reverse_start, reverse_pair, pair_force, pair_torque_arm, in_contact,
                         wall_point, wall_normal, wall_mu, wall_shear, wall_force, wall_touch, dt,
                         model, kn, kt, damping, e_star, g_star, inertia, mu_roll, cap, body_force, body_torque)


@njit(cache=True)
def body_contact_sum(b_lo, b_hi, body_sphere_start, sphere_position, sphere_radius,
                     position, velocity, omega, mass, active,
                     row_start, reverse_start, reverse_pair, pair_force, pair_torque_arm, in_contact,
                     wall_point, wall_normal, wall_mu, wall_shear, wall_force, wall_touch, dt,
                     model, kn, kt, damping, e_star, g_star, inertia, mu_roll, cap,
                     body_force, body_torque):  # pragma: no cover - numba
    """Contact force (N) and torque about the centre of mass (N m) of bodies ``b_lo:b_hi``: pairs and walls.

    A block of :func:`gather_body_forces` (same arguments), written to ``body_force`` and
    ``body_torque`` (zero for inactive bodies). It works on a block of bodies rather than
    one: a call passes some thirty arrays, and one call per body cost as much as the work.
    """
    n_walls = wall_point.shape[0]
    for b in range(b_lo, b_hi):
        fbx = 0.0
        fby = 0.0
        fbz = 0.0
        tbx = 0.0
        tby = 0.0
        tbz = 0.0
        if not active[b]:
            for c in range(3):
                body_force[b, c] = 0.0
                body_torque[b, c] = 0.0
            continue
        i_min = _min3(inertia, b)
        for s in range(body_sphere_start[b], body_sphere_start[b + 1]):
            fx = 0.0
            fy = 0.0
            fz = 0.0
            tx = 0.0
            ty = 0.0
            tz = 0.0
            for k in range(row_start[s], row_start[s + 1]):
                if in_contact[k]:
                    fx += pair_force[k, 0]
                    fy += pair_force[k, 1]
                    fz += pair_force[k, 2]
                    a = pair_torque_arm[k, 3]
                    tx += a * pair_torque_arm[k, 0] + pair_torque_arm[k, 5]
                    ty += a * pair_torque_arm[k, 1] + pair_torque_arm[k, 6]
                    tz += a * pair_torque_arm[k, 2] + pair_torque_arm[k, 7]
            for m in range(reverse_start[s], reverse_start[s + 1]):
                k = reverse_pair[m]
                if in_contact[k]:
                    fx -= pair_force[k, 0]
                    fy -= pair_force[k, 1]
                    fz -= pair_force[k, 2]
                    a = pair_torque_arm[k, 4]
                    tx += a * pair_torque_arm[k, 0] - pair_torque_arm[k, 5]
                    ty += a * pair_torque_arm[k, 1] - pair_torque_arm[k, 6]
                    tz += a * pair_torque_arm[k, 2] - pair_torque_arm[k, 7]
            rs = sphere_radius[s]
            for w in range(n_walls):
                nwx = wall_normal[w, 0]
                nwy = wall_normal[w, 1]
                nwz = wall_normal[w, 2]
                dist = ((sphere_position[s, 0] - wall_point[w, 0]) * nwx
                        + (sphere_position[s, 1] - wall_point[w, 1]) * nwy
                        + (sphere_position[s, 2] - wall_point[w, 2]) * nwz)
                delta = rs - dist
                if delta <= 0.0:
                    if wall_touch[s, w]:
                        wall_touch[s, w] = False
                        for c in range(3):
                            wall_force[s, w, c] = 0.0
                        for c in range(wall_shear.shape[2]):
                            wall_shear[s, w, c] = 0.0
                    continue
                wall_touch[s, w] = True
                a = rs - 0.5 * delta
                # normal from the sphere (i) to the wall (j)
                nx = -nwx
                ny = -nwy
                nz = -nwz
                ax = sphere_position[s, 0] - position[b, 0] + a * nx
                ay = sphere_position[s, 1] - position[b, 1] + a * ny
                az = sphere_position[s, 2] - position[b, 2] + a * nz
                ux = velocity[b, 0] + omega[b, 1] * az - omega[b, 2] * ay
                uy = velocity[b, 1] + omega[b, 2] * ax - omega[b, 0] * az
                uz = velocity[b, 2] + omega[b, 0] * ay - omega[b, 1] * ax
                wx, wy, wz = contact_force(nx, ny, nz, delta, ux, uy, uz, wall_shear[s, w], mass[b], rs,
                                           dt, model, kn, kt, damping, e_star, g_star, wall_mu[w], cap)
                wall_force[s, w, 0] = wx
                wall_force[s, w, 1] = wy
                wall_force[s, w, 2] = wz
                fx += wx
                fy += wy
                fz += wz
                rx, ry, rz = rolling_torque(nx, ny, nz, -(wx * nx + wy * ny + wz * nz), omega[b, 0], omega[b, 1],
                                            omega[b, 2], rs, i_min, dt, mu_roll)
                tx += a * (ny * wz - nz * wy) + rx
                ty += a * (nz * wx - nx * wz) + ry
                tz += a * (nx * wy - ny * wx) + rz
            rx = sphere_position[s, 0] - position[b, 0]
            ry = sphere_position[s, 1] - position[b, 1]
            rz = sphere_position[s, 2] - position[b, 2]
            fbx += fx
            fby += fy
            fbz += fz
            tbx += tx + ry * fz - rz * fy
            tby += ty + rz * fx - rx * fz
            tbz += tz + rx * fy - ry * fx
        body_force[b, 0] = fbx
        body_force[b, 1] = fby
        body_force[b, 2] = fbz
        body_torque[b, 0] = tbx
        body_torque[b, 1] = tby
        body_torque[b, 2] = tbz
