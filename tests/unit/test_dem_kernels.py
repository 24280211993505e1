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


def reference_contact(n, delta, u, shear, m_eff, r_eff, dt, model, kn, kt, zeta, e_star, g_star, mu, cap=0):
    """Plain-vector Voigt / Hertz-Mindlin law (same equations as the kernel, written with numpy).

    ``cap`` 0: Coulomb cap on spring + dashpot, spring kept consistent; 1: LIGGGHTS 3.8
    ``tangential history`` (cap on the spring alone, no dashpot while sliding).
    """
    n = np.asarray(n)
    u = np.asarray(u)
    un = u @ n
    if model == 0:
        knn, ktt = kn, kt
        cn, ct = 2 * zeta * math.sqrt(kn * m_eff), 2 * zeta * math.sqrt(kt * m_eff)
    else:
        sq = math.sqrt(r_eff * delta)
        knn, ktt = 4 / 3 * e_star * sq, 8 * g_star * sq
        cn, ct = zeta * math.sqrt(2 * e_star * sq * m_eff), zeta * math.sqrt(ktt * m_eff)
    fn = knn * delta + cn * un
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
    rng = np.random.default_rng(2)
    n_slide = 0
    n_stick = 0
    for trial in range(200):
        n = rng.normal(size=3)
        if trial % 10 == 0:
            n = np.array([0.0, 0.0, rng.choice([-1.0, 1.0])])
        n /= np.linalg.norm(n)
        shear = rng.normal(scale=1e-4, size=3)
        u = rng.normal(scale=0.5, size=3)
        args = (1e-4 * rng.random(), 0.01 + rng.random(), 0.005, 1e-5, trial % 2, 1e5, 7e4, 0.3, 3e7, 1.2e7,
                rng.random())
        delta, m_eff, r_eff, dt, model, kn, kt, zeta, e_star, g_star, mu = args
        got_shear = shear.copy()
        f = contact_force(*n, delta, *u, got_shear, m_eff, r_eff, dt, model, kn, kt, zeta, e_star, g_star, mu,
                          cap)
        ref_f, ref_s = reference_contact(n, delta, u, shear, m_eff, r_eff, dt, model, kn, kt, zeta, e_star,
                                         g_star, mu, cap)
        f_n = -(np.asarray(f) @ n)
        f_t = np.linalg.norm(np.asarray(f) + f_n * n)
        if f_t > mu * abs(f_n) * (1 + 1e-9):
            n_stick += 1  # only the spring variant can exceed mu |F_n| (spring + dashpot, uncapped)
            assert cap == 1
        elif abs(f_t - mu * abs(f_n)) <= 1e-9 * abs(f_n):
            n_slide += 1
        scale = np.linalg.norm(ref_f) + 1e-30
        np.testing.assert_allclose(f, ref_f, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(got_shear, ref_s, rtol=0, atol=1e-12 * (np.linalg.norm(ref_s) + 1e-30))
        assert abs(got_shear @ n) < 1e-12 * (np.linalg.norm(got_shear) + 1e-30)
    assert n_slide > 20  # both regimes are exercised
    if cap == 1:
        assert n_stick > 5


def test_spring_cap_is_the_liggghts_law():
    """Hand case: Hooke, sliding with the spring over the cap -> mu Fn along the spring, no dashpot."""
    n = np.array([0.0, 0.0, 1.0])
    kn, kt, zeta, mu, delta, m_eff = 1e5, 5e4, 0.3, 0.2, 1e-4, 0.1
    shear = np.array([1e-3, 0.0, 0.0])  # spring 50 N > mu kn delta = 2 N
    u = np.array([0.0, 0.0, 0.0])
    for cap, expected_tx in ((0, -2.0), (1, -2.0)):
        s = shear.copy()
        f = contact_force(*n, delta, *u, s, m_eff, 0.0, 1e-5, 0, kn, kt, zeta, 0.0, 0.0, mu, cap)
        np.testing.assert_allclose(f, [expected_tx, 0.0, -kn * delta], rtol=1e-13, atol=0)
        np.testing.assert_allclose(s, [2.0 / kt, 0.0, 0.0], rtol=1e-13, atol=0)
    # sliding at 0.1 m/s along x: total cap rescales spring + dashpot, spring cap ignores the dashpot
    u = np.array([0.1, 0.0, 0.0])
    ct = 2 * zeta * math.sqrt(kt * m_eff)
    for cap, expected_s in ((0, (2.0 - ct * 0.1) / kt), (1, 2.0 / kt)):
        s = shear.copy()
        f = contact_force(*n, delta, *u, s, m_eff, 0.0, 1e-5, 0, kn, kt, zeta, 0.0, 0.0, mu, cap)
        np.testing.assert_allclose(f, [-2.0, 0.0, -kn * delta], rtol=1e-13, atol=0)
        np.testing.assert_allclose(s, [expected_s, 0.0, 0.0], rtol=1e-12, atol=0)
    # sticking (spring under the cap): the spring variant adds the dashpot uncapped
    s = np.array([1e-5, 0.0, 0.0])
    f = contact_force(*n, delta, *u, s, m_eff, 0.0, 1e-5, 0, kn, kt, zeta, 0.0, 0.0, mu, 1)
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
        code, kn, kt, damping, e_star, g_star = law.kernel_args()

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
                                         0.0, code, kn, kt, damping, e_star, g_star, law.friction, law.cap_code)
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
                                         code, kn, kt, damping, e_star, g_star, mu, law.cap_code)
                force[bi] += f
                torque[bi] += np.cross(arm, f)
        assert np.count_nonzero(np.linalg.norm(force, axis=1)) > 20
        scale = np.abs(force).max()
        np.testing.assert_allclose(m.contact_force, force, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(m.contact_torque, torque, rtol=0, atol=1e-10 * scale * 0.02)
