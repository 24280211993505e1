"""The two DEM engines integrate one contact-free sphere under held fluid loads alike.

Issue 11's pairings differed by 1.3 % between the DEMs on either fluid (LIGGGHTS faster). This
takes the fluid out: one sphere of ``cases/settling_sphere.toml`` (10 mm, 2650 kg/m3, far from
the walls), a fluid force and torque written through the participant interface
(:data:`coupler.coupling.participant.BODY_WRITE`) and held over ``k`` DEM steps, on the native DEM
and on the real LIGGGHTS 3.8.

Reference: under a load held constant between exchanges the body's acceleration ``g + F/m`` and
angular acceleration ``T/I`` are piecewise constant, and velocity Verlet integrates a constant
acceleration exactly (``v = v0 + a t``, ``x = x0 + v0 t + a t^2 / 2``), so both engines must give
the closed form to round-off, through a load change and a shortened DEM step (what the loop does
at its start: :meth:`coupler.simulation.Simulation._align_dem`). The cause of the 1.3 %: LIGGGHTS's
``timestep`` command leaves fix multisphere's integration constants at the old step until a setup
run, and the coupled runs step with ``run N pre no`` (:meth:`coupler.liggghts.session.LiggghtsSession.set_timestep`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupler.case import load_case
from coupler.liggghts.participant import LiggghtsParticipant
from coupler.native.participants import NativeDem
from tests.conftest import CASES, require_liggghts

pytestmark = pytest.mark.liggghts

D, RHO_S = 0.01, 2650.0
MASS = RHO_S * math.pi / 6.0 * D**3
INERTIA = MASS * D**2 / 10.0  # solid sphere
START = np.array([0.02, 0.02, 0.08])
G = np.array([0.0, 0.0, -9.81])
K = 4  # DEM steps per exchange


@pytest.fixture
def engines(tmp_path):
    require_liggghts()
    case = load_case(CASES / "settling_sphere.toml",
                     ("domain.upper=[0.04, 0.04, 0.10]", f"grains.bodies[0].position={START.tolist()}"))
    native = NativeDem()
    native.initialize(case)
    liggghts = LiggghtsParticipant(tmp_path / "liggghts")
    liggghts.initialize(case)
    yield native, liggghts
    liggghts.finalize()


def _hold(engines, force, torque, h, exchanges):
    for dem in engines:
        dem.write("fluid_force", np.array([force]))
        dem.write("fluid_torque", np.array([torque]))
    for _ in range(exchanges):
        for dem in engines:
            dem.advance(K * h)


def test_held_loads_and_a_shortened_step_give_the_closed_form_on_both_engines(engines):
    native, liggghts = engines
    h = native.substep_dt()
    assert liggghts.substep_dt() == pytest.approx(h, rel=1e-12)  # one contact law, one step rule
    for dem in engines:
        assert dem.read("mass")[0] == pytest.approx(MASS, rel=1e-12)
        np.testing.assert_allclose(dem.read("inertia")[0], INERTIA, rtol=1e-12)

    # stage 1: a held load at the input's step; stage 2: another load, the step shortened by 7 %
    f1, t1 = np.array([1.0e-3, 0.0, 0.9 * MASS * 9.81]), np.array([1.0e-7, 0.0, 0.0])
    f2, t2 = np.array([-2.0e-3, 5.0e-4, 0.4 * MASS * 9.81]), np.array([0.0, -3.0e-7, 0.0])
    _hold(engines, f1, t1, h, 25)
    span1 = 25 * K * h
    h2 = 0.93 * h
    for dem in engines:
        dem.set_substep_dt(h2)
    _hold(engines, f2, t2, h2, 25)
    span2 = 25 * K * h2

    a1, a2 = G + f1 / MASS, G + f2 / MASS
    v1 = a1 * span1
    x1 = START + 0.5 * a1 * span1**2
    v = v1 + a2 * span2
    x = x1 + v1 * span2 + 0.5 * a2 * span2**2
    omega = (t1 * span1 + t2 * span2) / INERTIA
    for dem in engines:
        assert dem.time == pytest.approx(span1 + span2, rel=1e-12)
        np.testing.assert_allclose(dem.read("velocity")[0], v, rtol=0, atol=1e-12 * np.abs(v).max(),
                                   err_msg=dem.engine)
        np.testing.assert_allclose(dem.read("position")[0] - START, x - START, rtol=0,
                                   atol=1e-11 * np.abs(x - START).max(), err_msg=dem.engine)
        np.testing.assert_allclose(dem.read("omega")[0], omega, rtol=0, atol=1e-11 * np.abs(omega).max(),
                                   err_msg=dem.engine)
        np.testing.assert_allclose(dem.read("contact_force")[0], 0.0, atol=1e-12 * MASS * 9.81)
    q_native, q_liggghts = native.read("quaternion")[0], liggghts.read("quaternion")[0]
    assert 1.0 - abs(float(q_native @ q_liggghts)) < 1e-14


def test_a_drag_like_load_settles_both_engines_to_the_same_speed(engines):
    """The coupled loop's pattern: each exchange's load from the velocity just read (F = -c v + B)."""
    native, liggghts = engines
    h = 0.97 * native.substep_dt()  # shortened, as the loop does
    for dem in engines:
        dem.set_substep_dt(h)
    u_terminal = 0.17
    buoyancy = MASS * 9.81 * 0.4
    c = (MASS * 9.81 - buoyancy) / u_terminal
    for _ in range(400):
        for dem in engines:
            w = dem.read("velocity")[0, 2]
            dem.write("fluid_force", np.array([[0.0, 0.0, -c * w + buoyancy]]))
            dem.write("fluid_torque", np.zeros((1, 3)))
            dem.advance(K * h)
    w_native, w_liggghts = native.read("velocity")[0, 2], liggghts.read("velocity")[0, 2]
    assert w_native == pytest.approx(-u_terminal, rel=2e-3)  # 400 exchanges = 7 relaxation times
    assert abs(w_liggghts / w_native - 1.0) < 1e-12
    np.testing.assert_allclose(liggghts.read("position"), native.read("position"), rtol=0, atol=1e-14)
