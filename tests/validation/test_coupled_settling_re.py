"""Settling at Re 10-30: a sphere in the closed box of ten Cate et al. (2002), against Schiller-Naumann.

ten Cate, Nieuwstad, Derksen & Van den Akker (2002, Phys. Fluids 14, 4012): a sphere of d = 15 mm
and rho_s = 1120 kg/m3 released from rest in a closed box 100 x 100 x 160 mm of silicone oil; cases
E3 (rho_f = 962 kg/m3, mu = 0.113 Pa s, Re about 12) and E4 (960 kg/m3, 0.058 Pa s, Re about 32).

Reference: the terminal velocity u_inf of Schiller & Naumann's drag law,
C_D = 24/Re (1 + 0.15 Re^0.687), times the wall factor of Di Felice (1996, Int. J. Multiphase Flow 22,
527) for a sphere on the axis of a tube, ((1 - lambda)/(1 - 0.33 lambda))^a, a = (3.3 + 0.085 Re) /
(1 + 0.1 Re). The square section is taken as the circle of equal area, lambda = d sqrt(pi) / (2 W)
= 0.133; with the hydraulic diameter W instead (lambda = 0.15) the reference is 2.7 % (E3) and
2.0 % (E4) lower. The box corrects u_inf by 18 % (E3) and 13 % (E4), so it cannot be left out.

Measured: the mean settling speed while the centre falls from 5 d to 3 d above the floor (the
velocity has levelled off; the floor is not yet felt). The sphere crosses cells on its way, so the
speed ripples by about 2 % per cell; the mean over the window takes the ripple out.

The density ratio 1.16 is below :data:`coupler.native.simulation.MIN_DENSITY_RATIO`, where
``coupler run`` refuses a case; these runs go through the one loop with that check off
(:func:`coupler.native.scenes.ten_cate_fall`) and stay bounded.
"""

from __future__ import annotations

import numpy as np
import pytest

from coupler.native.scenes import (
    TEN_CATE,
    TEN_CATE_SPHERE,
    di_felice_wall_factor,
    equivalent_tube_ratio,
    schiller_naumann_terminal_velocity,
    ten_cate_fall,
)

CELLS_PER_D = 8
TOLERANCE = 0.05


def settle(name: str, end: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (s), centre heights (m) and vertical velocities (m/s) of the ten Cate sphere, every step."""
    times, heights, speeds, sim = ten_cate_fall(name, CELLS_PER_D, end)
    assert np.all(np.isfinite(speeds))
    assert np.abs(sim.coupling.velocity[0, :2]).max() < 1e-6  # the fall stays on the axis
    return times, heights, speeds


def window_speed(t: np.ndarray, z: np.ndarray, upper: float, lower: float) -> float:
    """Mean settling speed while the centre falls from ``upper`` to ``lower`` (m/s), from the crossing times."""
    assert z[-1] < lower, f"the sphere did not reach {lower} m (at {z[-1]:.4f} m)"
    t_up = float(np.interp(-upper, -z, t))
    t_low = float(np.interp(-lower, -z, t))
    return (upper - lower) / (t_low - t_up)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "end"), [("E3", 1.25), ("E4", 1.02)])
def test_ten_cate_terminal_velocity_against_schiller_naumann_with_wall_factor(name: str, end: float):
    d = TEN_CATE_SPHERE["d"]
    width, depth, _ = TEN_CATE_SPHERE["box"]
    tc = TEN_CATE[name]
    u_inf, re_inf = schiller_naumann_terminal_velocity(d, TEN_CATE_SPHERE["rho_s"], tc["rho_f"], tc["mu"])
    lam = equivalent_tube_ratio(d, width, depth)
    expected = u_inf * di_felice_wall_factor(lam, re_inf)
    t, z, w = settle(name, end)
    measured = window_speed(t, z, 5.0 * d, 3.0 * d)
    # levelled off: the first and the second half of the window agree within 3 %
    first = window_speed(t, z, 5.0 * d, 4.0 * d)
    second = window_speed(t, z, 4.0 * d, 3.0 * d)
    re = tc["rho_f"] * measured * d / tc["mu"]
    print(
        f"\n{name}: measured {measured:.4f} m/s (Re {re:.1f}), Schiller-Naumann u_inf {u_inf:.4f} m/s "
        f"(Re {re_inf:.1f}) x Di Felice {di_felice_wall_factor(lam, re_inf):.3f} (lambda {lam:.3f}) = "
        f"{expected:.4f} m/s, ratio {measured / expected:.4f}; ten Cate's u_inf {tc['u_inf']} m/s; "
        f"window halves {first:.4f} / {second:.4f} m/s"
    )
    assert 10.0 <= re <= 35.0
    assert abs(second / first - 1.0) <= 0.03
    assert abs(measured / expected - 1.0) <= TOLERANCE, measured / expected
