"""Froude number along a flume: depth over the bed and mean speed of the water above it, per x.

For each x column of a fluid snapshot (the y direction averaged):

- the water surface ``eta = z_lower + sum_z alpha_water dz`` (the pores of the bed counted as water:
  the column's water volume per unit area, :func:`coupler.analysis.bed_stress.water_surface`);
- the bed top ``z_b``: the top face of the highest cell whose y-mean solid fraction exceeds
  ``solid_threshold`` (0.3 by default: a cell mostly inside grains) and that is joined to the floor
  by such cells with gaps of at most ``max_gap`` cells (2 by default): a grain carried up into the
  water, more than ``max_gap`` cells above the bed, is not the bed;
- the depth ``h = eta - z_b`` and the mean streamwise speed ``U`` of the water cells above the bed
  (``alpha_water > 1/2`` and solid fraction below the threshold);
- ``Fr = U / sqrt(g_n h)`` with ``g_n`` the gravity normal to the bed (``g cos t`` on a slope).

The flow over the bed is supercritical where ``Fr > 1``; the minimum over x is the number to watch
(a grain lifted into the water less than ``max_gap`` cells above the bed still counts as bed there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["FroudeProfile", "froude_profile"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FroudeProfile:
    """Per x column: ``x``, surface ``eta``, bed top ``bed``, depth ``h``, speed ``U``, ``froude`` (m, m/s, -)."""

    x: FloatArray
    eta: FloatArray
    bed: FloatArray
    h: FloatArray
    U: FloatArray
    froude: FloatArray


def froude_profile(
    x: FloatArray,
    z: FloatArray,
    alpha_water: FloatArray,
    velocity: FloatArray,
    solid_fraction: FloatArray | None,
    *,
    z_lower: float,
    g_normal: float,
    solid_threshold: float = 0.3,
    max_gap: int = 2,
) -> FroudeProfile:
    """The profile of one snapshot: ``alpha_water`` (nx, ny, nz), ``velocity`` (nx, ny, nz, 3) cell-centred."""
    alpha = np.asarray(alpha_water, dtype=np.float64)
    u = np.asarray(velocity, dtype=np.float64)[..., 0]
    solid = np.zeros_like(alpha) if solid_fraction is None else np.asarray(solid_fraction, dtype=np.float64)
    dz = float(z[1] - z[0])
    eta = z_lower + alpha.sum(axis=2).mean(axis=1) * dz
    column = solid.mean(axis=1)
    bed = np.full(len(x), z_lower)
    for i in range(len(x)):
        inside = np.flatnonzero(column[i] > solid_threshold)
        if inside.size and inside[0] <= max_gap:
            jumps = np.flatnonzero(np.diff(inside) > max_gap + 1)  # a run of more than max_gap empty cells
            top = inside[jumps[0]] if jumps.size else inside[-1]
            bed[i] = z[top] + 0.5 * dz
    wet = (alpha > 0.5) & (solid < solid_threshold) & (z[None, None, :] >= bed[:, None, None])
    count = wet.sum(axis=(1, 2))
    speed = np.where(count > 0, np.where(wet, u, 0.0).sum(axis=(1, 2)) / np.maximum(count, 1), 0.0)
    h = np.maximum(eta - bed, 0.0)
    froude = np.where(h > 0, speed / np.sqrt(g_normal * np.maximum(h, 1e-300)), 0.0)
    return FroudeProfile(np.asarray(x, dtype=np.float64), eta, bed, h, speed, froude)
