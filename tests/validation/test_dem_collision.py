"""Head-on collision of two spheres: restitution and contact duration, whatever the onset phase.

References (written here, not taken from coupler.contact_law):

* linear spring-dashpot (Hooke, the thesis's Voigt model): a contact started at zero
  overlap ends with ``e = exp(-pi zeta / sqrt(1 - zeta^2))`` after
  ``t_c = pi / sqrt(k/m* - (c/2m*)^2)``, ``c = 2 zeta sqrt(k m*)`` (Schwager & Poeschel 2007,
  Granular Matter 9:465): the restitution set in the case is the one to measure;
* Hertz with the LIGGGHTS 3.8 dashpot (``gran model hertz`` docs; Tsuji et al. 1992,
  Powder Technol. 71:239): ``m* x'' = -(4/3 E* sqrt(R*) x^(3/2) + gamma sqrt(2 E* sqrt(R*) m*) x^(1/4) x')``,
  ``gamma = -2 sqrt(5/6) ln e / sqrt(ln^2 e + pi^2)``, ``E* = E / (2 (1 - nu^2))``; its restitution
  is that of this ODE, integrated here with scipy to 1e-10.

Issue 14 item 5: within 1 % for e in [0.1, 0.9] at the default step (t_c/20) and at the step the
shipped case's output interval shortens it to, over a sweep of initial gaps that puts the onset of
contact at every phase of a step; and the shipped ``cases/collision_pair.toml`` run as shipped.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from coupler.case import load_case
from coupler.native.dem import Clump, ContactLaw, DemModel
from coupler.results import ResultsReader
from coupler.runner import run_case

CASES = Path(__file__).resolve().parents[2] / "cases"

RADIUS = 0.025  # m, D = 50 mm
DENSITY = 2650.0  # kg/m3
SPEED = 1.0  # m/s, each sphere, towards the other
MASS = DENSITY * 4 / 3 * math.pi * RADIUS**3
YOUNGS, POISSON = 5e7, 0.25
OUTPUT_INTERVAL = 5e-5  # s, the shipped case's: the step is shortened to interval / ceil(interval / dt)
PHASES = np.linspace(0.0, 1.0, 8, endpoint=False)  # onset at these fractions of a step
RESTITUTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)
TOLERANCE = 0.01  # issue 14 item 5


def zeta_of(e):
    """Linear dashpot damping ratio for restitution e (Schwager & Poeschel 2007)."""
    return -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)


def hooke_duration(k, m_eff, e):
    zeta = zeta_of(e)
    c = 2 * zeta * math.sqrt(k * m_eff)
    return math.pi / math.sqrt(k / m_eff - (c / (2 * m_eff)) ** 2)


def hertz_restitution(e, speed):
    """Restitution of the Hertz + LIGGGHTS-dashpot ODE for two spheres (R, rho) at relative ``speed``."""
    m_eff, r_eff = MASS / 2, RADIUS / 2
    e_star = YOUNGS / (2 * (1 - POISSON**2))
    beta = math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)
    k = 4 / 3 * e_star * math.sqrt(r_eff)
    c = -2 * math.sqrt(5 / 6) * beta * math.sqrt(2 * e_star * math.sqrt(r_eff) * m_eff)

    def rhs(_t, y):
        x = max(y[0], 0.0)
        return [y[1], -(k * x**1.5 + c * x**0.25 * y[1]) / m_eff]

    def apart(_t, y):
        return y[0]

    apart.terminal = True
    apart.direction = -1
    sol = solve_ivp(rhs, (0.0, 1.0), [0.0, speed], events=apart, rtol=1e-12, atol=1e-16, max_step=1e-6,
                    first_step=1e-9)
    return -sol.y_events[0][0][1] / speed


def _pair(law, gap):
    sphere = Clump.sphere(RADIUS, DENSITY)
    x0, x1 = 0.5 - RADIUS - gap / 2, 0.5 + RADIUS + gap / 2
    return DemModel([sphere], [0, 0], [[x0, 0.5, 0.5], [x1, 0.5, 0.5]], [[1, 0, 0, 0]] * 2,
                    [[SPEED, 0, 0], [-SPEED, 0, 0]], np.zeros((2, 3)), law, gravity=(0, 0, 0),
                    domain_lower=(0, 0, 0), domain_upper=(1, 1, 1))


def _law(model, e, kn=1.0e6):
    return ContactLaw(model=model, kn=kn, kt=kn * 2 * 0.75 / 1.75, restitution=e, friction=0.5,
                      youngs_modulus=YOUNGS, poisson_ratio=POISSON)


def _restitution_over_phases(model, e, shortened):
    """Measured e for onsets at every phase of ``PHASES``, at the default step or the shortened one."""
    law = _law(model, e)
    probe = _pair(law, 0.01)
    dt = probe.stable_dt()  # the default: t_c/20 of the step rule
    if shortened:
        dt = OUTPUT_INTERVAL / math.ceil(OUTPUT_INTERVAL / dt)
    t_c = probe.contact_duration()
    out = []
    for phase in PHASES:
        gap = (4.0 + phase) * 2 * SPEED * dt  # contact begins `phase` of a step after step 4
        m = _pair(law, gap)
        m.step(dt, int(math.ceil((4.0 + 2.0 * t_c / dt) + 10)))
        assert np.abs(m.contact_force).max() == 0.0  # apart: the collision is over
        out.append(float(m.velocity[1, 0] - m.velocity[0, 0]) / (2 * SPEED))
    return np.array(out), dt / t_c


def _cases(open_at_default, open_shortened=()):
    """(e, shortened) parameters; those not yet within 1 % are strict xfails (issue 14 item 5 open)."""
    reason = ("the sampled dashpot's O(dt^2) bias (-4.4 / -1.9 / -1.0 % for e = 0.1 / 0.3 / 0.5 Hooke at "
              "t_c/20); the implicit dashpot that removes it broke frictional piles (README, Limits)")
    out = []
    for e in RESTITUTIONS:
        for shortened in (False, True):
            is_open = e in (open_shortened if shortened else open_at_default)
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if is_open else []
            out.append(pytest.param(e, shortened, marks=marks,
                                    id=f"{e}-{'output_shortened_step' if shortened else 'default_step'}"))
    return out


@pytest.mark.parametrize(("e", "shortened"), _cases((0.1, 0.3), (0.1,)))
def test_hooke_restitution_within_1_percent_at_every_onset_phase(e, shortened):
    measured, fraction = _restitution_over_phases("hooke", e, shortened)
    error = measured / e - 1.0
    print(f"hooke e = {e}: dt = t_c/{1 / fraction:.1f}, error {error.min():+.4%} .. {error.max():+.4%}")
    assert np.all(np.abs(error) <= TOLERANCE), error


@pytest.mark.parametrize(("e", "shortened"), _cases((0.1, 0.3, 0.5)))
def test_hertz_restitution_within_1_percent_at_every_onset_phase(e, shortened):
    reference = hertz_restitution(e, 2 * SPEED)
    measured, fraction = _restitution_over_phases("hertz", e, shortened)
    error = measured / reference - 1.0
    print(f"hertz e = {e} (ODE {reference:.6f}): dt = t_c/{1 / fraction:.1f}, "
          f"error {error.min():+.4%} .. {error.max():+.4%}")
    assert np.all(np.abs(error) <= TOLERANCE), error


@pytest.mark.parametrize("restitution", [0.3, 0.5, 0.9])
def test_contact_duration_hooke(restitution):
    """Duration of the overlap (gap interpolated to zero at both ends) at t_c/50, within 2 %."""
    law = _law("hooke", restitution, kn=1.0e5)
    m = _pair(law, 0.1 - 2 * RADIUS)
    t_c = hooke_duration(1.0e5, MASS / 2, restitution)
    dt = 0.02 * t_c
    times, gaps = [0.0], [0.1 - 2 * RADIUS]
    while not (gaps[-1] > 0 and min(gaps) < 0):
        m.step(dt)
        times.append(m.time)
        gaps.append(float(m.position[1, 0] - m.position[0, 0]) - 2 * RADIUS)
        assert m.time < 1.0
    g, t = np.array(gaps), np.array(times)
    k_in, k_out = int(np.argmax(g < 0)), len(g) - 1
    t_in = t[k_in - 1] + (t[k_in] - t[k_in - 1]) * g[k_in - 1] / (g[k_in - 1] - g[k_in])
    t_out = t[k_out - 1] + (t[k_out] - t[k_out - 1]) * g[k_out - 1] / (g[k_out - 1] - g[k_out])
    # 2 %: the gap is linear between samples only to O(dt^2 k / m*) ~ (pi/50)^2 of the overlap
    assert abs((t_out - t_in) - t_c) <= 0.02 * t_c, (t_out - t_in, t_c)
    # head-on and frictional: no spin, no transverse motion
    assert np.abs(m.omega).max() < 1e-12
    assert np.abs(m.velocity[:, 1:]).max() < 1e-12


def test_shipped_collision_pair_gives_its_restitution(tmp_path):
    """``cases/collision_pair.toml`` through the runner of ``coupler run``: e = 0.5 within 1 %."""
    case = load_case(CASES / "collision_pair.toml")
    summary = run_case(case, tmp_path / "run")
    with ResultsReader(tmp_path / "run" / "results.h5") as r:
        v = r.bodies("velocity")
    e = float(v[-1, 1, 0] - v[-1, 0, 0]) / 2.0
    print(f"collision_pair as shipped: dt = {summary['dt_s']:.4g} s = t_c/{summary['t_c_s'] / summary['dt_s']:.1f}, "
          f"e = {e:.5f} (set 0.5)")
    assert abs(e / 0.5 - 1.0) <= TOLERANCE, e
