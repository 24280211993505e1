"""DEM kernels against slow, obvious references."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from coupler.native.dem import Clump, ContactLaw, DemModel
from coupler.native.dem.clumps_kernels import rotate_free
from coupler.native.dem.contact_kernels import contact_force, local_frame
from coupler.native.dem.walls import Walls
from coupler.placement import rotation_matrix


def thesis_matrix(n):
    """[T_GL] of Eq. (A.3.101) for the unit normal n = (l, m, n)."""
    l, m, nn = n
    h = math.sqrt(l * l + m * m)
    return np.array([[l, m, nn], [-m / h, l / h, 0.0], [-l * nn / h, -m * nn / h, h]])


def test_local_frame_is_the_thesis_frame_and_handles_vertical_normals():
    rng = np.random.default_rng(1)
    for _ in range(50):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        eta_zeta = np.array(local_frame(*n))
        t = thesis_matrix(n)
        np.testing.assert_allclose(eta_zeta[:3], t[1], rtol=0, atol=1e-14)
        np.testing.assert_allclose(eta_zeta[3:], t[2], rtol=0, atol=1e-14)
    for sign in (1.0, -1.0):
        n = np.array([0.0, 0.0, sign])
        e = np.array(local_frame(*n))
        basis = np.array([n, e[:3], e[3:]])
        np.testing.assert_allclose(basis @ basis.T, np.eye(3), rtol=0, atol=1e-15)
        assert abs(np.linalg.det(basis) - 1.0) < 1e-15  # right-handed


def zeta_from_restitution(e):
    """Damping ratio of the linear dashpot with restitution e: e = exp(-pi zeta / sqrt(1 - zeta^2)),
    solved for zeta (Schwager & Poeschel 2007, Granular Matter 9:465, Eq. 8; Tsuji et al. 1992)."""
    return -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)


def hertz_mindlin_factors(youngs, poisson, e, r_eff, delta, m_eff):
    """Hertz-Mindlin stiffnesses and dashpots of one material (LIGGGHTS 3.8 ``gran model hertz`` docs;
    Di Renzo & Di Maio 2004, Chem. Eng. Sci. 59:525; Johnson 1985 for E*; Mindlin 1949 for k_t):
    E* = E / (2 (1 - nu^2)), G* = E / (4 (2 - nu)(1 + nu)), k_n = 4/3 E* sqrt(R delta),
    k_t = 8 G* sqrt(R delta), gamma = -2 sqrt(5/6) beta sqrt(S m*), beta = ln e / sqrt(ln^2 e + pi^2),
    S_n = 2 E* sqrt(R delta), S_t = k_t. Returns (k_n, k_t, gamma_n, gamma_t)."""
    e_star = youngs / (2 * (1 - poisson**2))
    g_star = youngs / (4 * (2 - poisson) * (1 + poisson))
    beta = math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)
    sq = math.sqrt(r_eff * delta)
    k_n, k_t = 4 / 3 * e_star * sq, 8 * g_star * sq
    return k_n, k_t, -2 * math.sqrt(5 / 6) * beta * math.sqrt(2 * e_star * sq * m_eff), \
        -2 * math.sqrt(5 / 6) * beta * math.sqrt(k_t * m_eff)


def reference_normal_force(model, delta, un, f_prev, dt, m_eff, r_eff, kn, e, youngs, poisson):
    """The normal law as documented in ``contact_kernels.normal_force``, by brute force.

    The force at t acts over [t - dt/2, t + dt/2]; the overlap is linear with slope
    u_h = un + dt/2 f_prev / m* (un if delta <= 0) before t and u_b = u_h - dt F / m* after. Inside a contact
    over the whole interval (for Hertz: above delta/2 at both ends): the law sampled with
    the predicted speed, F = K delta^p + C delta^q un. Otherwise F dt = the integral of
    the law over the part with delta > 0, by adaptive quadrature (scipy.integrate.quad) and a root find for F (brentq).
    """
    from scipy.integrate import quad
    from scipy.optimize import brentq

    zeta = zeta_from_restitution(e)

    def law(d, rate):
        if d <= 0.0:
            return 0.0
        if model == 0:
            return kn * d + 2 * zeta * math.sqrt(kn * m_eff) * rate
        k_n, _, gamma_n, _ = hertz_mindlin_factors(youngs, poisson, e, r_eff, d, m_eff)
        return k_n * d + gamma_n * rate

    h = dt / 2
    u_h = un + h * f_prev / m_eff if delta > 0 else un  # the own kick is taken out only while touching

    floor = 0.0 if model == 0 else 0.5 * delta  # Hertz: sampled only where delta stays above delta/2
    if delta > 0 and delta - h * u_h >= floor:
        f = law(delta, un)  # inside a contact: the law sampled with the predicted speed
        if delta + h * (u_h - dt * f / m_eff) >= floor:
            return f

    def piece(slope, lo, hi):
        """Integral of the law over s in [lo, hi] with delta = delta + slope s, where delta > 0."""
        if slope != 0.0:
            s_zero = -delta / slope  # where the overlap changes sign
            if slope > 0:
                lo = max(lo, s_zero)
            else:
                hi = min(hi, s_zero)
        elif delta <= 0:
            return 0.0
        if hi <= lo:
            return 0.0
        return quad(lambda s: law(delta + slope * s, slope), lo, hi, epsabs=0, epsrel=1e-13, limit=200)[0]

    def mean(f):
        u_b = u_h - dt * f / m_eff
        return f - (piece(u_h, -h, 0.0) + piece(u_b, 0.0, h)) / dt

    return brentq(mean, -1e6, 1e6, xtol=1e-14, rtol=1e-15)


def reference_contact(n, delta, u, shear, m_eff, r_eff, dt, model, kn, kt, e, youngs, poisson, mu, cap=0,
                      f_prev=0.0):
    """Plain-vector Voigt / Hertz-Mindlin law, its parameters from the literature's closed forms.

    ``zeta`` from e, E*, G* and the Hertz-Mindlin factors are computed here
    (:func:`zeta_from_restitution`, :func:`hertz_mindlin_factors`), not taken from the
    code's ContactLaw. ``cap`` 0: Coulomb cap on spring + dashpot, spring kept consistent;
    1: LIGGGHTS 3.8 ``tangential history`` (cap on the spring alone, no dashpot while sliding).
    """
    n = np.asarray(n)
    u = np.asarray(u)
    un = u @ n
    zeta = zeta_from_restitution(e)
    fn = reference_normal_force(model, delta, un, f_prev, dt, m_eff, r_eff, kn, e, youngs, poisson)
    if delta <= 0:
        return -fn * n, np.zeros(3)
    if model == 0:
        ktt, ct = kt, 2 * zeta * math.sqrt(kt * m_eff)
    else:
        _, ktt, _, ct = hertz_mindlin_factors(youngs, poisson, e, r_eff, delta, m_eff)
    s = shear - (shear @ n) * n
    if np.linalg.norm(s) > 0:
        s *= np.linalg.norm(shear) / np.linalg.norm(s)
    ut = u - un * n
    s = s + ut * dt
    if cap == 1:
        spring = ktt * s
        if np.linalg.norm(spring) > mu * abs(fn):
            ratio = mu * abs(fn) / np.linalg.norm(spring)
            return -(fn * n + spring * ratio), s * ratio
        return -(fn * n + spring + ct * ut), s
    ft = ktt * s + ct * ut
    if np.linalg.norm(ft) > mu * abs(fn):
        ft *= mu * abs(fn) / np.linalg.norm(ft)
        s = (ft - ct * ut) / ktt
    return -(fn * n + ft), s


@pytest.mark.parametrize("cap", [0, 1])
def test_contact_force_matches_reference(cap):
    """The kernel with ContactLaw's parameters against the reference with the literature's."""
    rng = np.random.default_rng(2)
    n_slide = 0
    n_stick = 0
    n_crossing = 0
    for trial in range(200):
        n = rng.normal(size=3)
        if trial % 10 == 0:
            n = np.array([0.0, 0.0, rng.choice([-1.0, 1.0])])
        n /= np.linalg.norm(n)
        shear = rng.normal(scale=1e-4, size=3)
        u = rng.normal(scale=0.5, size=3)
        model = ("hooke", "hertz")[trial % 2]
        e = 0.1 + 0.85 * rng.random()
        youngs, poisson = 10 ** rng.uniform(6.5, 8), rng.uniform(0.1, 0.4)
        law = ContactLaw(model=model, kn=1e5, kt=7e4, youngs_modulus=youngs, poisson_ratio=poisson, restitution=e)
        delta, m_eff, r_eff, dt, mu = 1e-4 * rng.random(), 0.01 + rng.random(), 0.005, 1e-5, rng.random()
        if trial % 7 == 0:
            delta = rng.uniform(-1.0, 1.0) * abs(u @ n) * dt  # onset or separation inside the interval
        f_prev = 0.0 if trial % 3 == 0 else rng.uniform(0.0, 20.0)
        got_shear = shear.copy()
        f = contact_force(*n, delta, *u, got_shear, m_eff, r_eff, dt, *law.kernel_args(), mu, cap, f_prev)
        ref_f, ref_s = reference_contact(n, delta, u, shear, m_eff, r_eff, dt, law.code, 1e5, 7e4, e, youngs,
                                         poisson, mu, cap, f_prev)
        f_n = -(np.asarray(f) @ n)
        f_t = np.linalg.norm(np.asarray(f) + f_n * n)
        h = dt / 2
        u_h = u @ n + h * f_prev / m_eff
        if delta - h * u_h < 0 or delta <= 0:
            n_crossing += 1
        if f_t > mu * abs(f_n) * (1 + 1e-9):
            n_stick += 1  # only the spring variant can exceed mu |F_n| (spring + dashpot, uncapped)
            assert cap == 1
        elif abs(f_t - mu * abs(f_n)) <= 1e-9 * abs(f_n):
            n_slide += 1
        scale = np.linalg.norm(ref_f) + 1e-30
        # 1e-9: the reference's quadrature and root find (1e-13), the kernel's eight fixed-point sweeps
        np.testing.assert_allclose(f, ref_f, rtol=0, atol=1e-9 * scale + 1e-12)
        np.testing.assert_allclose(got_shear, ref_s, rtol=0, atol=1e-9 * (np.linalg.norm(ref_s) + 1e-30))
        assert abs(got_shear @ n) < 1e-12 * (np.linalg.norm(got_shear) + 1e-30)
    assert n_slide > 20  # both regimes are exercised
    assert n_crossing > 20  # and the onset / separation branch
    if cap == 1:
        assert n_stick > 5


def test_normal_force_at_onset_and_separation_against_quadrature():
    """Contacts that begin or end inside the interval, Hooke and Hertz, e from 0.1 to 0.9."""
    from coupler.native.dem.contact_kernels import normal_force

    rng = np.random.default_rng(11)
    for trial in range(120):
        model = trial % 2
        e = (0.1, 0.3, 0.5, 0.7, 0.9)[trial % 5]
        law = ContactLaw(model=("hooke", "hertz")[model], kn=1e6, youngs_modulus=5e7, poisson_ratio=0.25,
                         restitution=e)
        m_eff, r_eff = 0.087, 0.0125
        dt = 2.4e-5
        un = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 2.0)
        delta = rng.uniform(-0.5, 0.5) * abs(un) * dt  # the overlap changes sign inside [t - dt/2, t + dt/2]
        f_prev = 0.0 if un > 0 else rng.uniform(0.0, 0.3) * m_eff * abs(un) / dt
        _, kn, _, damping, e_star, _ = law.kernel_args()
        got = normal_force(delta, un, f_prev, dt, m_eff, r_eff, model, kn, damping, e_star)
        ref = reference_normal_force(model, delta, un, f_prev, dt, m_eff, r_eff, 1e6, e, 5e7, 0.25)
        assert abs(got - ref) <= 1e-9 * max(abs(ref), 1e-3), (trial, got, ref)


def test_spring_cap_is_the_liggghts_law():
    """Hand case: Hooke, sliding with the spring over the cap -> mu Fn along the spring, no dashpot."""
    n = np.array([0.0, 0.0, 1.0])
    kn, kt, zeta, mu, delta, m_eff = 1e5, 5e4, 0.3, 0.2, 1e-4, 0.1
    shear = np.array([1e-3, 0.0, 0.0])  # spring 50 N > mu kn delta = 2 N
    u = np.array([0.0, 0.0, 0.0])
    steady = kn * delta  # the same normal force the step before: a resting contact keeps k_n delta
    for cap, expected_tx in ((0, -2.0), (1, -2.0)):
        s = shear.copy()
        f = contact_force(*n, delta, *u, s, m_eff, 0.0, 1e-5, 0, kn, kt, zeta, 0.0, 0.0, mu, cap, steady)
        np.testing.assert_allclose(f, [expected_tx, 0.0, -kn * delta], rtol=1e-13, atol=0)
        np.testing.assert_allclose(s, [2.0 / kt, 0.0, 0.0], rtol=1e-13, atol=0)
    # sliding at 0.1 m/s along x: total cap rescales spring + dashpot, spring cap ignores the dashpot
    u = np.array([0.1, 0.0, 0.0])
    ct = 2 * zeta * math.sqrt(kt * m_eff)
    for cap, expected_s in ((0, (2.0 - ct * 0.1) / kt), (1, 2.0 / kt)):
        s = shear.copy()
        f = contact_force(*n, delta, *u, s, m_eff, 0.0, 1e-5, 0, kn, kt, zeta, 0.0, 0.0, mu, cap, steady)
        np.testing.assert_allclose(f, [-2.0, 0.0, -kn * delta], rtol=1e-13, atol=0)
        np.testing.assert_allclose(s, [expected_s, 0.0, 0.0], rtol=1e-12, atol=0)
    # sticking (spring under the cap): the spring variant adds the dashpot uncapped
    s = np.array([1e-5, 0.0, 0.0])
    f = contact_force(*n, delta, *u, s, m_eff, 0.0, 1e-5, 0, kn, kt, zeta, 0.0, 0.0, mu, 1, steady)
    s_new = 1e-5 + 0.1 * 1e-5
    np.testing.assert_allclose(f, [-(kt * s_new + ct * 0.1), 0.0, -kn * delta], rtol=1e-13, atol=0)
    assert abs(f[0]) > mu * kn * delta  # exceeds mu |Fn|: the LIGGGHTS law caps the spring only


def test_free_rotation_matches_euler_equations():
    inertia = np.array([1.0, 2.0, 3.0])
    w0 = np.array([0.3, 1.0, -0.4])

    def rhs(_t, y):
        w = y[:3]
        q = y[3:]
        dw = (np.cross(inertia * w, w)) / inertia  # A.3.148 without torque
        # dq/dt = q (0, omega*) / 2 (body-frame angular velocity)
        q0, q1, q2, q3 = q
        wx, wy, wz = w
        dq = 0.5 * np.array([-q1 * wx - q2 * wy - q3 * wz, q0 * wx + q2 * wz - q3 * wy,
                             q0 * wy - q1 * wz + q3 * wx, q0 * wz + q1 * wy - q2 * wx])
        return np.concatenate([dw, dq])

    t_end = 2.0
    sol = solve_ivp(rhs, (0, t_end), np.concatenate([w0, [1, 0, 0, 0]]), rtol=1e-12, atol=1e-12)
    errors = []
    for steps in (200, 400):
        q = np.array([1.0, 0, 0, 0])
        w = w0.copy()
        for _ in range(steps):
            rotate_free(q, w, inertia, t_end / steps)
        errors.append(np.linalg.norm(w - sol.y[:3, -1]) + np.linalg.norm(q - sol.y[3:, -1]))
    assert errors[1] < 2e-4
    order = math.log2(errors[0] / errors[1])
    assert 1.8 < order < 2.2  # second order (Strang splitting)


def test_sphere_positions_follow_the_pose():
    rng = np.random.default_rng(5)
    offsets = rng.normal(scale=0.01, size=(4, 3))
    clump = Clump(offsets, np.full(4, 0.004), 0.01, np.array([1e-6, 2e-6, 3e-6]))
    q = rng.normal(size=(3, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pos = rng.uniform(0.2, 0.8, (3, 3))
    law = ContactLaw(kn=1e3, kt=1e3)
    m = DemModel([clump], [0, 0, 0], pos, q, np.zeros((3, 3)), np.zeros((3, 3)), law, gravity=(0, 0, 0),
                 domain_lower=(0, 0, 0), domain_upper=(1, 1, 1), overlap_tolerance=10.0)
    for b in range(3):
        expected = pos[b] + offsets @ rotation_matrix(q[b]).T
        np.testing.assert_allclose(m.sphere_position[4 * b:4 * b + 4], expected, rtol=0, atol=1e-15)


def test_body_forces_match_brute_force():
    """Total contact force and torque on every body against an O(S^2) loop over spheres and walls."""
    rng = np.random.default_rng(8)
    offsets = np.array([[-0.008, 0, 0], [0.008, 0, 0], [0, 0.007, 0.002]])
    radii = np.array([0.008, 0.008, 0.006])
    clump = Clump(offsets, radii, 0.02, np.array([1e-6, 1.5e-6, 2e-6]))
    n = 60
    pos = rng.uniform([0.01, 0.01, 0.005], [0.15, 0.1, 0.09], (n, 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(scale=0.3, size=(n, 3))
    w = rng.normal(scale=3.0, size=(n, 3))
    fixed = np.column_stack([rng.uniform(0, 0.16, 30), rng.uniform(0, 0.11, 30), np.zeros(30)])
    walls = Walls()
    walls.add_plane("z_min", (0, 0, 0), (0, 0, 1), 0.3)
    walls.add_plane("x_max", (0.16, 0, 0), (-1, 0, 0), 0.3)
    for model_name, cap_name in (("hooke", "total"), ("hertz", "total"), ("hooke", "spring"),
                                 ("hertz", "spring")):
        law = ContactLaw(model=model_name, kn=1e4, kt=8e3, youngs_modulus=1e7, restitution=0.4, friction=0.4,
                         wall_friction=0.3, tangential_cap=cap_name)
        m = DemModel([clump], np.zeros(n, int), pos, q, v, w, law, walls=walls, gravity=(0, 0, 0),
                     domain_lower=(0, 0, 0), domain_upper=(0.16, 0.11, 0.1), fixed_centres=fixed,
                     fixed_radii=np.full(30, 0.006), overlap_tolerance=10.0)
        c = np.asarray(m.sphere_position)
        allc = np.vstack([c, fixed])
        allr = np.concatenate([m.sphere_radius, np.full(30, 0.006)])
        allb = np.concatenate([m.sphere_body, np.full(30, -1)])
        force = np.zeros((n, 3))
        torque = np.zeros((n, 3))
        code = law.code

        def point_velocity(b, arm, m=m):
            return m.velocity[b] + np.cross(m.omega[b], arm)

        for i in range(len(c)):
            bi = allb[i]
            for j in range(i + 1, len(allc)):
                bj = allb[j]
                if bj == bi:
                    continue
                d = allc[j] - allc[i]
                dist = np.linalg.norm(d)
                delta = allr[i] + allr[j] - dist
                if delta <= 0:
                    continue
                nrm = d / dist
                arm_i = allc[i] - m.position[bi] + (allr[i] - delta / 2) * nrm
                u = point_velocity(bi, arm_i)
                if bj >= 0:
                    arm_j = allc[j] - m.position[bj] - (allr[j] - delta / 2) * nrm
                    u = u - point_velocity(bj, arm_j)
                    m_eff = m.mass[bi] * m.mass[bj] / (m.mass[bi] + m.mass[bj])
                else:
                    m_eff = m.mass[bi]
                f, _ = reference_contact(nrm, delta, u, np.zeros(3), m_eff, allr[i] * allr[j] / (allr[i] + allr[j]),
                                         0.0, code, 1e4, 8e3, 0.4, 1e7, 0.25, law.friction, law.cap_code)
                force[bi] += f
                torque[bi] += np.cross(arm_i, f)
                if bj >= 0:
                    force[bj] -= f
                    torque[bj] -= np.cross(arm_j, f)
            for wp, wn, mu in zip(walls.point, walls.normal, walls.friction, strict=True):
                dist = (allc[i] - wp) @ wn
                delta = allr[i] - dist
                if delta <= 0:
                    continue
                arm = allc[i] - m.position[bi] - (allr[i] - delta / 2) * wn
                f, _ = reference_contact(-wn, delta, point_velocity(bi, arm), np.zeros(3), m.mass[bi], allr[i], 0.0,
                                         code, 1e4, 8e3, 0.4, 1e7, 0.25, mu, law.cap_code)
                force[bi] += f
                torque[bi] += np.cross(arm, f)
        assert np.count_nonzero(np.linalg.norm(force, axis=1)) > 20
        scale = np.abs(force).max()
        np.testing.assert_allclose(m.contact_force, force, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(m.contact_torque, torque, rtol=0, atol=1e-10 * scale * 0.02)
