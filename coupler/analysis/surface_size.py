"""Surface grain size: the area-weighted diameter of the grains seen from above (thesis 6.3.7, Figs. 6-42 to 6-44).

The bed is rasterised from above on a square pixel grid of side ``pixel``: each pixel sees the
sphere (of a clump) whose upper surface z_c + sqrt(R^2 - r^2) is highest above it, and takes that
grain's equivalent diameter D. The surface mean size of a region is the mean of D over the
covered pixels in it, i.e. sum(D_i A_i) / sum(A_i) with A_i the area of grain i visible from
above (the thesis's "平面上に見える粒子の面積で重み付け平均をした径", over a 0.15 m square
at the channel centre). Pixels that see no moving grain (the fixed base) are left out; their
share is reported. The same raster gives the bed elevation map (top of the grains seen).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from coupler.analysis.run import RunData, quaternion_to_matrix

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["SurfaceRaster", "surface_raster", "surface_size_profile", "grain_spheres", "raster_of_run", "plot_surface"]

FloatArray = npt.NDArray[np.float64]


@dataclass
class SurfaceRaster:
    """The bed seen from above.

    Attributes
    ----------
    x, y : (nx,), (ny,) float
        m, pixel centres.
    height : (nx, ny) float
        m, elevation of the highest grain surface (``floor`` where none).
    diameter : (nx, ny) float
        m, equivalent diameter of the grain seen (NaN where none).
    body : (nx, ny) int
        Body seen (-1: none).
    """

    x: FloatArray
    y: FloatArray
    height: FloatArray
    diameter: FloatArray
    body: npt.NDArray[np.int64]
    floor: float
    time: float = 0.0

    @property
    def covered_fraction(self) -> float:
        return float(np.mean(self.body >= 0))

    def mean_size(self) -> float:
        """m, area-weighted mean diameter of the grains seen (NaN when none)."""
        d = self.diameter[self.body >= 0]
        return float(d.mean()) if d.size else float("nan")


def surface_raster(
    centres: FloatArray,
    radii: FloatArray,
    sphere_diameter: FloatArray,
    sphere_body: npt.ArrayLike,
    *,
    lower: tuple[float, float],
    upper: tuple[float, float],
    pixel: float,
    floor: float = 0.0,
) -> SurfaceRaster:
    """Rasterise spheres from above.

    Parameters
    ----------
    centres : (S, 3) float
        m, sphere centres.
    radii : (S,) float
        m.
    sphere_diameter : (S,) float
        m, the equivalent diameter of the grain each sphere belongs to.
    sphere_body : (S,) int
        The grain each sphere belongs to.
    lower, upper : (x, y)
        m, the rastered rectangle.
    pixel : float
        m, pixel side (the area error of a disc of radius R is about pixel / R).
    floor : float
        m, height of uncovered pixels.
    """
    nx = max(1, int(round((upper[0] - lower[0]) / pixel)))
    ny = max(1, int(round((upper[1] - lower[1]) / pixel)))
    hx = (upper[0] - lower[0]) / nx
    hy = (upper[1] - lower[1]) / ny
    x = lower[0] + hx * (np.arange(nx) + 0.5)
    y = lower[1] + hy * (np.arange(ny) + 0.5)
    height = np.full((nx, ny), -np.inf)
    diameter = np.full((nx, ny), np.nan)
    body = np.full((nx, ny), -1, dtype=np.int64)
    sb = np.asarray(sphere_body, dtype=np.int64)
    for c, r, d, b in zip(centres, radii, sphere_diameter, sb, strict=True):
        i0 = max(0, int(np.floor((c[0] - r - lower[0]) / hx)))
        i1 = min(nx, int(np.ceil((c[0] + r - lower[0]) / hx)) + 1)
        j0 = max(0, int(np.floor((c[1] - r - lower[1]) / hy)))
        j1 = min(ny, int(np.ceil((c[1] + r - lower[1]) / hy)) + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        dx = x[i0:i1, None] - c[0]
        dy = y[None, j0:j1] - c[1]
        rho2 = dx * dx + dy * dy
        inside = rho2 <= r * r
        top = np.where(inside, c[2] + np.sqrt(np.clip(r * r - rho2, 0.0, None)), -np.inf)
        block = height[i0:i1, j0:j1]
        higher = top > block
        block[higher] = top[higher]
        diameter[i0:i1, j0:j1][higher] = d
        body[i0:i1, j0:j1][higher] = b
    height[~np.isfinite(height)] = floor
    height = np.maximum(height, floor)
    return SurfaceRaster(x, y, height, diameter, body, floor)


def surface_size_profile(raster: SurfaceRaster, edges: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per x bin: area-weighted mean surface size (m), mean bed elevation (m), covered fraction."""
    size = np.full(len(edges) - 1, np.nan)
    bed = np.full(len(edges) - 1, np.nan)
    cover = np.zeros(len(edges) - 1)
    for k in range(len(edges) - 1):
        sel = (raster.x >= edges[k]) & (raster.x < edges[k + 1])
        if not sel.any():
            continue
        seen = raster.body[sel] >= 0
        bed[k] = float(raster.height[sel].mean())
        cover[k] = float(seen.mean())
        if seen.any():
            size[k] = float(raster.diameter[sel][seen].mean())
    return size, bed, cover


def grain_spheres(run: RunData, frame: int) -> tuple[FloatArray, FloatArray, npt.NDArray[np.int64]]:
    """Sphere centres (S, 3), radii (S,) and body ids (S,) of the grains inside the domain at a frame.

    The clump shapes are the case's grain templates (``coupler.grains.grain_templates``) placed by
    the stored pose; without a readable case each grain is its equivalent sphere. In a flume
    periodic in x the unwrapped positions are folded into the box (spheres cut by an end are
    repeated at the other end).
    """
    pos = run.body("position")[frame]
    quat = run.body("quaternion")[frame]
    diam = run.body("diameter")
    cls = run.body("class")
    alive = run.inside(frame)
    templates = None
    if run.case is not None:
        try:
            from coupler.grains import grain_templates

            templates = [t.grain.spheres_body for t in grain_templates(run.case)]
        except Exception:  # noqa: BLE001 - fall back to equivalent spheres
            templates = None
    centres, radii, bodies = [], [], []
    rot = quaternion_to_matrix(quat)
    for b in np.flatnonzero(alive):
        if templates is not None and 0 <= cls[b] < len(templates):
            sph = templates[cls[b]]
            centres.append(pos[b] + sph.centres @ rot[b].T)
            radii.append(sph.radii)
            bodies.append(np.full(len(sph.radii), b))
        else:
            centres.append(pos[b][None, :])
            radii.append(np.array([0.5 * diam[b]]))
            bodies.append(np.array([b]))
    if not centres:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64)
    c, r, b = np.concatenate(centres), np.concatenate(radii), np.concatenate(bodies).astype(np.int64)
    period = run.x_period
    if period is not None:
        # positions are unwrapped: fold them into the box, and repeat the spheres cut by an end
        lo = float(run.domain_bounds[0][0])
        c[:, 0] = lo + np.mod(c[:, 0] - lo, period)
        near_lo = c[:, 0] - r < lo
        near_hi = c[:, 0] + r > lo + period
        shift = np.zeros(3)
        shift[0] = period
        c = np.concatenate([c, c[near_lo] + shift, c[near_hi] - shift])
        r = np.concatenate([r, r[near_lo], r[near_hi]])
        b = np.concatenate([b, b[near_lo], b[near_hi]])
    return c, r, b


def raster_of_run(run: RunData, frame: int, pixel: float | None = None) -> SurfaceRaster:
    """The surface raster of a run's frame (pixel default: the smallest diameter / 8)."""
    lower, upper = run.domain_bounds
    diam = run.body("diameter")
    pixel = float(diam.min()) / 8.0 if pixel is None else pixel
    c, r, b = grain_spheres(run, frame)
    raster = surface_raster(
        c, r, diam[b], b, lower=(lower[0], lower[1]), upper=(upper[0], upper[1]), pixel=pixel, floor=run.floor
    )
    raster.time = float(run.time[frame])
    return raster


def plot_surface(raster: SurfaceRaster, edges: FloatArray) -> Figure:
    """Map of the surface grain size seen from above, and its area-weighted mean per x bin."""
    from coupler.analysis.figures import new_figure

    fig, (ax_map, ax_prof) = new_figure(2, 1, size=(8.0, 5.5))
    extent = (raster.x[0], raster.x[-1], raster.y[0], raster.y[-1])
    img = ax_map.imshow(1e3 * raster.diameter.T, origin="lower", extent=extent, cmap="viridis", aspect="equal")
    fig.colorbar(img, ax=ax_map, label="D seen from above (mm)")
    ax_map.set(xlabel="x (m)", ylabel="y (m)", title=f"surface grain size, t = {raster.time:.3g} s")
    size, _, _ = surface_size_profile(raster, edges)
    centres = 0.5 * (edges[1:] + edges[:-1])
    ax_prof.step(centres, 1e3 * size, where="mid", color="tab:brown")
    ax_prof.plot(centres, 1e3 * size, "o", color="tab:brown")
    ax_prof.set(xlabel="x (m)", ylabel="surface mean D (mm)", xlim=(edges[0], edges[-1]))
    return fig
