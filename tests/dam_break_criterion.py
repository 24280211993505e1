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
