"""Restitution of a head-on collision whatever the onset phase within a step (issue 14 item 5).

Oracle: the definition of the coefficient of restitution, e = -v_out / v_in, with both relative
normal speeds measured from the trajectory (finite differences of the gap while the spheres fly
free, before and after the contact), against the set e. For the linear spring-dashpot the set
e is the exact restitution of the law, e = exp(-pi zeta / sqrt(1 - zeta^2)) (e.g. Schwager &
Poeschel 2008, Phys. Rev. E 78, 051304). For the Hertz law with the LIGGGHTS dashpot
gamma = 2 sqrt(5/6) zeta sqrt(S_n m*) the restitution of the law is written here from the
literature (Tsuji et al. 1992; Thornton et al. 2013, Powder Technol. 233, 30) and integrated by
scipy with a tight tolerance: the reference does not use the DEM code.

Tolerance 1 %: the acceptance of issue 14 item 5, for e in [0.1, 0.9], at the default step t_c/20
and at the step of the shipped case (t_c/37.9, shortened by its output interval).
"""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from coupler.cli import main as coupler_main
from coupler.native.dem import Clump, ContactLaw, DemModel
from coupler.results import ResultsReader

CASES = Path(__file__).resolve().parents[2] / "cases"
RADIUS, DENSITY, SPEED = 0.025, 2650.0, 1.0  # m, kg/m3, m/s of each sphere
KN, YOUNG, POISSON = 1.0e5, 5.0e7, 0.25
RESTITUTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)
PHASES = 12
TOLERANCE = 0.01


def hertz_restitution(e_set: float, speed: float) -> float:
    """Restitution of the Hertz law with the LIGGGHTS (Tsuji-type) dashpot, by scipy.

    m* x'' = -(4/3 E* sqrt(R* x) x + 2 sqrt(5/6) zeta sqrt(2 E* sqrt(R* x) m*) x'), zeta from e by
    the linear-oscillator relation zeta = -ln e / sqrt(pi^2 + ln^2 e); E* = E / (2 (1 - nu^2)) for two
    equal materials, R* = R / 2, m* = m / 2.
    """
    mass = DENSITY * 4.0 / 3.0 * math.pi * RADIUS**3
    m_eff, r_eff = mass / 2.0, RADIUS / 2.0
    e_star = YOUNG / (2.0 * (1.0 - POISSON**2))
    log_e = math.log(e_set)
    zeta = -log_e / math.sqrt(math.pi**2 + log_e**2)

    def rhs(_t, y):
        x, v = max(y[0], 0.0), y[1]
        stiff = 2.0 * e_star * math.sqrt(r_eff * x)
        force = 2.0 / 3.0 * stiff * x + 2.0 * math.sqrt(5.0 / 6.0) * zeta * math.sqrt(stiff * m_eff) * v
        return [v, -force / m_eff]

    def closed(_t, y):
        return y[0]

    closed.terminal = True
    closed.direction = -1
    sol = solve_ivp(rhs, (0.0, 1.0), [0.0, speed], events=closed, rtol=1e-11, atol=1e-15, method="DOP853",
                    first_step=1e-9)
    return -float(sol.y_events[0][0][1]) / speed


def measured_restitution(model: str, e_set: float, dt_of, phase: float) -> float:
    """e = -v_out / v_in from the gap trajectory; the onset falls at ``phase`` (0..1) of a step."""
    law = ContactLaw(model=model, kn=KN, kt=KN * 2 * 0.75 / 1.75, restitution=e_set, friction=0.5,
                     youngs_modulus=YOUNG, poisson_ratio=POISSON)
    sphere = Clump.sphere(RADIUS, DENSITY)

    def build(gap: float) -> DemModel:
        x0 = 0.5 - RADIUS - gap / 2
        return DemModel([sphere], [0, 0], [[x0, 0.5, 0.5], [1 - x0, 0.5, 0.5]], [[1, 0, 0, 0]] * 2,
                        [[SPEED, 0, 0], [-SPEED, 0, 0]], np.zeros((2, 3)), law, gravity=(0, 0, 0),
                        domain_lower=(0, 0, 0), domain_upper=(1, 1, 1))

    probe = build(0.01)
    dt = dt_of(probe)
    t_c = probe.contact_duration(speed=2 * SPEED)
    m = build(0.01 + phase * 2 * SPEED * dt)

    def gap() -> float:
        return float(m.position[1, 0] - m.position[0, 0]) - 2 * RADIUS

    g0 = gap()
    m.step(dt)
    v_in = -(gap() - g0) / dt
    # through the contact and well past it, then the free separation speed over ten steps
    m.step(dt, int((0.01 / (2 * SPEED) + 2.0 * t_c) / dt))
    assert gap() > 0.0
    g1 = gap()
    m.step(dt, 10)
    v_out = (gap() - g1) / (10 * dt)
    return v_out / v_in


def default_step(model: DemModel) -> float:
    """The step the DEM takes by default: t_c/20 of its own contact duration (Hertz: at the impact
    speed it estimates from the body speeds)."""
    return model.stable_dt()


def shipped_step(model: DemModel) -> float:
    """The step of cases/collision_pair.toml relative to t_c: t_c/37.9 (its output interval)."""
    return model.contact_duration(speed=2 * SPEED) / 37.9


@pytest.mark.parametrize("model", ["hooke", "hertz"])
@pytest.mark.parametrize("step_of", [default_step, shipped_step], ids=["t_c/20", "t_c/37.9"])
def test_restitution_within_one_percent_at_every_onset_phase(model, step_of):
    worst = 0.0
    for e_set in RESTITUTIONS:
        reference = e_set if model == "hooke" else hertz_restitution(e_set, 2 * SPEED)
        for phase in np.arange(PHASES) / PHASES:
            e = measured_restitution(model, e_set, step_of, phase)
            error = e / reference - 1.0
            worst = max(worst, abs(error))
            assert abs(error) <= TOLERANCE, (model, e_set, phase, e, reference)
    assert worst > 0.0


def test_hertz_reference_is_the_set_restitution():
    """The LIGGGHTS Hertz dashpot gives the set e at any impact speed (the ODE of the law, by scipy,
    to its tolerance), so the sweep's 1 % is also 1 % of the set value."""
    for e_set in RESTITUTIONS:
        for speed in (0.5, 2.0):
            assert abs(hertz_restitution(e_set, speed) / e_set - 1.0) < 1e-7


def test_shipped_collision_pair_through_the_runner(tmp_path):
    """``coupler run cases/collision_pair.toml --out DIR``: e within 1 % of its 0.5.

    As shipped except that VTK is off and the run ends at 0.03 s, 4 ms after the spheres part
    (the whole run with VTK takes 12 s here); the step, shortened by the output interval to
    2.5e-5 s = t_c/37.9, is the shipped one."""
    argv = ["run", str(CASES / "collision_pair.toml"), "--out", str(tmp_path), "--set", "output.vtk=false",
            "--set", "time.end=0.03"]
    assert coupler_main(argv) == 0
    with ResultsReader(tmp_path / "results.h5") as r:
        t = np.asarray(r.time)
        x = np.asarray(r.bodies("position"))[:, :, 0]
    gap = x[:, 1] - x[:, 0] - 0.05
    assert gap[0] > 0 and gap.min() < 0 and gap[-1] > 0
    first_contact = int(np.argmax(gap < 0))
    last_contact = len(gap) - 1 - int(np.argmax(gap[::-1] < 0))
    v_in = -(gap[first_contact - 2] - gap[0]) / (t[first_contact - 2] - t[0])
    v_out = (gap[-1] - gap[last_contact + 2]) / (t[-1] - t[last_contact + 2])
    assert v_in == pytest.approx(2.0, rel=1e-9)
    assert abs(v_out / v_in / 0.5 - 1.0) <= TOLERANCE, v_out / v_in
