"""A flat clump on an incline (gravity tilted by theta over a horizontal wall).

Reference: Coulomb block, sticks while tan(theta) <= mu, otherwise slides with
a = g (sin theta - mu cos theta) (shared reference README).
"""

import math

import numpy as np
import pytest

from coupler.native.dem import Clump, ContactLaw, DemModel
from coupler.native.dem.walls import Walls

G = 9.81
R = 0.01  # m


def flat_clump(density=2650.0):
    """3 x 3 touching spheres in the body x-y plane (sum of spheres: they do not overlap)."""
    offsets = np.array([(2 * R * i, 2 * R * j, 0.0) for i in (-1, 0, 1) for j in (-1, 0, 1)])
    ms = density * 4 / 3 * math.pi * R**3
    inertia = sum(ms * (np.dot(c, c) * np.eye(3) - np.outer(c, c)) + 0.4 * ms * R**2 * np.eye(3) for c in offsets)
    return Clump(offsets, np.full(9, R), 9 * ms, np.diag(inertia).copy())


def slide(theta, mu, t_end=0.25):
    walls = Walls()
    walls.add_plane("z_min", (0, 0, 0), (0, 0, 1), mu)
    law = ContactLaw(kn=2.0e5, kt=2.0e5 * 2 * 0.75 / 1.75, restitution=0.5, friction=mu, wall_friction=mu)
    g = (G * math.sin(theta), 0.0, -G * math.cos(theta))
    m = DemModel([flat_clump()], [0], [[0.2, 0.5, R]], [[1, 0, 0, 0]], [[0, 0, 0]], [[0, 0, 0]], law,
                 walls=walls, gravity=g, domain_lower=(0, 0, 0), domain_upper=(2.0, 1.0, 0.5))
    dt = m.stable_dt()
    times, xs, vs = [], [], []
    chunk = 20
    while m.time < t_end:
        m.step(dt, chunk)
        times.append(m.time)
        xs.append(float(m.position[0, 0]))
        vs.append(float(m.velocity[0, 0]))
    return np.array(times), np.array(xs), np.array(vs), m


@pytest.mark.parametrize("theta_deg, mu", [(30.0, 0.3), (20.0, 0.2)])
def test_slides_with_coulomb_acceleration(theta_deg, mu):
    theta = math.radians(theta_deg)
    assert math.tan(theta) > mu
    t, _, v, m = slide(theta, mu)
    late = t > 0.05  # after the contact settled
    a = np.polyfit(t[late], v[late], 1)[0]
    expected = G * (math.sin(theta) - mu * math.cos(theta))
    assert abs(a - expected) <= 0.02 * expected, (a, expected)
    assert abs(m.position[0, 2] - R) < 0.01 * R  # stays on the plane, flat


@pytest.mark.parametrize("ratio", [0.5, 0.9, 0.99])  # at exactly 1 the settling oscillation slips
def test_sticks_while_tan_theta_below_mu(ratio):
    mu = 0.5
    theta = math.atan(ratio * mu)
    t, x, v, _ = slide(theta, mu)
    creep = x[-1] - x[t > 0.05][0]  # elastic tangential spring: no slip after settling
    assert abs(creep) < 1e-6, creep
    assert abs(v[-1]) < 1e-4
