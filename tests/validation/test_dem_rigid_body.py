"""Torque-free asymmetric body (Euler's equations) and a free cloud of colliding clumps.

References: Landau & Lifshitz, Mechanics, sect. 37 (elliptic-function solution of the
free asymmetric top); shared reference README (principal moments (1, 2, 3),
omega0 = (0.1, 1, 0.1): omega_2 changes sign every 11.498 time units).
"""

import math

import numpy as np
import pytest
from scipy.special import ellipk

from coupler.native.dem import Clump, ContactLaw, DemModel
from coupler.native.dem.walls import Walls


def _top(dt_steps: int, dt: float):
    body = Clump(np.zeros((1, 3)), np.array([0.01]), 1.0, np.array([1.0, 2.0, 3.0]))
    law = ContactLaw(kn=1.0, kt=1.0)
    model = DemModel([body], [0], [[0.5, 0.5, 0.5]], [[1, 0, 0, 0]], [[0, 0, 0]], [[0.1, 1.0, 0.1]], law,
                     gravity=(0, 0, 0), domain_lower=(0, 0, 0), domain_upper=(1, 1, 1))
    return model


def _flip_half_period(inertia, omega0):
    i1, i2, i3 = inertia
    l2 = sum((i * w) ** 2 for i, w in zip(inertia, omega0, strict=True))
    e2 = sum(i * w * w for i, w in zip(inertia, omega0, strict=True))
    assert l2 > e2 * i2  # the case treated here: omega_3 keeps its sign, omega_2 = sn(...)
    lam = math.sqrt((i3 - i2) * (l2 - e2 * i1) / (i1 * i2 * i3))
    m = (i2 - i1) * (e2 * i3 - l2) / ((i3 - i2) * (l2 - e2 * i1))
    return 2.0 * ellipk(m) / lam  # omega_2 ~ sn(lambda t, k): sign change every 2K / lambda


def test_torque_free_top_conserves_and_flips():
    dt = 1.0e-3
    n_steps = 100_000
    model = _top(n_steps, dt)
    e0 = model.kinetic_energy()
    l0 = model.angular_momentum() - np.cross(model.position, model.mass[:, None] * model.velocity).sum(axis=0)
    w2 = [model.omega_body[0, 1]]
    chunk = 100
    for _ in range(n_steps // chunk):
        model.step(dt, chunk)
        w2.append(model.omega_body[0, 1])
    l1 = model.angular_momentum()
    e1 = model.kinetic_energy()
    assert abs(e1 - e0) <= 1e-6 * e0
    assert abs(np.linalg.norm(l1) - np.linalg.norm(l0)) <= 1e-6 * np.linalg.norm(l0)
    direction = np.cross(l1 / np.linalg.norm(l1), l0 / np.linalg.norm(l0))
    assert np.linalg.norm(direction) <= 1e-6
    w2 = np.array(w2)
    t = np.arange(len(w2)) * chunk * dt
    k = np.nonzero(np.sign(w2[1:]) != np.sign(w2[:-1]))[0]
    crossings = t[k] - w2[k] * (t[k + 1] - t[k]) / (w2[k + 1] - w2[k])
    assert len(crossings) >= 6
    measured = float(np.mean(np.diff(crossings)))
    expected = _flip_half_period((1.0, 2.0, 3.0), (0.1, 1.0, 0.1))
    assert abs(expected - 11.498) < 0.01  # the reference value
    assert abs(measured - expected) <= 0.02 * expected, (measured, expected)


def _cloud(friction: float, seed: int = 3):
    rng = np.random.default_rng(seed)
    # three clump shapes of 2-4 touching / overlapping spheres (sum-of-spheres mass properties)
    clumps = []
    for offsets, radii in (
        ([[-0.01, 0, 0], [0.01, 0, 0]], [0.01, 0.01]),
        ([[-0.012, -0.004, 0], [0.012, -0.004, 0], [0.0, 0.008, 0]], [0.01, 0.01, 0.012]),
        ([[-0.015, 0, 0], [-0.005, 0, 0], [0.005, 0, 0.002], [0.015, 0, 0]], [0.008, 0.01, 0.01, 0.008]),
    ):
        c = np.array(offsets, float)
        r = np.array(radii, float)
        m = 2650 * 4 / 3 * np.pi * r**3
        com = (m[:, None] * c).sum(0) / m.sum()
        c = c - com
        inertia = sum(mi * (np.dot(ci, ci) * np.eye(3) - np.outer(ci, ci)) + 0.4 * mi * ri**2 * np.eye(3)
                      for mi, ci, ri in zip(m, c, r, strict=True))
        moments, axes = np.linalg.eigh(inertia)
        if np.linalg.det(axes) < 0:
            axes[:, 0] *= -1
        clumps.append(Clump(c @ axes, r, float(m.sum()), moments))
    n = 24
    grid = np.array([(i, j, k) for i in range(3) for j in range(2) for k in range(4)], float)
    position = 0.3 + 0.045 * grid + rng.uniform(-0.005, 0.005, (n, 3))
    centre = position.mean(axis=0)
    velocity = -6.0 * (position - centre) + rng.normal(0, 0.2, (n, 3))
    omega = rng.normal(0, 5.0, (n, 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    law = ContactLaw(kn=2.0e4, kt=1.5e4, restitution=0.6, friction=friction)
    return DemModel(clumps, rng.integers(0, 3, n), position, q, velocity, omega, law, walls=Walls(),
                    gravity=(0, 0, 0), domain_lower=(-1, -1, -1), domain_upper=(2, 2, 2), overlap_tolerance=1.0)


@pytest.mark.parametrize("friction", [0.0, 0.5])
def test_free_cloud_conserves_momenta(friction):
    model = _cloud(friction)
    p0 = model.linear_momentum()
    l0 = model.angular_momentum()
    p_scale = float(np.sum(model.mass * np.linalg.norm(model.velocity, axis=1)))
    l_scale = float(np.sum(np.linalg.norm(np.cross(model.position, model.mass[:, None] * model.velocity), axis=1))
                    + np.sum(np.linalg.norm(model.inertia_principal * model.omega_body, axis=1)))
    dt = model.stable_dt()
    e0 = model.kinetic_energy()
    contacts = 0
    for _ in range(60):
        model.step(dt, 50)
        contacts += len(model.contacts()[0])
    assert contacts > 20  # the clumps did collide (contacts seen at the 60 samples)
    assert model.kinetic_energy() < 0.95 * e0  # and dissipated energy (e = 0.6)
    p1 = model.linear_momentum()
    l1 = model.angular_momentum()
    assert np.linalg.norm(p1 - p0) <= 1e-10 * p_scale
    # Lever-arm convention: one contact point per pair (the middle of the overlap) for both
    # bodies, so pair forces exert no net torque and L is conserved to round-off, with
    # friction as well (the bound of this convention is round-off, asserted here).
    assert np.linalg.norm(l1 - l0) <= 1e-10 * l_scale
