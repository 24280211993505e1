"""The dam-break criterion of issue 15, shared by the native and the interFoam dam-break tests.

Martin & Moyce (1952) normalised their own time axis ("so as to give ... the same time reading at
a finite extent of spread"), so their T has no true zero: a faithful model matches the *shape*
Z(T) after one bounded shift of time, matches the front *speed* (which needs no time origin),
and is near the data even unshifted. The data are the a = 2.25 in (0.05715 m) series of
Martin, J. C. & Moyce, W. J. (1952), Phil. Trans. R. Soc. A 244, 312-324, Fig. 3, copied from
/work/shared/reference/dam_break_martin_moyce_1952.csv (the tests do not read /work/shared).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: T = t sqrt(2 g / a), Z = z / a; a = 0.05715 m series, T <= 4.1
MARTIN_MOYCE_T = np.array([0.832, 1.219, 1.997, 2.547, 3.345, 4.034])
MARTIN_MOYCE_Z = np.array([1.217, 1.474, 2.292, 2.995, 4.134, 4.944])

#: the criterion's windows and bounds (issue 15, item 2)
FIT_WINDOW = (0.8, 3.4)  # data points whose T lies here enter the shift fit and the raw check
SHIFT_RANGE = (0.0, 0.3)  # the one time shift dT allowed
SPEED_Z = (2.3, 4.1)  # the front speed is measured between these front positions
MAX_SHIFTED_ERROR = 0.05
MAX_SPEED_ERROR = 0.07
MAX_RAW_ERROR = 0.20


@dataclass
class DamBreakScore:
    """How one simulated front ``Z(T)`` compares with Martin & Moyce."""

    shift: float  # fitted dT (-)
    shifted_errors: FloatArray  # |Z_sim(T - dT) / Z_exp - 1| at the fit points
    raw_errors: FloatArray  # |Z_sim(T) / Z_exp - 1| at the fit points
    speed_sim: float  # mean dZ/dT between SPEED_Z (-)
    speed_exp: float

    @property
    def speed_error(self) -> float:
        return abs(self.speed_sim / self.speed_exp - 1.0)

    def failures(self) -> list[str]:
        """The criteria not met (empty for a pass)."""
        out = []
        if np.max(self.shifted_errors) > MAX_SHIFTED_ERROR:
            out.append(f"shifted error {np.max(self.shifted_errors):.3f} > {MAX_SHIFTED_ERROR}")
        if not SHIFT_RANGE[0] < self.shift < SHIFT_RANGE[1]:
            out.append(f"shift {self.shift:.3f} at the end of {SHIFT_RANGE}")
        if self.speed_error > MAX_SPEED_ERROR:
            out.append(f"front speed error {self.speed_error:.3f} > {MAX_SPEED_ERROR}")
        if np.max(self.raw_errors) > MAX_RAW_ERROR:
            out.append(f"raw error {np.max(self.raw_errors):.3f} > {MAX_RAW_ERROR}")
        return out

    def __str__(self) -> str:
        return (
            f"dT = {self.shift:.3f}, shifted errors {np.round(self.shifted_errors, 4).tolist()}, raw errors "
            f"{np.round(self.raw_errors, 4).tolist()}, front speed {self.speed_sim:.4f} vs {self.speed_exp:.4f} "
            f"({100 * self.speed_error:.1f} %)"
        )


def passage_time(t: FloatArray, z: FloatArray, level: float) -> float:
    """First time at which the (non-decreasing in the mean) front ``z(t)`` reaches ``level``,
    linearly interpolated between the two samples around it."""
    above = np.flatnonzero(z >= level)
    if above.size == 0:
        return float("nan")
    i = int(above[0])
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - z[i - 1]) * (t[i] - t[i - 1]) / (z[i] - z[i - 1]))


def score(t_sim: FloatArray, z_sim: FloatArray) -> DamBreakScore:
    """Fit the one shift and measure every criterion for a front ``z_sim(t_sim)`` (both
    dimensionless, ``t_sim`` increasing)."""
    pick = (FIT_WINDOW[0] <= MARTIN_MOYCE_T) & (FIT_WINDOW[1] >= MARTIN_MOYCE_T)
    t_exp, z_exp = MARTIN_MOYCE_T[pick], MARTIN_MOYCE_Z[pick]

    def errors(shift: float) -> FloatArray:
        return np.abs(np.interp(t_exp - shift, t_sim, z_sim) / z_exp - 1.0)

    # the RMS relative error is cheap: a fine scan of the bounded interval, then a local refinement
    shifts = np.linspace(*SHIFT_RANGE, 3001)
    rms = np.array([np.sqrt(np.mean(errors(s) ** 2)) for s in shifts])
    shift = float(shifts[int(np.argmin(rms))])
    speed_sim = (SPEED_Z[1] - SPEED_Z[0]) / (
        passage_time(t_sim, z_sim, SPEED_Z[1]) - passage_time(t_sim, z_sim, SPEED_Z[0])
    )
    t_lo = float(np.interp(SPEED_Z[0], MARTIN_MOYCE_Z, MARTIN_MOYCE_T))
    t_hi = float(np.interp(SPEED_Z[1], MARTIN_MOYCE_Z, MARTIN_MOYCE_T))
    speed_exp = (SPEED_Z[1] - SPEED_Z[0]) / (t_hi - t_lo)
    return DamBreakScore(shift, errors(shift), errors(0.0), float(speed_sim), float(speed_exp))


def front_position(alpha_bottom: FloatArray, faces_x: FloatArray) -> float:
    """Distance (m) from the back wall to the far face of the farthest cell of the floor row whose
    water fraction exceeds 1/2 (``alpha_bottom`` over x, ``faces_x`` the x-faces)."""
    wet = np.flatnonzero(alpha_bottom > 0.5)
    return float(faces_x[wet[-1] + 1] - faces_x[0]) if wet.size else 0.0


@cache  # the 40-cell run serves the native and the interFoam dam-break tests of one session
def native_front(cells_across: int, cfl: float, t_end: float = 3.4, a: float = 0.05715) -> dict:
    """The native 2-D slab dam break: column a x 2a in a tank 4.25 a x 2.25 a, no-slip walls, open top,
    ``cells_across`` cells across a, run to ``T = t_end``. Returns T, Z, the relative change of the
    water volume and the extremes of the water fraction."""
    from coupler.native.fluid import FluidModel
    from coupler.native.fluid_boundaries import FluidBoundaries
    from coupler.native.free_surface import initial_water_fraction
    from coupler.native.grid import Grid

    n = cells_across
    h = a / n
    grid = Grid((0.0, 0.0, 0.0), (int(round(4.25 * n)), 1, int(round(2.25 * n))), (h, h, h), (False, True, False))
    bounds = FluidBoundaries.uniform("no_slip", y_min="periodic", y_max="periodic", z_max="atmosphere")
    alpha = initial_water_fraction(grid, None, ((0.0, -1.0, 0.0), (a, 1.0, 2.0 * a)))
    model = FluidModel(grid, bounds, alpha_ccc=alpha, advection="tvd", cfl=cfl)
    volume = model.water_volume()
    scale = np.sqrt(2.0 * 9.81 / a)
    faces = grid.faces(0)
    samples = [(0.0, front_position(model.alpha_ccc[:, :, 0].mean(axis=1), faces) / a)]
    alpha_min, alpha_max = 0.0, 1.0
    stop = t_end / scale
    while model.time < stop:
        model.step(min(model.stable_dt(), stop - model.time))
        samples.append((model.time * scale, front_position(model.alpha_ccc[:, :, 0].mean(axis=1), faces) / a))
        alpha_min = min(alpha_min, float(model.alpha_ccc.min()))
        alpha_max = max(alpha_max, float(model.alpha_ccc.max()))
    t_sim, z_sim = np.array(samples).T
    return {
        "T": t_sim, "Z": z_sim, "volume_change": abs(model.water_volume() - volume) / volume,
        "alpha_min": alpha_min, "alpha_max": alpha_max, "steps": model.steps,
    }
