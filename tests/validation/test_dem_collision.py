"""Head-on collision of two spheres: restitution and contact duration of the Voigt model.

Reference: linear spring-dashpot, e = exp(-pi zeta / sqrt(1 - zeta^2)),
t_c = pi / sqrt(k/m_eff - (c/2 m_eff)^2) (shared reference README; e.g. Schwager & Poeschel 2008).
"""

import math

import numpy as np
import pytest

from coupler.native.dem import Clump, ContactLaw, DemModel
from coupler.native.dem.contact import contact_duration_hooke

RADIUS = 0.025  # m, D = 50 mm
DENSITY = 2650.0  # kg/m3
SPEED = 1.0  # m/s, each sphere, towards the other


def _collide(restitution: float, fraction: float, model: str = "hooke"):
    law = ContactLaw(model=model, kn=1.0e5, kt=1.0e5 * 2 * 0.75 / 1.75, restitution=restitution, friction=0.5,
                     youngs_modulus=5e7, poisson_ratio=0.25)
    sphere = Clump.sphere(RADIUS, DENSITY)
    m = DemModel([sphere], [0, 0], [[0.45, 0.5, 0.5], [0.55, 0.5, 0.5]], [[1, 0, 0, 0]] * 2,
                 [[SPEED, 0, 0], [-SPEED, 0, 0]], np.zeros((2, 3)), law, gravity=(0, 0, 0),
                 domain_lower=(0, 0, 0), domain_upper=(1, 1, 1))
    dt = fraction * m.contact_duration(speed=2 * SPEED)
    times, gaps = [0.0], [0.1 - 2 * RADIUS]
    while True:
        m.step(dt)
        times.append(m.time)
        gaps.append(float(m.position[1, 0] - m.position[0, 0]) - 2 * RADIUS)
        if gaps[-1] > 0 and min(gaps) < 0:
            break
        assert m.time < 1.0
    g = np.array(gaps)
    t = np.array(times)
    k_in = int(np.argmax(g < 0))  # first step in contact
    k_out = len(g) - 1  # first step after separation
    t_in = t[k_in - 1] + (t[k_in] - t[k_in - 1]) * g[k_in - 1] / (g[k_in - 1] - g[k_in])
    t_out = t[k_out - 1] + (t[k_out] - t[k_out - 1]) * g[k_out - 1] / (g[k_out - 1] - g[k_out])
    e = float(m.velocity[1, 0] - m.velocity[0, 0]) / (2 * SPEED)
    return e, t_out - t_in, m


@pytest.mark.parametrize("restitution", [0.3, 0.5, 0.9])
def test_restitution_and_duration_hooke(restitution):
    # t_c/50; the sweep over onset phases at t_c/20 and t_c/37.9 is test_dem_restitution_phase.py
    e, duration, m = _collide(restitution, fraction=0.02)
    mass = DENSITY * 4 / 3 * math.pi * RADIUS**3
    t_c = contact_duration_hooke(1.0e5, mass / 2, restitution)
    assert abs(e - restitution) <= 0.01 * restitution, e
    assert abs(duration - t_c) <= 0.02 * t_c, (duration, t_c)
    # head-on and frictional: no spin, no transverse motion
    assert np.abs(m.omega).max() < 1e-12
    assert np.abs(m.velocity[:, 1:]).max() < 1e-12


def test_restitution_hertz():
    e, _, _ = _collide(0.5, fraction=0.05, model="hertz")
    # The LIGGGHTS Hertz dashpot (Tsuji-type, -2 sqrt(5/6) beta sqrt(S_n m)): the law's restitution is
    # the set e (scipy, test_dem_restitution_phase.py); 2 % is the tolerance this test always had.
    assert abs(e - 0.5) <= 0.02 * 0.5, e
