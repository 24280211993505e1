"""Gravel grains: rigid unions of overlapping spheres with exact mass properties.

A grain (thesis 6.3.6, appendix A.3.3) is a rigid clump of spheres. Its mass, centre
of mass and inertia tensor are those of the **union** of the spheres (overlaps counted
once, Eq. (A.3.126)); its principal axes come from the eigenproblem of the inertia
tensor (Eqs. (A.3.149)-(A.3.154)). Long axis = eigenvector of the smallest principal
moment, short axis = eigenvector of the largest.

Mass properties
---------------
* one sphere: closed form, exact to round-off;
* two overlapping spheres: closed form (the union is a solid of revolution whose
  cross-section radius is piecewise the radius of one sphere or the other; its
  moments are integrals of polynomials, done exactly);
* three or more spheres: column quadrature. The union's chord along x is exact in
  every column (merged sphere chords, with exact integrals of 1, x, x^2 along it);
  the columns are a midpoint grid of ``resolution`` cells across the largest extent in
  (y, z). The error comes from the silhouette only and falls as about h^1.5: measured
  relative volume error ~2e-4 at the default resolution 192 on the thesis clumps.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import numpy.typing as npt

from coupler.errors import CouplerError

if TYPE_CHECKING:
    from coupler.case import Case, GrainClassSpec

__all__ = [
    "GrainError",
    "Spheres",
    "Grain",
    "GrainTemplate",
    "THESIS_DIAMETERS",
    "THESIS_AXIS_RATIOS",
    "DEFAULT_RESOLUTION",
    "thesis_classes",
    "grain_templates",
    "template_for_class",
    "union_mass_properties",
    "describe",
]

FloatArray = npt.NDArray[np.float64]

#: Nominal equivalent-volume diameters of the thesis's five classes (m).
THESIS_DIAMETERS = (0.040, 0.050, 0.070, 0.090, 0.120)
#: Default axis ratios a : b : c of natural river gravel (Corey factor c/sqrt(ab) = 0.635).
THESIS_AXIS_RATIOS = (1.0, 0.75, 0.55)
#: Default number of quadrature columns across a clump of three or more spheres.
DEFAULT_RESOLUTION = 192


class GrainError(CouplerError, ValueError):
    """A set of spheres that is not a valid grain."""


class Spheres(NamedTuple):
    """Sphere centres (n, 3) and radii (n,) of a clump, in m."""

    centres: FloatArray
    radii: FloatArray


def _check_spheres(centres: npt.ArrayLike, radii: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    c = np.asarray(centres, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    if c.ndim == 1 and c.size == 3:
        c = c.reshape(1, 3)
    r = np.atleast_1d(r)
    if c.size == 0 or r.size == 0:
        raise GrainError("a grain needs at least one sphere (got none)")
    if c.ndim != 2 or c.shape[1] != 3:
        raise GrainError(f"sphere centres must be an (n, 3) array (got shape {c.shape})")
    if r.shape != (c.shape[0],):
        raise GrainError(f"{c.shape[0]} centres but {r.size} radii")
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r))):
        raise GrainError("sphere centres and radii must be finite (found NaN or inf)")
    bad = np.flatnonzero(r <= 0)
    if bad.size:
        raise GrainError(f"sphere radii must be > 0 (sphere {int(bad[0])} has radius {r[bad[0]]:g} m)")
    _check_connected(c, r)
    return c, r


def _check_connected(c: FloatArray, r: FloatArray) -> None:
    """Refuse clumps whose spheres do not all touch (a rigid grain is one connected body)."""
    n = len(r)
    if n == 1:
        return
    dist = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)
    touching = dist <= (r[:, None] + r[None, :]) * (1 + 1e-12)
    seen = np.zeros(n, dtype=bool)
    stack = [0]
    seen[0] = True
    while stack:
        i = stack.pop()
        for j in np.flatnonzero(touching[i] & ~seen):
            seen[j] = True
            stack.append(int(j))
    if not seen.all():
        lonely = np.flatnonzero(~seen)
        raise GrainError(
            f"spheres {lonely.tolist()} do not touch the rest of the grain (a grain is one connected union)"
        )


# --------------------------------------------------------------------------- mass properties


def _sphere_moments(c: FloatArray, r: float) -> tuple[float, FloatArray, FloatArray]:
    volume = 4.0 / 3.0 * math.pi * r**3
    inertia = np.eye(3) * (0.4 * volume * r * r)
    return volume, c.copy(), inertia


def _two_sphere_moments(c1: FloatArray, r1: float, c2: FloatArray, r2: float) -> tuple[float, FloatArray, FloatArray]:
    """Volume, centroid and inertia (unit density) of the union of two spheres, exactly."""
    d = c2 - c1
    distance = float(np.linalg.norm(d))
    if distance + r2 <= r1:
        return _sphere_moments(c1, r1)
    if distance + r1 <= r2:
        return _sphere_moments(c2, r2)
    e = d / distance
    # Axis s from c1 along e; the cross-sections are disks of radius^2 rho1 or rho2.
    s_star = (distance**2 + r1**2 - r2**2) / (2.0 * distance)
    P = np.polynomial.Polynomial
    rho1 = P([r1**2, 0.0, -1.0])
    rho2 = P([r2**2 - distance**2, 2.0 * distance, -1.0])
    pieces = ((rho1, -r1, s_star), (rho2, s_star, distance + r2))
    volume = first = second = transverse = 0.0
    s = P([0.0, 1.0])
    for rho_sq, lo, hi in pieces:
        for poly, acc in (
            (math.pi * rho_sq, "v"),
            (math.pi * rho_sq * s, "f"),
            (math.pi * rho_sq * s * s, "s"),
            (math.pi * rho_sq * rho_sq / 4.0, "t"),
        ):
            antiderivative = poly.integ()
            value = float(antiderivative(hi) - antiderivative(lo))
            if acc == "v":
                volume += value
            elif acc == "f":
                first += value
            elif acc == "s":
                second += value
            else:
                transverse += value
    s_g = first / volume
    i_axial = 2.0 * transverse  # integral of (u^2 + v^2)
    i_transverse = transverse + second - s_g**2 * volume  # integral of (v^2 + (s - s_g)^2)
    outer = np.outer(e, e)
    inertia = i_transverse * (np.eye(3) - outer) + i_axial * outer
    return volume, c1 + s_g * e, inertia


def _column_moments(c: FloatArray, r: FloatArray, resolution: int) -> tuple[float, FloatArray, FloatArray]:
    """Moments of a union of spheres by exact chords in a midpoint grid of (y, z) columns."""
    lo = (c - r[:, None]).min(axis=0)
    hi = (c + r[:, None]).max(axis=0)
    span = max(hi[1] - lo[1], hi[2] - lo[2])
    h = span / resolution
    ny = max(1, int(math.ceil((hi[1] - lo[1]) / h)))
    nz = max(1, int(math.ceil((hi[2] - lo[2]) / h)))
    hy = (hi[1] - lo[1]) / ny
    hz = (hi[2] - lo[2]) / nz
    y = lo[1] + (np.arange(ny) + 0.5) * hy
    z = lo[2] + (np.arange(nz) + 0.5) * hz
    yy, zz = np.meshgrid(y, z, indexing="ij")
    yy = yy.ravel()
    zz = zz.ravel()
    half_sq = r[None, :] ** 2 - (yy[:, None] - c[None, :, 1]) ** 2 - (zz[:, None] - c[None, :, 2]) ** 2
    hit = half_sq > 0
    keep = hit.any(axis=1)
    yy, zz, half_sq, hit = yy[keep], zz[keep], half_sq[keep], hit[keep]
    half = np.sqrt(np.where(hit, half_sq, 0.0))
    start = np.where(hit, c[None, :, 0] - half, np.inf)
    end = np.where(hit, c[None, :, 0] + half, -np.inf)
    order = np.argsort(start, axis=1)
    start = np.take_along_axis(start, order, axis=1)
    end = np.take_along_axis(end, order, axis=1)
    reach = np.maximum.accumulate(end, axis=1)
    previous = np.concatenate([np.full((len(yy), 1), -np.inf), reach[:, :-1]], axis=1)
    a = np.maximum(start, previous)
    valid = np.isfinite(start) & (end > a)
    a = np.where(valid, a, 0.0)
    b = np.where(valid, end, 0.0)
    length = (b - a).sum(axis=1)
    x1 = ((b**2 - a**2) / 2.0).sum(axis=1)
    x2 = ((b**3 - a**3) / 3.0).sum(axis=1)
    area = hy * hz
    volume = area * length.sum()
    m_x = area * x1.sum()
    m_y = area * (yy * length).sum()
    m_z = area * (zz * length).sum()
    # Second moments; y^2 and z^2 carry the in-column variance h^2/12 of the midpoint rule.
    s_xx = area * x2.sum()
    s_yy = area * ((yy**2 + hy**2 / 12.0) * length).sum()
    s_zz = area * ((zz**2 + hz**2 / 12.0) * length).sum()
    s_xy = area * (yy * x1).sum()
    s_xz = area * (zz * x1).sum()
    s_yz = area * (yy * zz * length).sum()
    centroid = np.array([m_x, m_y, m_z]) / volume
    second = np.array([[s_xx, s_xy, s_xz], [s_xy, s_yy, s_yz], [s_xz, s_yz, s_zz]])
    second -= volume * np.outer(centroid, centroid)
    inertia = np.trace(second) * np.eye(3) - second
    return float(volume), centroid, inertia


def union_mass_properties(
    centres: npt.ArrayLike, radii: npt.ArrayLike, resolution: int = DEFAULT_RESOLUTION
) -> tuple[float, FloatArray, FloatArray]:
    """Volume (m3), centroid (m) and unit-density inertia tensor about the centroid (m5).

    Parameters
    ----------
    centres : (n, 3) array
        Sphere centres (m).
    radii : (n,) array
        Sphere radii (m).
    resolution : int
        Quadrature columns across the largest (y, z) extent, used for n >= 3.

    Notes
    -----
    Exact for one and two spheres; column quadrature otherwise (see the module
    docstring for the error). Inertia I = integral of (|x|^2 delta - x x^T) dV.
    """
    c, r = _check_spheres(centres, radii)
    if len(r) == 1:
        return _sphere_moments(c[0], float(r[0]))
    if len(r) == 2:
        return _two_sphere_moments(c[0], float(r[0]), c[1], float(r[1]))
    if resolution < 4:
        raise GrainError(f"resolution must be >= 4 (got {resolution})")
    return _column_moments(c, r, int(resolution))


def _principal(inertia: FloatArray) -> tuple[FloatArray, FloatArray]:
    moments, axes = np.linalg.eigh(inertia)
    for k in range(3):
        col = axes[:, k]
        if col[np.argmax(np.abs(col))] < 0:
            axes[:, k] = -col
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return moments, axes


@dataclass(frozen=True)
class Grain:
    """A rigid clump of spheres with the mass properties of their union.

    Attributes
    ----------
    centres, radii : arrays
        The spheres in the input frame (m).
    density : float
        kg/m3.
    volume : float
        Volume of the union (m3).
    mass : float
        kg.
    centre_of_mass : (3,) array
        In the input frame (m).
    inertia : (3, 3) array
        Inertia tensor about the centre of mass, input frame (kg m2).
    principal_moments : (3,) array
        Ascending (kg m2).
    principal_axes : (3, 3) array
        Columns are the principal axes (right-handed), in the input frame.
    """

    centres: FloatArray
    radii: FloatArray
    density: float
    volume: float
    centre_of_mass: FloatArray
    inertia: FloatArray
    principal_moments: FloatArray
    principal_axes: FloatArray

    @classmethod
    def from_spheres(
        cls,
        centres: npt.ArrayLike,
        radii: npt.ArrayLike,
        density: float,
        resolution: int = DEFAULT_RESOLUTION,
    ) -> Grain:
        """A grain from its spheres (m) and density (kg/m3).

        Raises
        ------
        GrainError
            No spheres, a radius <= 0, NaN, spheres that do not all touch, density <= 0.
        """
        if not (math.isfinite(density) and density > 0):
            raise GrainError(f"grain density must be > 0 (got {density!r} kg/m3)")
        c, r = _check_spheres(centres, radii)
        volume, centroid, inertia_unit = union_mass_properties(c, r, resolution)
        inertia = density * inertia_unit
        moments, axes = _principal(inertia)
        return cls(c, r, float(density), volume, centroid, inertia, moments, axes)

    @classmethod
    def from_axes(
        cls, a: float, b: float, c: float, density: float, seed: int, resolution: int = DEFAULT_RESOLUTION
    ) -> Grain:
        """An irregular clump of 5 to 30 spheres with extents a >= b >= c (m) along its principal axes.

        The extents (full lengths along the principal axes of the union, long to
        short) match (a, b, c) within 5%; the same seed gives the same clump.
        """
        if not (a >= b >= c > 0):
            raise GrainError(f"from_axes needs a >= b >= c > 0 (got {a}, {b}, {c})")
        centres, radii = _irregular_clump(a, b, c, seed)
        return cls.from_spheres(centres, radii, density, resolution)

    # -- derived -------------------------------------------------------------------
    @property
    def mass(self) -> float:
        return self.density * self.volume

    @property
    def equivalent_diameter(self) -> float:
        """Diameter of the sphere of equal volume (m)."""
        return (6.0 * self.volume / math.pi) ** (1.0 / 3.0)

    @property
    def n_spheres(self) -> int:
        return len(self.radii)

    @property
    def spheres_body(self) -> Spheres:
        """Spheres in the principal frame: centre of mass at the origin, principal axes along x, y, z."""
        centres = (self.centres - self.centre_of_mass) @ self.principal_axes
        return Spheres(centres, self.radii.copy())

    @property
    def extents(self) -> FloatArray:
        """Lengths (m) of the union along its principal axes, long to short (x, y, z of the body frame
        are ascending moments, so the longest extent is usually along body x)."""
        body = self.spheres_body
        ext = (body.centres + body.radii[:, None]).max(axis=0) - (body.centres - body.radii[:, None]).min(axis=0)
        return ext

    @property
    def axis_lengths(self) -> FloatArray:
        """(a, b, c): the principal extents sorted long to short (m)."""
        return np.sort(self.extents)[::-1]

    @property
    def corey_shape_factor(self) -> float:
        """Corey shape factor c / sqrt(a b) of the principal extents."""
        a, b, c = self.axis_lengths
        return float(c / math.sqrt(a * b))

    @property
    def long_axis(self) -> FloatArray:
        """Eigenvector of the smallest principal moment (thesis 6.3.6)."""
        return self.principal_axes[:, 0].copy()

    @property
    def short_axis(self) -> FloatArray:
        """Eigenvector of the largest principal moment (thesis 6.3.6)."""
        return self.principal_axes[:, 2].copy()

    @property
    def bounding_radius(self) -> float:
        """Radius of the smallest sphere about the centre of mass that holds every sphere (m)."""
        body = self.spheres_body
        return float((np.linalg.norm(body.centres, axis=1) + body.radii).max())

    def scaled(self, factor: float) -> Grain:
        """The same shape scaled by ``factor`` (mass properties scale exactly: V ~ s^3, I ~ s^5)."""
        if not factor > 0:
            raise GrainError(f"scale factor must be > 0 (got {factor})")
        return Grain(
            self.centres * factor,
            self.radii * factor,
            self.density,
            self.volume * factor**3,
            self.centre_of_mass * factor,
            self.inertia * factor**5,
            self.principal_moments * factor**5,
            self.principal_axes.copy(),
        )

    def with_density(self, density: float) -> Grain:
        if not density > 0:
            raise GrainError(f"grain density must be > 0 (got {density})")
        ratio = density / self.density
        return Grain(
            self.centres,
            self.radii,
            float(density),
            self.volume,
            self.centre_of_mass,
            self.inertia * ratio,
            self.principal_moments * ratio,
            self.principal_axes,
        )

    def in_body_frame(self) -> Grain:
        """The same grain with its spheres given in the principal frame."""
        body = self.spheres_body
        inertia = np.diag(self.principal_moments)
        return Grain(
            body.centres,
            body.radii,
            self.density,
            self.volume,
            np.zeros(3),
            inertia,
            self.principal_moments.copy(),
            np.eye(3),
        )


# --------------------------------------------------------------------------- clump generator


def _extents_along(c: FloatArray, r: FloatArray, axes: FloatArray) -> FloatArray:
    proj = c @ axes
    return (proj + r[:, None]).max(axis=0) - (proj - r[:, None]).min(axis=0)


def _irregular_clump(a: float, b: float, c: float, seed: int) -> tuple[FloatArray, FloatArray]:
    """Spheres of a pebble-like clump whose principal extents are (a, b, c)."""
    target = np.array([a, b, c], dtype=np.float64)
    for attempt in range(200):
        rng = np.random.default_rng([int(seed), attempt])
        n = int(rng.integers(8, 17))
        semi = target / 2.0
        centres = np.zeros((n, 3))
        radii = np.zeros(n)
        # Two end spheres fix the length; the rest fill the body of an ellipsoid.
        for k, sign in enumerate((-1.0, 1.0)):
            radii[k] = semi[2] * rng.uniform(0.6, 0.85)
            centres[k] = (
                sign * (semi[0] - radii[k]),
                rng.uniform(-0.15, 0.15) * semi[1],
                rng.uniform(-0.1, 0.1) * semi[2],
            )
        for k in range(2, n):
            u = rng.normal(size=3)
            u *= rng.uniform(0.0, 0.6) / np.linalg.norm(u)
            centres[k] = u * semi
            radii[k] = semi[2] * math.sqrt(max(1.0 - float(u @ u), 0.2)) * rng.uniform(0.8, 1.0)
        ok = False
        for _ in range(40):
            _, centroid, inertia = _column_moments(centres, radii, 48)
            _, axes = _principal(inertia)
            centres -= centroid
            # Order the principal axes by extent so that factors act on (a, b, c).
            ext = _extents_along(centres, radii, axes)
            order = np.argsort(ext)[::-1]
            axes = axes[:, order]
            ext = ext[order]
            err = np.abs(ext / target - 1.0)
            if err.max() < 0.01:
                ok = True
                break
            local = centres @ axes
            proj_hi = (local + radii[:, None]).max(axis=0)
            proj_lo = (local - radii[:, None]).min(axis=0)
            centre_span = np.maximum(ext - (proj_hi - local.max(axis=0)) - (local.min(axis=0) - proj_lo), 1e-12)
            radius_part = ext - centre_span
            if radius_part[2] > 0.98 * target[2]:
                radii *= 0.97 * target[2] / radius_part[2]
                continue
            factor = np.clip((target - radius_part) / centre_span, 0.5, 2.0)
            local *= factor
            centres = local @ axes.T
        if not ok:
            continue
        try:
            _check_connected(centres, radii)
        except GrainError:
            continue
        grain = Grain.from_spheres(centres, radii, 1.0)
        if np.all(np.abs(grain.axis_lengths / target - 1.0) < 0.02) and 5 <= n <= 30:
            return grain.spheres_body.centres, radii
    raise GrainError(f"could not build a clump with axes ({a}, {b}, {c}) for seed {seed}")


# --------------------------------------------------------------------------- classes


@dataclass(frozen=True)
class GrainTemplate:
    """A size class: its template grain (body frame), name and fraction."""

    name: str
    grain: Grain
    fraction: float
    nominal_diameter: float

    @property
    def density(self) -> float:
        return self.grain.density


@functools.lru_cache(maxsize=64)
def _shaped(
    shape: str,
    axes: tuple[float, float, float] | None,
    spheres: tuple | None,
    seed: int,
    diameter: float,
    density: float,
) -> Grain:
    if shape == "sphere":
        grain = Grain.from_spheres([[0.0, 0.0, 0.0]], [diameter / 2.0], density)
    elif shape in ("thesis", "axes"):
        ratios = THESIS_AXIS_RATIOS if shape == "thesis" else axes
        assert ratios is not None
        unit = Grain.from_axes(*ratios, density=density, seed=seed)
        grain = unit.scaled(diameter / unit.equivalent_diameter)
    elif shape == "spheres":
        rows = np.asarray(spheres, dtype=np.float64)
        unit = Grain.from_spheres(rows[:, :3], rows[:, 3], density)
        grain = unit.scaled(diameter / unit.equivalent_diameter)
    else:  # pragma: no cover - the case model admits only the shapes above
        raise GrainError(f"unknown grain shape '{shape}' (valid: thesis, sphere, axes, spheres)")
    return grain.in_body_frame()


def template_for_class(spec: GrainClassSpec, default_density: float, index: int = 0) -> GrainTemplate:
    """The template grain of a case's grain class (cached: the same spec gives the same object)."""
    density = spec.density if spec.density is not None else default_density
    seed = spec.shape_seed if spec.shape_seed is not None else 1000 + index
    grain = _shaped(spec.shape, spec.axes, spec.spheres, seed, spec.diameter, density)
    return GrainTemplate(spec.name, grain, spec.fraction, spec.diameter)


def grain_templates(case: Case) -> list[GrainTemplate]:
    """Templates of every grain class of a case, in the order of ``[[grains.classes]]``."""
    if case.grains is None:
        return []
    return [template_for_class(spec, case.grains.density, k) for k, spec in enumerate(case.grains.classes)]


def thesis_classes(density: float = 2650.0) -> list[GrainTemplate]:
    """The five grain classes of the thesis, D = 40, 50, 70, 90, 120 mm.

    D is the equivalent-volume diameter (the union's volume is pi D^3 / 6 to the
    quadrature error, well within 1%). The default shape is a natural river gravel
    clump with axis ratios a : b : c = 1 : 0.75 : 0.55 (Corey shape factor
    c / sqrt(ab) = 0.635), one clump per class (shape seed 1000 + class index), density
    2650 kg/m3 (quartz) and equal mass fractions.
    """
    out = []
    for k, diameter in enumerate(THESIS_DIAMETERS):
        grain = _shaped("thesis", None, None, 1000 + k, diameter, float(density))
        out.append(GrainTemplate(f"D{round(diameter * 1000)}", grain, 0.2, diameter))
    return out


def describe(templates: Sequence[GrainTemplate]) -> list[str]:
    """Table rows (text) of volume, mass, principal moments and Corey factor."""
    rows = [
        f"{'class':>6} {'D_nom mm':>8} {'D_eq mm':>8} {'spheres':>7} {'volume m3':>11} {'mass kg':>9} "
        f"{'I1 kg m2':>10} {'I2 kg m2':>10} {'I3 kg m2':>10} {'a:b:c mm':>16} {'Corey':>6}"
    ]
    for t in templates:
        g = t.grain
        a, b, c = g.axis_lengths * 1000
        i1, i2, i3 = g.principal_moments
        rows.append(
            f"{t.name:>6} {t.nominal_diameter * 1000:8.1f} {g.equivalent_diameter * 1000:8.2f} {g.n_spheres:7d} "
            f"{g.volume:11.4e} {g.mass:9.4f} {i1:10.3e} {i2:10.3e} {i3:10.3e} "
            f"{a:5.1f}:{b:4.1f}:{c:4.1f} {g.corey_shape_factor:6.3f}"
        )
    return rows
