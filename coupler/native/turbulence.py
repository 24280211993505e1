"""Sub-grid turbulence closure of the one-fluid LES: the Smagorinsky model (Eq. (A.3.30)).

    nu_t = (C_s Delta)^2 |S|,   |S| = sqrt(2 S_ij S_ij),   Delta = (dx dy dz)^(1/3)

The filter width of a 2-D slab (one cell across y) is ``sqrt(dx dz)``. The default constant
C_s = 0.1 is Deardorff's (1970) value for channel flow (Lilly's 0.17 holds for isotropic
turbulence); ``case.turbulence.smagorinsky_constant`` overrides it.

References
----------
Smagorinsky, J. (1963), Mon. Weather Rev. 91, 99-164.
Deardorff, J. W. (1970), J. Fluid Mech. 41, 453-480.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from coupler.errors import CaseError
from coupler.native import fluid_kernels as fk
from coupler.native.grid import Grid

__all__ = ["Smagorinsky", "turbulence_from_case"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Smagorinsky:
    """Smagorinsky closure with constant ``constant`` (-)."""

    constant: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 < self.constant <= 0.5:
            raise CaseError(f"turbulence: smagorinsky_constant: {self.constant} is outside (0, 0.5]")

    def filter_width(self, grid: Grid) -> float:
        """Delta (m): cube root of the cell volume, or ``sqrt(dx dz)`` for a one-cell-wide slab."""
        dx, dy, dz = grid.spacing
        if grid.shape[1] == 1:
            return float(np.sqrt(dx * dz))
        return float((dx * dy * dz) ** (1.0 / 3.0))

    def viscosity(self, grid: Grid, up: FloatArray, vp: FloatArray, wp: FloatArray) -> FloatArray:
        """nu_t at cell centres (m2/s) from padded face velocities (m/s)."""
        out = np.empty(grid.shape)
        length = self.constant * self.filter_width(grid)
        fk.smagorinsky_viscosity(up, vp, wp, *grid.spacing, length * length, out)
        return out


def turbulence_from_case(case: object) -> Smagorinsky | None:
    """The closure named by ``case.turbulence.model`` (None for ``none``)."""
    model = case.turbulence.model
    if model == "none":
        return None
    if model == "smagorinsky":
        return Smagorinsky(case.turbulence.smagorinsky_constant)
    raise CaseError(f"turbulence: model: '{model}' is not one of none, smagorinsky")
