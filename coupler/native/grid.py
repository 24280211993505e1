"""Uniform staggered (MAC) grid on a box.

Location convention (shared with ``coupler.native.solid``; keep it exactly):

* cell centres ``x_c[i] = lower_x + (i + 0.5) dx`` for ``i = 0 .. nx-1``;
* ``u_fcc`` has shape ``(nx+1, ny, nz)`` at x-faces ``x_f[i] = lower_x + i dx``;
* ``v_cfc`` has shape ``(nx, ny+1, nz)``, ``w_ccf`` has shape ``(nx, ny, nz+1)``;
* ``p_ccc``, ``rho_ccc``, ``alpha_ccc`` have shape ``(nx, ny, nz)``;
* along a periodic axis the last face equals the first.

The suffix of every array name spells its location per axis: ``c`` = cell centre,
``f`` = face (Oceananigans' convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from coupler.errors import CaseError

__all__ = ["Grid", "divergence_ccc"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Grid:
    """A uniform box grid with per-axis spacing.

    Parameters
    ----------
    lower : tuple of float
        Lower corner of the box (m).
    shape : tuple of int
        Number of cells ``(nx, ny, nz)``.
    spacing : tuple of float
        Cell size ``(dx, dy, dz)`` (m).
    periodic : tuple of bool
        Periodicity per axis.
    """

    lower: tuple[float, float, float]
    shape: tuple[int, int, int]
    spacing: tuple[float, float, float]
    periodic: tuple[bool, bool, bool] = (False, False, False)

    def __post_init__(self) -> None:
        if len(self.lower) != 3 or len(self.shape) != 3 or len(self.spacing) != 3 or len(self.periodic) != 3:
            raise CaseError("grid: lower, shape, spacing and periodic must each have 3 entries")
        object.__setattr__(self, "lower", tuple(float(v) for v in self.lower))
        object.__setattr__(self, "shape", tuple(int(v) for v in self.shape))
        object.__setattr__(self, "spacing", tuple(float(v) for v in self.spacing))
        object.__setattr__(self, "periodic", tuple(bool(v) for v in self.periodic))
        if min(self.shape) < 1:
            raise CaseError(f"grid: shape: every axis needs at least one cell, got {self.shape}")
        if min(self.spacing) <= 0.0:
            raise CaseError(f"grid: spacing: cell sizes must be positive, got {self.spacing}")

    @classmethod
    def from_case(cls, case: object) -> Grid:
        """Build the grid of ``case.domain``; periodic axes from ``case.boundaries``.

        Parameters
        ----------
        case : coupler.case.Case
            A validated case.

        Returns
        -------
        Grid
        """
        domain = case.domain
        boundaries = case.boundaries
        periodic = tuple(
            getattr(boundaries, f"{axis}_min").type == "periodic" for axis in ("x", "y", "z")
        )
        return cls(tuple(domain.lower), tuple(domain.shape), tuple(domain.cell_size), periodic)

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        nx, ny, nz = self.shape
        return nx * ny * nz

    @property
    def cell_volume(self) -> float:
        """Volume of one cell (m3)."""
        dx, dy, dz = self.spacing
        return dx * dy * dz

    @property
    def upper(self) -> tuple[float, float, float]:
        """Upper corner of the box (m)."""
        return tuple(lo + n * h for lo, n, h in zip(self.lower, self.shape, self.spacing, strict=True))

    def centres(self, axis: int) -> FloatArray:
        """Cell-centre coordinates along ``axis`` (m)."""
        n = self.shape[axis]
        return self.lower[axis] + (np.arange(n) + 0.5) * self.spacing[axis]

    def faces(self, axis: int) -> FloatArray:
        """Face coordinates along ``axis`` (m), ``n + 1`` values."""
        n = self.shape[axis]
        return self.lower[axis] + np.arange(n + 1) * self.spacing[axis]

    def face_shape(self, axis: int) -> tuple[int, int, int]:
        """Shape of the array of faces normal to ``axis``."""
        shape = list(self.shape)
        shape[axis] += 1
        return tuple(shape)

    def zeros_ccc(self) -> FloatArray:
        """A zero cell-centred field."""
        return np.zeros(self.shape)

    def zeros_faces(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Zero ``u_fcc, v_cfc, w_ccf``."""
        return tuple(np.zeros(self.face_shape(axis)) for axis in range(3))

    def mesh_ccc(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Cell-centre coordinates broadcast to ``shape`` (m)."""
        return np.meshgrid(self.centres(0), self.centres(1), self.centres(2), indexing="ij")

    def face_mesh(self, axis: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Coordinates of the faces normal to ``axis`` broadcast to their array shape (m)."""
        coords = [self.faces(a) if a == axis else self.centres(a) for a in range(3)]
        return np.meshgrid(*coords, indexing="ij")


def divergence_ccc(
    grid: Grid, u_fcc: FloatArray, v_cfc: FloatArray, w_ccf: FloatArray
) -> FloatArray:
    """Discrete divergence of a face velocity at cell centres (1/s).

    Notes
    -----
    ``div_ccc = (u[i+1]-u[i])/dx + (v[j+1]-v[j])/dy + (w[k+1]-w[k])/dz``, the left side of
    the continuity equation that the projection drives to zero (Eq. (A.4.1)).
    """
    dx, dy, dz = grid.spacing
    return (
        (u_fcc[1:] - u_fcc[:-1]) / dx
        + (v_cfc[:, 1:] - v_cfc[:, :-1]) / dy
        + (w_ccf[:, :, 1:] - w_ccf[:, :, :-1]) / dz
    )
