"""Restitution of a head-on collision against the onset phase and the DEM step (issue 14 item 5).

Two 50 mm spheres of 2650 kg/m3 meet head-on at 2 m/s (Hooke k_n = 1e5 N/m; Hertz E = 5e7 Pa,
nu = 0.25), without gravity. The initial gap is swept over one step of approach (eight phases of the
onset within a step), for e = 0.1 ... 0.9, at dt = t_c/20 (the default) and t_c/50. Reference: the set
restitution, which is exact for the linear spring-dashpot (e = exp(-pi zeta / sqrt(1 - zeta^2))) and,
for LIGGGHTS's Hertz dashpot, exact to the ODE of the law within 1e-10 (checked by scipy in
tests/validation/test_dem_restitution_phase.py). Prints the worst and best relative error over the
phases and the cost of the sweep; the last line is ``RESULT dem_restitution_worst_error=<fraction>`` at
the default step (goal 0.01; 0.0042 with the step treatment of
``coupler.native.dem.contact_kernels.normal_force_step``, 0.1994 before it).

    python benchmarks/dem_restitution.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coupler.native.dem import Clump, ContactLaw, DemModel  # noqa: E402

RADIUS, DENSITY, SPEED = 0.025, 2650.0, 1.0
PHASES = 8


def collide(restitution: float, fraction: float, phase: float, model: str) -> float:
    """Restitution of one collision whose onset falls at ``phase`` (0..1) of a step."""
    law = ContactLaw(model=model, kn=1.0e5, kt=1.0e5 * 2 * 0.75 / 1.75, restitution=restitution, friction=0.5,
                     youngs_modulus=5e7, poisson_ratio=0.25)
    sphere = Clump.sphere(RADIUS, DENSITY)

    def build(gap: float) -> DemModel:
        x0 = 0.5 - RADIUS - gap / 2
        return DemModel([sphere], [0, 0], [[x0, 0.5, 0.5], [1 - x0, 0.5, 0.5]], [[1, 0, 0, 0]] * 2,
                        [[SPEED, 0, 0], [-SPEED, 0, 0]], np.zeros((2, 3)), law, gravity=(0, 0, 0),
                        domain_lower=(0, 0, 0), domain_upper=(1, 1, 1))

    dt = fraction * build(0.01).contact_duration(speed=2 * SPEED)
    m = build(0.01 + phase * 2 * SPEED * dt)
    touched = False
    for _ in range(100_000):
        m.step(dt)
        gap = float(m.position[1, 0] - m.position[0, 0]) - 2 * RADIUS
        touched |= gap < 0
        if touched and gap > 0:
            return float(m.velocity[1, 0] - m.velocity[0, 0]) / (2 * SPEED)
    raise RuntimeError("the spheres did not separate")


def main() -> None:
    worst_default = 0.0
    print(f"{'model':6s} {'e':>4s} {'dt':>7s} {'worst':>9s} {'best':>9s} {'cost (s)':>9s}")
    for model in ("hooke", "hertz"):
        for fraction in (1 / 20, 1 / 50):
            for e in (0.1, 0.3, 0.5, 0.7, 0.9):
                started = time.perf_counter()
                errors = np.array([collide(e, fraction, p, model) / e - 1.0
                                   for p in np.arange(PHASES) / PHASES])
                cost = time.perf_counter() - started
                worst = errors[np.argmax(np.abs(errors))]
                best = errors[np.argmin(np.abs(errors))]
                if fraction == 1 / 20:
                    worst_default = max(worst_default, abs(worst))
                print(f"{model:6s} {e:4.1f} t_c/{round(1 / fraction):<3d} {100 * worst:+8.2f}% {100 * best:+8.2f}% "
                      f"{cost:9.3f}")
    print(f"RESULT dem_restitution_worst_error={worst_default:.4f}")


if __name__ == "__main__":
    main()
