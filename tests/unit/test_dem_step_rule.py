"""One DEM step rule on both engines: a step between t_c/20 and t_c/5 is refused the same way.

Until issue 11 item 7 the native DEM refused steps above t_c/20 and the LIGGGHTS writer
only above t_c/5. The expected t_c here is the closed form of the linear spring-dashpot
(Schwager & Poeschel 2007, Granular Matter 9:465: t_c = pi / sqrt(k/m* - (c/2m*)^2),
c = 2 zeta sqrt(k m*), zeta = -ln e / sqrt(pi^2 + ln^2 e)) and of the elastic Hertz impact
(Johnson 1985, Contact Mechanics, sect. 11.4: t_c = 2.87 (m*^2 / (R* E*^2 v))^(1/5)),
written out here, not taken from coupler.contact_law.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from coupler.case import load_case
from coupler.errors import CaseError
from coupler.liggghts.writer import write_input
from coupler.native.dem import DemModel

CASES = Path(__file__).resolve().parents[2] / "cases"

RADIUS = 0.025  # m, collision_pair: D = 50 mm
DENSITY = 2650.0  # kg/m^3
MASS = DENSITY * 4.0 / 3.0 * math.pi * RADIUS**3


def hooke_contact_time(k: float, m_eff: float, e: float) -> float:
    """Linear spring-dashpot contact duration (Schwager & Poeschel 2007)."""
    zeta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)
    c = 2.0 * zeta * math.sqrt(k * m_eff)
    return math.pi / math.sqrt(k / m_eff - (c / (2.0 * m_eff)) ** 2)


def hertz_contact_time(youngs: float, poisson: float, r_eff: float, m_eff: float, v: float) -> float:
    """Elastic Hertz impact duration (Johnson 1985, 11.4), E* = E / (2 (1 - nu^2)) for one material."""
    e_star = youngs / (2.0 * (1.0 - poisson**2))
    return 2.87 * (m_eff**2 / (r_eff * e_star**2 * v)) ** 0.2


def _refusal(case, tmp_path: Path) -> tuple[str, str]:
    with pytest.raises(CaseError) as native:
        DemModel.from_case(case)
    with pytest.raises(CaseError) as liggghts:
        write_input(case, tmp_path / "liggghts")
    return str(native.value), str(liggghts.value)


def _numbers(message: str) -> tuple[float, float, float]:
    match = re.search(r"time\.dem_dt: (\S+) s exceeds the stable DEM step t_c/20 = (\S+) s \(t_c = (\S+) s\)",
                      message)
    assert match, message
    return tuple(float(x) for x in match.groups())


def test_hooke_step_between_tc20_and_tc5_is_refused_the_same_way_on_both_paths(tmp_path):
    t_c = hooke_contact_time(1.0e6, MASS / 2.0, 0.5)  # the shipped case: k_n 1e6 N/m, e = 0.5
    dt = 0.1 * t_c  # between t_c/20 and t_c/5: LIGGGHTS's writer used to accept it
    case = load_case(CASES / "collision_pair.toml", [f"time.dem_dt={dt!r}"])
    native, liggghts = _refusal(case, tmp_path)
    assert native == liggghts
    got_dt, got_limit, got_tc = _numbers(native)
    # the message prints four significant digits
    assert abs(got_dt / dt - 1.0) < 5e-4
    assert abs(got_tc / t_c - 1.0) < 5e-4
    assert abs(got_limit / (t_c / 20.0) - 1.0) < 5e-4


def test_hertz_step_between_tc20_and_tc5_is_refused_the_same_way_on_both_paths(tmp_path):
    overrides = ["contact.model=hertz", "contact.youngs_modulus=5e7", "contact.poisson_ratio=0.25"]
    # impact speed of the rule: the fastest body (1 m/s); no gravity in this case, so no free fall
    t_c = hertz_contact_time(5.0e7, 0.25, RADIUS / 2.0, MASS / 2.0, 1.0)
    dt = 0.1 * t_c
    case = load_case(CASES / "collision_pair.toml", [*overrides, f"time.dem_dt={dt!r}"])
    native, liggghts = _refusal(case, tmp_path)
    assert native == liggghts
    got_dt, got_limit, got_tc = _numbers(native)
    assert abs(got_tc / t_c - 1.0) < 5e-4
    assert abs(got_limit / (t_c / 20.0) - 1.0) < 5e-4


def test_a_step_at_the_limit_is_accepted_on_both_paths(tmp_path):
    t_c = hooke_contact_time(1.0e6, MASS / 2.0, 0.5)
    dt = 0.0499 * t_c
    case = load_case(CASES / "collision_pair.toml", [f"time.dem_dt={dt!r}"])
    model = DemModel.from_case(case)
    inp = write_input(case, tmp_path / "liggghts")
    assert model.case_time_step(case) == inp.dt == dt
    # the default step is the same fraction of the same t_c on both
    default = load_case(CASES / "collision_pair.toml")
    model = DemModel.from_case(default)
    inp = write_input(default, tmp_path / "default")
    assert abs(inp.dt / model.case_time_step(default) - 1.0) < 1e-14
    assert abs(inp.dt / (t_c / 20.0) - 1.0) < 1e-12


def test_coupler_run_refuses_the_same_way_on_both_engines(tmp_path):
    """Through the runner of ``coupler run``: native DEM and LIGGGHTS (refused before LIGGGHTS starts)."""
    from coupler.runner import run_case

    t_c = hooke_contact_time(1.0e6, MASS / 2.0, 0.5)
    messages = {}
    for engine in ("native", "external"):
        case = load_case(CASES / "collision_pair.toml", [f"time.dem_dt={0.1 * t_c!r}", f"coupling.backend={engine}"])
        with pytest.raises(CaseError) as refused:
            run_case(case, tmp_path / engine)
        messages[engine] = str(refused.value)
    assert messages["native"] == messages["external"]
    assert abs(_numbers(messages["native"])[2] / t_c - 1.0) < 5e-4
