"""Direct tests of the DEM contacts (issue 14 item 1): rolling resistance, shear history across
list rebuilds, periodic contacts."""

import math

import numpy as np

from coupler.native.dem import Clump, ContactLaw, DemModel
from coupler.native.dem.walls import Walls

RADIUS = 0.025  # m
DENSITY = 2650.0  # kg/m^3
MASS = DENSITY * 4 / 3 * math.pi * RADIUS**3
G = 9.81  # m/s^2


def test_rolling_torque_decelerates_a_rolling_sphere_at_five_sevenths_mu_r_g():
    """A sphere rolling without slip on a floor against a constant couple mu_r F_n R.

    Rigid-body mechanics: m dv/dt = F_t, I dw/dt = -R F_t - mu_r m g R, v = R w, I = 2/5 m R^2,
    hence dv/dt = -mu_r g / (1 + I / (m R^2)) = -(5/7) mu_r g (e.g. Goldstein, or any text on
    rolling resistance). The spring contact (k_n 1e7 N/m: overlap m g / k_n = 1.7e-7 m = 7e-6 R)
    and the lever arm R - delta/2 change that by O(delta / R).
    """
    mu_r = 0.1
    law = ContactLaw(model="hooke", kn=1e7, kt=1e7, restitution=0.3, friction=0.8, wall_friction=0.8,
                     rolling_friction=mu_r)
    walls = Walls()
    walls.add_plane("z_min", (0, 0, 0), (0, 0, 1), 0.8)
    delta = MASS * G / 1e7  # start at the resting overlap
    v0 = 1.0
    m = DemModel([Clump.sphere(RADIUS, DENSITY)], [0], [[0.1, 0.25, RADIUS - delta]], [[1, 0, 0, 0]],
                 [[v0, 0, 0]], [[0, v0 / (RADIUS - delta / 2), 0]], law, walls=walls, gravity=(0, 0, -G),
                 domain_lower=(0, 0, 0), domain_upper=(2.0, 0.5, 0.5))
    dt = m.stable_dt()
    times, speeds = [], []
    chunk = 50
    while m.time < 0.6:
        m.step(dt, chunk)
        times.append(m.time)
        speeds.append(float(m.velocity[0, 0]))
    t, v = np.array(times), np.array(speeds)
    slope = np.polyfit(t, v, 1)[0]
    expected = -5.0 / 7.0 * mu_r * G
    print(f"rolling sphere: dv/dt = {slope:.5f} m/s^2, (5/7) mu_r g = {expected:.5f}")
    # 0.5 %: the tangential spring's start-up oscillation averaged over the fit, plus O(delta/R)
    assert abs(slope / expected - 1.0) < 0.005
    # rolling, not sliding: the contact point is at rest to 1e-3 of the speed
    w = float(m.omega[0, 1])
    assert abs(v[-1] - w * RADIUS) < 1e-3 * v[-1]


def _pressed_pair(skin, velocity):
    """Two spheres pressed together along z with a tangential load under the Coulomb limit, all moving
    at ``velocity``: the shear history alone holds the tangential load."""
    law = ContactLaw(model="hooke", kn=1e6, kt=8e5, restitution=0.3, friction=0.5)
    normal, tangential = 20.0, 6.0  # N; 6 < 0.5 * 20
    delta = normal / 1e6
    a = np.array([0.2, 0.3, 0.3])
    b = a + [0.0, 0.0, 2 * RADIUS - delta]
    m = DemModel([Clump.sphere(RADIUS, DENSITY)], [0, 0], [a, b], [[1, 0, 0, 0]] * 2, [velocity] * 2,
                 np.zeros((2, 3)), law, gravity=(0, 0, 0), domain_lower=(0, 0, 0), domain_upper=(1.2, 1.2, 0.6),
                 skin=skin)
    # the tangential contact force acts at the contact point, a = R - delta/2 from each centre: the held
    # torques cancel its moment, so that the spheres neither roll on each other nor spin
    arm = RADIUS - delta / 2
    m.set_external([[tangential, 0, normal], [-tangential, 0, -normal]], [[0, tangential * arm, 0]] * 2)
    return m


def test_shear_history_survives_verlet_list_rebuilds():
    """The same sticking contact, moving through the box: with a list rebuilt every few steps and with
    a skin so wide that it is never rebuilt, the relative motion and the forces are the same."""
    velocity = [1.6, 1.0, 0.0]  # a rebuild every ~70 steps
    moving = _pressed_pair(None, velocity)  # skin r/2: rebuilt every r/4 of travel
    wide = _pressed_pair(0.9, velocity)
    dt = moving.stable_dt()
    worst_gap = 0.0
    worst_force = 0.0
    for _ in range(60):
        moving.step(dt, 25)
        wide.step(dt, 25)
        rel_m = np.asarray(moving.position[1] - moving.position[0])
        rel_w = np.asarray(wide.position[1] - wide.position[0])
        worst_gap = max(worst_gap, float(np.abs(rel_m - rel_w).max()))
        worst_force = max(worst_force, float(np.abs(moving.contact_force - wide.contact_force).max()))
    assert moving.rebuilds >= 8 and wide.rebuilds == 0
    print(f"shear history: {moving.rebuilds} rebuilds, |d rel| {worst_gap:.2e} m, |dF| {worst_force:.2e} N")
    # both runs do the same arithmetic on the one pair: equal to round-off of the positions (x ~ 1 m)
    assert worst_gap < 1e-12
    assert worst_force < 1e-6  # N, against a 6 N tangential load
    # the history carries the load: the contact's tangential force on body 0 balances the applied 6 N,
    # to 1 %: held by constant loads, the pair slowly starts to roll on itself (an unstable mode that
    # grows from round-off, 0.4 % of the load after these 1500 steps)
    assert abs(float(moving.contact_force[0, 0]) + 6.0) < 0.06


def test_periodic_contact_equals_the_same_contact_inside_the_box():
    """An oblique, frictional, spinning collision across the periodic x boundary and the same one in the
    middle of the box (same model, far apart in y): forces, torques and relative motion agree."""
    length = 0.5
    law = ContactLaw(model="hertz", youngs_modulus=5e7, restitution=0.4, friction=0.4)
    walls = Walls()
    walls.periodic = np.array([True, False, False])
    offset = np.array([2 * RADIUS + 0.002, 0.012, -0.006])  # 3.7 mm apart, closing at 0.7 m/s
    across = np.array([length - 0.5 * offset[0] + 0.001, 0.1, 0.3])
    inside = np.array([0.2, 0.35, 0.3])
    pos = [across, across + offset, inside, inside + offset]
    pos[1] = pos[1] - [length, 0, 0]  # wrapped into the box
    v = [[0.3, -0.1, 0.05], [-0.4, 0.2, 0.0]] * 2
    w = [[2.0, -1.0, 5.0], [0.0, 3.0, -4.0]] * 2
    m = DemModel([Clump.sphere(RADIUS, DENSITY)], [0] * 4, pos, [[1, 0, 0, 0]] * 4, v, w, law, walls=walls,
                 gravity=(0, 0, 0), domain_lower=(0, 0, 0), domain_upper=(length, 0.5, 0.6))
    assert abs(m.position[0, 0] - m.position[1, 0]) > 0.5 * length  # the first pair straddles the boundary
    dt = m.stable_dt()
    peak = 0.0
    worst = 0.0
    worst_torque = 0.0
    worst_rel = 0.0
    for _ in range(400):
        m.step(dt)
        f = np.asarray(m.contact_force)
        tq = np.asarray(m.contact_torque)
        peak = max(peak, float(np.abs(f).max()))
        worst = max(worst, float(np.abs(f[:2] - f[2:]).max()))
        worst_torque = max(worst_torque, float(np.abs(tq[:2] - tq[2:]).max()))
        p = np.asarray(m.position)
        rel = p[1] - p[0]
        rel[0] -= length * round(rel[0] / length)  # the minimum image of the straddling pair
        worst_rel = max(worst_rel, float(np.abs(rel - (p[3] - p[2])).max()))
    assert peak > 1.0  # they did collide (N)
    print(f"periodic pair: peak force {peak:.3g} N, |dF| {worst:.2e} N, |dN| {worst_torque:.2e} N m, "
          f"|d rel| {worst_rel:.2e} m")
    # the two pairs differ only in the rounding of positions shifted by L (1e-16 m of 0.5 m): the
    # contact force is k_n delta ~ 1e4 N/m x 1e-16 m plus what that seeds over the collision
    assert worst < 1e-8 * peak
    assert worst_torque < 1e-8 * peak * RADIUS
    assert worst_rel < 1e-12
