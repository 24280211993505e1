"""Water/air interface of the one-fluid model: volume-of-fluid transport and initial water.

The water fraction ``alpha_ccc`` is carried by ``d alpha/dt + div(alpha u) = 0`` with the
bounded, conservative flux-corrected scheme of :func:`coupler.native.fluid_kernels.vof_fct_update`
(upwind low-order flux plus a superbee antidiffusive flux limited by Zalesak's factors, the idea
of OpenFOAM's MULES). The mixture density and viscosity follow from it (Eq. (A.3.6)).
Surface tension (continuum surface force, Brackbill et al. 1992) is off by default: at flume
scale the Weber number is large.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from coupler.native import fluid_kernels as fk
from coupler.native.fluid_boundaries import FluidBoundaries, pad_cells
from coupler.native.grid import Grid

__all__ = ["VolumeOfFluid", "box_fraction_ccc", "initial_water_fraction"]

FloatArray = npt.NDArray[np.float64]


def _overlap_1d(cell_lo: FloatArray, h: float, lo: float, hi: float) -> FloatArray:
    return np.clip(np.minimum(cell_lo + h, hi) - np.maximum(cell_lo, lo), 0.0, h) / h


def box_fraction_ccc(grid: Grid, lower: tuple[float, float, float], upper: tuple[float, float, float]) -> FloatArray:
    """Exact fraction of each cell inside the box ``[lower, upper]`` (m)."""
    parts = [
        _overlap_1d(grid.faces(a)[:-1], grid.spacing[a], lower[a], upper[a]) for a in range(3)
    ]
    return parts[0][:, None, None] * parts[1][None, :, None] * parts[2][None, None, :]


def initial_water_fraction(
    grid: Grid,
    water_depth: float | None,
    water_region: tuple[tuple[float, float, float], tuple[float, float, float]] | None,
) -> FloatArray:
    """Initial water fraction: the layer ``z < lower_z + water_depth`` united with the box.

    Both are boxes, so the union fraction ``f_layer + f_box - f_both`` is exact.
    """
    big = 1e30
    alpha = np.zeros(grid.shape)
    layer = None
    if water_depth is not None:
        layer = ((-big, -big, -big), (big, big, grid.lower[2] + water_depth))
        alpha += box_fraction_ccc(grid, *layer)
    if water_region is not None:
        lo, hi = water_region
        alpha += box_fraction_ccc(grid, lo, hi)
        if layer is not None:
            both_hi = (hi[0], hi[1], min(hi[2], layer[1][2]))
            if both_hi[2] > lo[2]:
                alpha -= box_fraction_ccc(grid, lo, both_hi)
    return np.clip(alpha, 0.0, 1.0)


@dataclass
class VolumeOfFluid:
    """Bounded transport of the water fraction.

    Parameters
    ----------
    grid : Grid
    boundaries : FluidBoundaries
    limiter : int
        Limiter of the high-order flux (default superbee, compressive).
    """

    grid: Grid
    boundaries: FluidBoundaries
    limiter: int = fk.LIMITER_SUPERBEE

    def inflow_values(self) -> dict[tuple[int, bool], FloatArray]:
        values = {}
        for axis in range(3):
            for upper in (False, True):
                if self.boundaries.side(axis, upper).type == "inflow":
                    values[(axis, upper)] = self.boundaries.inflow_alpha(self.grid, axis, upper)
        return values

    def advance(
        self, alpha_ccc: FloatArray, u_fcc: FloatArray, v_cfc: FloatArray, w_ccf: FloatArray, dt: float
    ) -> tuple[FloatArray, tuple[FloatArray, FloatArray, FloatArray]]:
        """alpha^{n+1} (-) from alpha^n and the divergence-free face velocity (m/s) over dt (s).

        Returns
        -------
        alpha_ccc : (nx, ny, nz) array
        fluxes : (F_x, F_y, F_z)
            The water volume fluxes of the step through the x-, y- and z-faces (m/s): the
            momentum transport builds its mass fluxes from them (see
            :meth:`coupler.native.fluid.FluidModel.predict`).
        """
        ap = pad_cells(alpha_ccc, self.grid, self.boundaries, inflow_values=self.inflow_values())
        out = np.empty(self.grid.shape)
        fluxes = tuple(np.empty(self.grid.face_shape(axis)) for axis in range(3))
        periodic = np.array(self.grid.periodic, dtype=np.int64)
        fk.vof_fct_update(ap, u_fcc, v_cfc, w_ccf, dt, *self.grid.spacing, self.limiter, periodic, out, *fluxes)
        return out, fluxes

    def water_volume(self, alpha_ccc: FloatArray) -> float:
        """Total water volume (m3)."""
        return float(np.sum(alpha_ccc)) * self.grid.cell_volume

    def surface_tension_force(
        self, alpha_ccc: FloatArray, sigma: float, smoothing: int = 2
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Continuum surface force ``sigma kappa grad(alpha)`` on the faces (N/m3).

        Parameters
        ----------
        alpha_ccc : (nx, ny, nz) array
            Water fraction (-).
        sigma : float
            Surface tension coefficient (N/m).
        smoothing : int
            Passes of the (1, 2, 1) / 4 filter per axis applied to alpha before the curvature.

        Notes
        -----
        Brackbill, Kothe & Zemach (1992): normal ``n = grad(alpha_s) / |grad(alpha_s)|`` by central
        differences of a smoothed fraction ``alpha_s`` (the curvature of a sharp VOF field is
        noise), curvature ``kappa = -div(n)`` at cell centres, taken to a face as the mean of its
        two cells weighted by ``|grad(alpha_s)|`` (the cell nearer the interface counts more);
        the force ``sigma kappa_f (alpha_{i+1} - alpha_i) / h`` uses the face difference of the
        *unsmoothed* fraction, the same two-point difference as the pressure gradient, so that a
        discrete pressure jump can balance it exactly (balanced force, Francois et al. 2006,
        J. Comput. Phys. 213, 141-173).
        """
        grid = self.grid
        ap = pad_cells(alpha_ccc, grid, self.boundaries)[1:-1, 1:-1, 1:-1]
        smooth = ap.copy()
        active = [a for a in range(3) if grid.shape[a] > 1]
        for _ in range(smoothing):
            for a in active:
                edge = np.concatenate((np.take(smooth, [0], axis=a), smooth, np.take(smooth, [-1], axis=a)), axis=a)
                n = smooth.shape[a]
                lo = np.take(edge, np.arange(0, n), axis=a)
                mid = np.take(edge, np.arange(1, n + 1), axis=a)
                hi = np.take(edge, np.arange(2, n + 2), axis=a)
                smooth = 0.25 * lo + 0.5 * mid + 0.25 * hi
        grads = [
            np.gradient(smooth, grid.spacing[a], axis=a) if a in active else np.zeros_like(smooth) for a in range(3)
        ]
        magnitude = np.sqrt(sum(g * g for g in grads))
        norm = magnitude + 1e-12 / min(grid.spacing)
        normals = [g / norm for g in grads]
        kappa = -sum(np.gradient(normals[a], grid.spacing[a], axis=a) for a in active)
        forces = []
        for axis in range(3):
            lo = [slice(1, -1)] * 3
            hi = [slice(1, -1)] * 3
            lo[axis] = slice(0, -1)
            hi[axis] = slice(1, None)
            w_lo, w_hi = magnitude[tuple(lo)], magnitude[tuple(hi)]
            weight = w_lo + w_hi
            kappa_face = np.where(
                weight > 0.0,
                (w_lo * kappa[tuple(lo)] + w_hi * kappa[tuple(hi)]) / np.where(weight > 0.0, weight, 1.0),
                0.0,
            )
            grad_face = (ap[tuple(hi)] - ap[tuple(lo)]) / grid.spacing[axis]
            forces.append(sigma * kappa_face * grad_face)
        return tuple(forces)
