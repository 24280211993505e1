"""The solid phase of the one-fluid model: grains as clumps of spheres on the fluid grid.

Three operations join the native DEM and the native fluid (METHOD.md, "Solid in the fluid"):

* :func:`solid_fraction`: the solid volume fraction ``alpha`` of the union of each body's spheres
  at cell centres and at the three staggered velocity locations, with the owning body of each
  location; on any box :class:`~coupler.coupling.participant.Lattice` of locations (the native
  staggered sets or OpenFOAM's cell centres) :func:`lattice_solid_fraction` (dense) and
  :func:`sparse_solid_fraction` (a :class:`SparseSolid`: only the covered locations), and
  :class:`SolidCache`, which keeps the fixed bed and the bodies that have not moved;
* :func:`rigid_velocity` and :func:`blend_solid_velocity`: the rigid velocity
  ``u_s = v_G + omega x (x - x_G)`` (Eq. (A.3.61)) and the mass-weighted reset
  ``u = (rho_s alpha u_s + rho_f (1 - alpha) u^p) / rho`` (Eq. (A.3.70));
* :func:`fluid_force_density` and :func:`integrate_fluid_force`: the force and torque on each
  body, the alpha-weighted volume integral of ``f = -grad P + div(2 mu_eff S)`` (Eqs. (A.3.43),
  (A.3.56)).

Locations follow :mod:`coupler.native.grid`: ``ccc`` cell centres, ``fcc`` x-faces, ``cfc``
y-faces, ``ccf`` z-faces; along a periodic axis the last face equals the first.

Cost: each body's spheres are sampled only on the locations of the body's box, in parallel over
bodies (:func:`coupler.native.solid_kernels.body_fractions`), and within a control volume only
against the spheres that can reach it; the per-body entries are then summed in body order, so
the numbers are those of the first dense kernel
(:func:`coupler.native.solid_kernels.union_solid_fraction`) bit for bit. The velocity reset and
the force sums then visit the covered locations only (``benchmarks/solid_fraction.py``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.coupling.participant import Lattice
from coupler.errors import CouplerError
from coupler.native.grid import Grid
from coupler.native.solid_kernels import (
    body_boxes,
    body_fractions,
    merge_bed_fractions,
    merge_body_fractions,
    sparse_component_force,
    sparse_face_average,
    sparse_rigid_velocity,
    sparse_solid_reset,
    splice_contributions,
)

__all__ = [
    "LOCATIONS",
    "SolidCache",
    "SolidFraction",
    "SparseSolid",
    "blend_solid_velocity",
    "face_average",
    "face_average_at",
    "fixed_bed_solid",
    "fluid_force_density",
    "grid_lattices",
    "integrate_fluid_force",
    "integrate_sparse_force",
    "lattice_solid_fraction",
    "merge_bed",
    "pressure_force_density",
    "reset_solid_velocity",
    "rigid_velocity",
    "solid_fraction",
    "sparse_rigid_velocity_at",
    "sparse_solid_fraction",
    "sparse_solids",
    "viscous_force_density",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: The four location families, in the order cell centre, x-, y-, z-faces.
LOCATIONS = ("ccc", "fcc", "cfc", "ccf")
#: The three staggered velocity sets, in component order.
LOCATIONS_UVW = ("fcc", "cfc", "ccf")


def _location_lattice(grid: Grid, location: str) -> tuple[FloatArray, FloatArray, IntArray, IntArray]:
    """Origin, spacing, counts and periodic wrap of one location family."""
    spacing = np.asarray(grid.spacing, dtype=np.float64)
    origin = np.empty(3)
    counts = np.empty(3, dtype=np.int64)
    wrap = np.zeros(3, dtype=np.int64)
    for a in range(3):
        face = location[a] == "f"
        origin[a] = grid.lower[a] + (0.0 if face else 0.5 * spacing[a])
        counts[a] = grid.shape[a] + (1 if face else 0)
        if grid.periodic[a]:
            wrap[a] = grid.shape[a]
    return origin, spacing, counts, wrap


def _period(grid: Grid) -> FloatArray:
    return np.array(
        [grid.shape[a] * grid.spacing[a] if grid.periodic[a] else 0.0 for a in range(3)], dtype=np.float64
    )


@dataclass(frozen=True)
class SolidFraction:
    """Solid fraction and owning body at the four location families of a grid.

    Attributes
    ----------
    grid : Grid
        The fluid grid.
    alpha : dict of str to ndarray
        ``alpha["ccc"]`` (nx, ny, nz), ``alpha["fcc"]`` (nx+1, ny, nz), ``alpha["cfc"]``,
        ``alpha["ccf"]``: solid volume fraction of the control volume centred on each location,
        in [0, 1].
    owner : dict of str to ndarray
        Index of the body with the largest share of each control volume, -1 where none.
    n_bodies : int
        Number of bodies.
    """

    grid: Grid
    alpha: dict[str, FloatArray]
    owner: dict[str, IntArray]
    n_bodies: int

    def solid_volume(self) -> float:
        """Total solid volume seen by the grid, ``sum alpha_ccc V_c`` (m3)."""
        return float(self.alpha["ccc"].sum() * self.grid.cell_volume)

    def body_volume(self) -> FloatArray:
        """Volume per body from the cells it owns, ``sum_{owner = b} alpha_ccc V_c`` (m3)."""
        own = self.owner["ccc"]
        mask = own >= 0
        return np.bincount(own[mask], weights=self.alpha["ccc"][mask], minlength=self.n_bodies) * (
            self.grid.cell_volume
        )


def grid_lattices(grid: Grid, locations: tuple[str, ...] = LOCATIONS) -> dict[str, Lattice]:
    """The location sets of a native grid as :class:`~coupler.coupling.participant.Lattice`.

    Parameters
    ----------
    grid : Grid
        The fluid grid.
    locations : tuple of str, optional
        Which of ``"ccc", "fcc", "cfc", "ccf"``.

    Returns
    -------
    dict of str to Lattice
        ``fcc`` (nx+1, ny, nz) at x-faces with ``component = 0``, ``cfc``, ``ccf`` likewise,
        ``ccc`` (nx, ny, nz) at cell centres with ``component = None``; origins as
        :mod:`coupler.native.grid` (``lower + 0.5 h`` along a cell-centred axis).
    """
    out = {}
    for loc in locations:
        if loc not in LOCATIONS:
            raise CouplerError(f"solid_fraction: unknown location {loc!r}, valid: {', '.join(LOCATIONS)}")
        origin, spacing, counts, _ = _location_lattice(grid, loc)
        component = None if loc == "ccc" else LOCATIONS_UVW.index(loc)
        out[loc] = Lattice(
            origin=origin,
            spacing=spacing,
            shape=(int(counts[0]), int(counts[1]), int(counts[2])),
            periodic=grid.periodic,
            component=component,
        )
    return out


def _lattice_arrays(lattice: Lattice) -> tuple[FloatArray, FloatArray, IntArray, IntArray, FloatArray]:
    """Origin, spacing, counts, periodic wrap and period of a lattice.

    Along a periodic axis a lattice has ``shape`` distinct locations, except along the axis of
    its staggered component, whose last face repeats the first (``shape - 1`` distinct).
    """
    origin = np.ascontiguousarray(lattice.origin, dtype=np.float64).reshape(3)
    spacing = np.ascontiguousarray(lattice.spacing, dtype=np.float64).reshape(3)
    counts = np.array(lattice.shape, dtype=np.int64)
    wrap = np.zeros(3, dtype=np.int64)
    period = np.zeros(3)
    for a in range(3):
        if lattice.periodic[a]:
            wrap[a] = counts[a] - (1 if lattice.component == a else 0)
            period[a] = wrap[a] * spacing[a]
    return origin, spacing, counts, wrap, period


@dataclass(frozen=True)
class SparseSolid:
    """Solid fraction and owner at the covered locations of one lattice only.

    Attributes
    ----------
    lattice : Lattice
        The location set.
    index : (M,) ndarray of int
        Flat (C order) lattice indices of the covered locations, sorted and distinct; along a
        periodic staggered axis the duplicate last face is listed with the first.
    alpha : (M,) ndarray
        Solid fraction there, in (0, 1].
    owner : (M,) ndarray of int
        Body with the largest share there (``n_bodies`` or above: a fixed solid such as the bed).
    n_bodies : int
        Number of bodies.
    """

    lattice: Lattice
    index: IntArray
    alpha: FloatArray
    owner: IntArray
    n_bodies: int

    @property
    def size(self) -> int:
        """Number of covered locations."""
        return int(self.index.shape[0])

    def dense(self) -> tuple[FloatArray, IntArray]:
        """``(alpha, owner)`` on the whole lattice: 0 and -1 where not covered."""
        n = self.lattice.size
        alpha = np.zeros(n)
        owner = np.full(n, -1, dtype=np.int64)
        alpha[self.index] = self.alpha
        owner[self.index] = self.owner
        shape = tuple(self.lattice.shape)
        return alpha.reshape(shape), owner.reshape(shape)

    @classmethod
    def from_dense(cls, lattice: Lattice, alpha: FloatArray, owner: IntArray, n_bodies: int) -> SparseSolid:
        """The locations with an owner (``owner >= 0``) of dense arrays of the lattice's shape."""
        own = np.asarray(owner, dtype=np.int64).reshape(-1)
        index = np.flatnonzero(own >= 0).astype(np.int64)
        return cls(lattice, index, np.asarray(alpha, dtype=np.float64).reshape(-1)[index], own[index], int(n_bodies))


def sparse_solids(solid: SolidFraction) -> dict[str, SparseSolid]:
    """The :class:`SparseSolid` of each location family of a dense :class:`SolidFraction`."""
    lattices = grid_lattices(solid.grid, tuple(solid.owner))
    return {
        loc: SparseSolid.from_dense(lattices[loc], solid.alpha[loc], solid.owner[loc], solid.n_bodies)
        for loc in solid.owner
    }


def _sorted_spheres(
    name: str, centres: FloatArray, radii: FloatArray, body: IntArray, n_bodies: int, n_sub: int
) -> tuple[FloatArray, FloatArray, IntArray]:
    """Validated spheres grouped by body (stable order) and the start of each body's spheres."""
    pos = np.ascontiguousarray(centres, dtype=np.float64).reshape(-1, 3)
    rad = np.ascontiguousarray(radii, dtype=np.float64).reshape(-1)
    bid = np.asarray(body, dtype=np.int64).reshape(-1)
    if not (pos.shape[0] == rad.shape[0] == bid.shape[0]):
        raise CouplerError(f"{name}: {pos.shape[0]} positions, {rad.shape[0]} radii, {bid.shape[0]} body ids")
    if bid.size and (bid.min() < 0 or bid.max() >= n_bodies):
        raise CouplerError(f"{name}: sphere body ids must lie in 0..{n_bodies - 1}")
    if n_sub < 1:
        raise CouplerError(f"{name}: n_sub must be >= 1, got {n_sub}")
    order = np.argsort(bid, kind="stable")
    body_start = np.zeros(n_bodies + 1, dtype=np.int64)
    np.cumsum(np.bincount(bid, minlength=n_bodies), out=body_start[1:])
    return np.ascontiguousarray(pos[order]), np.ascontiguousarray(rad[order]), body_start


def _body_entries(
    arrays: tuple[FloatArray, FloatArray, IntArray, IntArray, FloatArray],
    pos: FloatArray,
    rad: FloatArray,
    body_start: IntArray,
    bodies: IntArray,
    n_sub: int,
    with_margin: bool,
) -> tuple[IntArray, IntArray, IntArray, FloatArray, FloatArray]:
    """Sparse entries of the given bodies on one lattice: ``(start, count, index, fraction, margin)``."""
    origin, spacing, counts, wrap, _ = arrays
    lo, hi, size = body_boxes(origin, spacing, counts, wrap, pos, rad, body_start, bodies)
    start = np.zeros(len(bodies), dtype=np.int64)
    if len(bodies) > 1:
        np.cumsum(size[:-1], out=start[1:])
    total = int(size.sum())
    index = np.empty(total, dtype=np.int64)
    fraction = np.empty(total)
    count = np.zeros(len(bodies), dtype=np.int64)
    margin = np.zeros(len(bodies))
    if len(bodies):
        body_fractions(
            origin, spacing, counts, wrap, pos, rad, body_start, bodies, int(n_sub),
            lo, hi, start, index, fraction, count, margin, bool(with_margin),
        )  # fmt: skip
    return start, count, index, fraction, margin


def _merge(
    lattice: Lattice,
    arrays: tuple[FloatArray, FloatArray, IntArray, IntArray, FloatArray],
    offset: IntArray,
    index: IntArray,
    fraction: FloatArray,
    n_bodies: int,
    work: tuple[FloatArray, FloatArray, IntArray] | None = None,
) -> SparseSolid:
    _, _, counts, wrap, _ = arrays
    if work is None:
        work = (np.zeros(lattice.size), np.zeros(lattice.size), np.full(lattice.size, -1, dtype=np.int64))
    covered, alpha, owner = merge_body_fractions(offset, index, fraction, counts, wrap, *work)
    return SparseSolid(lattice, covered, alpha, owner, int(n_bodies))


def sparse_solid_fraction(
    lattice: Lattice,
    centres: FloatArray,
    radii: FloatArray,
    body: IntArray,
    n_bodies: int,
    n_sub: int = 4,
) -> SparseSolid:
    """Solid fraction of the union of each body's spheres at the covered locations of a lattice.

    Parameters
    ----------
    lattice : Lattice
        The locations, e.g. one of :func:`grid_lattices` or OpenFOAM's cell centres.
    centres : (S, 3) ndarray
        Sphere centres in the world frame (m).
    radii : (S,) ndarray
        Sphere radii (m).
    body : (S,) ndarray of int
        Body of each sphere, in ``0 .. n_bodies - 1``.
    n_bodies : int
        Number of bodies.
    n_sub : int, optional
        Sub-samples per axis of each control volume (``n_sub**3`` points), default 4.

    Returns
    -------
    SparseSolid
        The numbers of :func:`solid_fraction` at the covered locations, bit for bit.

    Notes
    -----
    ``alpha_b(x) = (1/n^3) sum_s 1[x_s in union of b's spheres]`` over the midpoints ``x_s`` of the
    control volume ``prod(spacing)`` centred on ``x``; ``alpha = min(1, sum_b alpha_b)``; the
    owner is ``argmax_b alpha_b`` (lowest ``b`` on a tie); periodic axes by minimum image.
    Each body visits only the locations of its box (``O(sum of box volumes)``, not
    ``O(locations x bodies)``), in parallel over bodies; the entries are merged in body order.
    """
    spheres = _sorted_spheres("solid_fraction", centres, radii, body, n_bodies, n_sub)
    return _sparse_sorted(lattice, *spheres, n_bodies, n_sub)


def _sparse_sorted(
    lattice: Lattice, pos: FloatArray, rad: FloatArray, body_start: IntArray, n_bodies: int, n_sub: int
) -> SparseSolid:
    arrays = _lattice_arrays(lattice)
    bodies = np.arange(n_bodies, dtype=np.int64)
    start, count, index, fraction, _ = _body_entries(arrays, pos, rad, body_start, bodies, n_sub, False)
    offset, index, fraction = splice_contributions(
        np.zeros(n_bodies + 1, dtype=np.int64), index[:0], fraction[:0], bodies, start, count, index, fraction
    )
    return _merge(lattice, arrays, offset, index, fraction, n_bodies)


def lattice_solid_fraction(
    lattice: Lattice,
    centres: FloatArray,
    radii: FloatArray,
    body: IntArray,
    n_bodies: int,
    n_sub: int = 4,
) -> tuple[FloatArray, IntArray]:
    """Solid fraction and owner on every location of a lattice (dense arrays of its shape).

    Parameters are those of :func:`sparse_solid_fraction`.

    Returns
    -------
    alpha : ndarray, lattice.shape
        Solid fraction of each control volume, in [0, 1].
    owner : ndarray of int, lattice.shape
        Body with the largest share, -1 where ``alpha == 0``.
    """
    return sparse_solid_fraction(lattice, centres, radii, body, n_bodies, n_sub).dense()


def solid_fraction(
    grid: Grid,
    sphere_position: FloatArray,
    sphere_radius: FloatArray,
    sphere_body: IntArray,
    n_bodies: int,
    n_sub: int = 4,
    locations: tuple[str, ...] = LOCATIONS,
) -> SolidFraction:
    """Solid fraction of the union of each body's spheres, by sub-cell sampling.

    Parameters
    ----------
    grid : Grid
        The fluid grid.
    sphere_position : (S, 3) ndarray
        Sphere centres in the world frame (m).
    sphere_radius : (S,) ndarray
        Sphere radii (m).
    sphere_body : (S,) ndarray of int
        Body of each sphere, in ``0 .. n_bodies - 1``.
    n_bodies : int
        Number of bodies.
    n_sub : int, optional
        Sub-samples per axis of each control volume (``n_sub**3`` points), default 4.
    locations : tuple of str, optional
        Which of ``"ccc", "fcc", "cfc", "ccf"`` to compute.

    Returns
    -------
    SolidFraction

    Notes
    -----
    Within one body a point covered by several spheres counts once (the union); the sum over
    bodies is capped at 1. With ``n_sub = 4`` and 8 or more cells per diameter the volume of a
    sphere is within 0.5 % and at 16 cells per diameter within 0.1 %
    (``tests/unit/test_solid_fraction.py``), so the buoyancy of Eq. (A.3.43) carries that error.
    Computed by :func:`lattice_solid_fraction` on :func:`grid_lattices`.
    """
    lattices = grid_lattices(grid, locations)
    spheres = _sorted_spheres("solid_fraction", sphere_position, sphere_radius, sphere_body, n_bodies, n_sub)
    alpha: dict[str, FloatArray] = {}
    owner: dict[str, IntArray] = {}
    for loc, lattice in lattices.items():
        alpha[loc], owner[loc] = _sparse_sorted(lattice, *spheres, n_bodies, n_sub).dense()
    return SolidFraction(grid=grid, alpha=alpha, owner=owner, n_bodies=int(n_bodies))


def _body_state(position: FloatArray, velocity: FloatArray, omega: FloatArray) -> tuple[FloatArray, ...]:
    return tuple(np.ascontiguousarray(v, dtype=np.float64).reshape(-1, 3) for v in (position, velocity, omega))


def sparse_rigid_velocity_at(
    solid: SparseSolid,
    position: FloatArray,
    velocity: FloatArray,
    omega: FloatArray,
    component: int | None = None,
) -> FloatArray:
    """Rigid velocity of the owner at the covered locations of a lattice (Eq. (A.3.61)).

    Parameters
    ----------
    solid : SparseSolid
        Covered locations; every owner must index ``position``.
    position : (K, 3) ndarray
        Centres of mass of the owners (m); a fixed solid (the bed) as a row at rest.
    velocity : (K, 3) ndarray
        Centre-of-mass velocities (m/s).
    omega : (K, 3) ndarray
        Angular velocities in the world frame (rad/s).
    component : int, optional
        The component; default that of a staggered lattice, all three for a collocated one.

    Returns
    -------
    (M,) or (M, 3) ndarray
        ``u_s = v_G + omega x (x - x_G)`` (m/s), ``x - x_G`` by minimum image.
    """
    pos, vel, om = _body_state(position, velocity, omega)
    origin, spacing, counts, _, period = _lattice_arrays(solid.lattice)
    comp = solid.lattice.component if component is None else component
    if comp is None:
        parts = [
            sparse_rigid_velocity(origin, spacing, period, counts, solid.index, solid.owner, pos, vel, om, c)
            for c in range(3)
        ]
        return np.stack(parts, axis=1)
    return sparse_rigid_velocity(origin, spacing, period, counts, solid.index, solid.owner, pos, vel, om, int(comp))


def reset_solid_velocity(
    u: FloatArray,
    solid: SparseSolid,
    u_s: FloatArray,
    rho_f: FloatArray,
    owner_density: FloatArray,
    owner_limit: npt.NDArray[np.bool_],
) -> None:
    """Reset one velocity component at the covered locations only, in place (Eq. (A.3.70)).

    Parameters
    ----------
    u : ndarray, lattice.shape (C-contiguous)
        The velocity component (m/s), e.g. ``u_fcc`` after the prediction.
    solid : SparseSolid
        Covered locations of the component's lattice.
    u_s : (M,) ndarray
        Rigid velocity there (m/s), from :func:`sparse_rigid_velocity_at`.
    rho_f : (M,) ndarray
        Local fluid density there (kg/m3), e.g. :func:`face_average_at` of ``rho_ccc``.
    owner_density : (K,) ndarray
        Density of each owner (kg/m3): the bodies, then the fixed bed.
    owner_limit : (K,) ndarray of bool
        Owners reset to ``u = u_s`` (the limit); the others get the blend
        ``u = (rho_s alpha u_s + rho_f (1 - alpha) u^p) / (rho_s alpha + rho_f (1 - alpha))``.

    Notes
    -----
    The numbers of :func:`blend_solid_velocity` and of the masks of
    ``CoupledModel._reset_velocity`` (limit where the owner's flag is set), bit for bit.
    """
    if not u.flags.c_contiguous or u.shape != tuple(solid.lattice.shape):
        raise CouplerError(f"reset_solid_velocity: u must be C-contiguous of shape {tuple(solid.lattice.shape)}")
    if solid.size == 0:
        return
    sparse_solid_reset(
        u.reshape(-1),
        solid.index,
        solid.alpha,
        solid.owner,
        np.ascontiguousarray(u_s, dtype=np.float64),
        np.ascontiguousarray(rho_f, dtype=np.float64),
        np.ascontiguousarray(owner_density, dtype=np.float64),
        np.ascontiguousarray(owner_limit, dtype=np.bool_),
    )


def face_average_at(grid: Grid, field_ccc: FloatArray, axis: int, index: IntArray) -> FloatArray:
    """:func:`face_average` at the faces with flat indices ``index`` only (same floats)."""
    return sparse_face_average(
        np.ascontiguousarray(field_ccc, dtype=np.float64), int(axis), bool(grid.periodic[axis]),
        np.ascontiguousarray(index, dtype=np.int64),
    )  # fmt: skip


def merge_bed(grains: SparseSolid, bed: SparseSolid, bed_owner: int) -> SparseSolid:
    """The grains' and the fixed bed's solid on one lattice, merged.

    Parameters
    ----------
    grains : SparseSolid
        The moving bodies.
    bed : SparseSolid
        The fixed bed on the same lattice (from :func:`fixed_bed_solid`).
    bed_owner : int
        Owner index of the bed (``CoupledModel`` uses ``n_bodies``).

    Returns
    -------
    SparseSolid
        ``alpha = min(1, a_g + a_b)``; the bed owns a location where ``a_b > a_g``: the rule of
        ``CoupledModel._solid``.
    """
    index, alpha, owner = merge_bed_fractions(
        grains.index, grains.alpha, grains.owner, bed.index, bed.alpha, int(bed_owner)
    )
    return SparseSolid(grains.lattice, index, alpha, owner, grains.n_bodies)


def fixed_bed_solid(case: Any, lattices: Mapping[str, Lattice], n_sub: int = 4) -> dict[str, SparseSolid] | None:
    """Solid fraction of a case's fixed bed on each lattice, once (the bed does not move).

    Parameters
    ----------
    case : coupler.case.Case
        Its ``bed``: the immovable spheres of :func:`coupler.placement.fixed_bed_spheres` and,
        for a flat bed, the cells below ``bed.elevation`` (default the domain floor).
    lattices : mapping of str to Lattice
        The location sets.
    n_sub : int, optional
        Sub-samples per axis.

    Returns
    -------
    dict of str to SparseSolid or None
        Owner 0 (one body) wherever ``alpha > 0``; None without a bed.

    Notes
    -----
    The flat part adds ``clip((z_level - (z - dz / 2)) / dz, 0, 1)`` to alpha (capped at 1),
    the covered part of the control volume of height ``dz`` at height ``z``: the rule of
    ``_bed_solid`` in :mod:`coupler.native.simulation` (same numbers to 1e-14).
    """
    if case.bed is None:
        return None
    from coupler.placement import fixed_bed_spheres

    centres, radii = fixed_bed_spheres(case)
    body = np.zeros(len(radii), np.int64)
    out = {}
    for loc, lattice in lattices.items():
        bed = sparse_solid_fraction(lattice, centres, radii, body, 1, n_sub=n_sub)
        if case.bed.type == "flat":
            level = case.domain.lower[2] if case.bed.elevation is None else case.bed.elevation
            dz = float(lattice.spacing[2])
            alpha, owner = bed.dense()
            z = lattice.axis(2)
            below = np.clip((level - (z - 0.5 * dz)) / dz, 0.0, 1.0)
            alpha = np.minimum(1.0, alpha + below[None, None, :])
            owner[alpha > 0.0] = 0
            bed = SparseSolid.from_dense(lattice, alpha, owner, 1)
        out[loc] = bed
    return out


class SolidCache:
    """The solid fraction of moving bodies on fixed lattices, recomputing only bodies that moved.

    Parameters
    ----------
    lattices : mapping of str to Lattice
        The location sets (e.g. :func:`grid_lattices`, or OpenFOAM's cell centres).
    n_bodies : int
        Number of bodies.
    n_sub : int, optional
        Sub-samples per axis, default 4.
    bed : mapping of str to SparseSolid, optional
        The fixed bed on the same lattices (:func:`fixed_bed_solid`), merged into every result
        with owner ``n_bodies``.

    Notes
    -----
    Each body's entries on each lattice are kept, with ``margin_b``: a lower bound of the
    distance from any of its sub-samples to any of its sphere surfaces (m), over all lattices,
    at most ``min(spacing) / (2 n_sub)`` (:func:`coupler.native.solid_kernels.body_fractions`).
    At the next :meth:`update` a body is kept when its spheres (count, radii) are unchanged and
    each centre moved by less than ``margin_b / 2``: no sub-sample then changes side of any
    sphere, so its entries are those a fresh computation would give, bit for bit (the half
    covers the rounding of the squared distances; the bound also assumes, as the kernels do,
    that half a period exceeds a body's reach). Every result therefore equals
    :func:`sparse_solid_fraction` (merged with the bed) exactly; a held or resting body costs
    nothing. ``recomputed`` counts the bodies recomputed by the last update.
    """

    def __init__(
        self,
        lattices: Mapping[str, Lattice],
        n_bodies: int,
        n_sub: int = 4,
        bed: Mapping[str, SparseSolid] | None = None,
    ) -> None:
        self.lattices = dict(lattices)
        self.n_bodies = int(n_bodies)
        self.n_sub = int(n_sub)
        self.bed = None if bed is None else dict(bed)
        self._arrays = {loc: _lattice_arrays(lat) for loc, lat in self.lattices.items()}
        self._work = {
            loc: (np.zeros(lat.size), np.zeros(lat.size), np.full(lat.size, -1, dtype=np.int64))
            for loc, lat in self.lattices.items()
        }
        self._entries: dict[str, tuple[IntArray, IntArray, FloatArray]] | None = None
        self._pos = np.zeros((0, 3))
        self._rad = np.zeros(0)
        self._start = np.zeros(self.n_bodies + 1, dtype=np.int64)
        self._margin = np.zeros(self.n_bodies)
        self._entries_were: bool | None = None
        self.recomputed = 0

    def _changed(self, pos: FloatArray, rad: FloatArray, start: IntArray) -> IntArray:
        n = self.n_bodies
        if self._entries is None:
            return np.arange(n, dtype=np.int64)
        count = np.diff(start)
        same = count == np.diff(self._start)
        moved = np.ones(n, dtype=bool)
        if same.any():
            # spheres of the same count: compare them one to one (body order is kept)
            sphere_ok = np.repeat(same, count)
            sel_new = np.flatnonzero(sphere_ok)
            sel_old = np.flatnonzero(np.repeat(same, np.diff(self._start)))
            shift = np.sqrt(((pos[sel_new] - self._pos[sel_old]) ** 2).sum(axis=1))
            radius_ok = rad[sel_new] == self._rad[sel_old]
            body_of = np.repeat(np.arange(n), count)[sel_new]
            worst = np.zeros(n)
            np.maximum.at(worst, body_of, np.where(radius_ok, shift, np.inf))
            keep = same & ((worst == 0.0) | (worst < 0.5 * self._margin))
            moved = ~keep
        return np.flatnonzero(moved).astype(np.int64)

    def update(self, centres: FloatArray, radii: FloatArray, body: IntArray) -> dict[str, SparseSolid]:
        """The solid on every lattice for these spheres (bodies without spheres: none).

        Parameters
        ----------
        centres : (S, 3) ndarray
            Sphere centres (m).
        radii : (S,) ndarray
            Sphere radii (m).
        body : (S,) ndarray of int
            Body of each sphere.

        Returns
        -------
        dict of str to SparseSolid
            Per lattice, merged with the bed (owner ``n_bodies``) when there is one.
        """
        pos, rad, start = _sorted_spheres("SolidCache", centres, radii, body, self.n_bodies, self.n_sub)
        todo = self._changed(pos, rad, start)
        n = self.n_bodies
        task = np.full(n, -1, dtype=np.int64)
        task[todo] = np.arange(len(todo))
        margin = np.full(len(todo), np.inf)
        entries = {}
        out = {}
        for loc, lattice in self.lattices.items():
            arrays = self._arrays[loc]
            t_start, t_count, t_index, t_fraction, t_margin = _body_entries(
                arrays, pos, rad, start, todo, self.n_sub, True
            )
            margin = np.minimum(margin, t_margin)
            if self._entries is None:
                old = (np.zeros(n + 1, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
            else:
                old = self._entries[loc]
            offset, index, fraction = splice_contributions(*old, task, t_start, t_count, t_index, t_fraction)
            entries[loc] = (offset, index, fraction)
            grains = _merge(lattice, arrays, offset, index, fraction, n, self._work[loc])
            if self.bed is not None:
                grains = merge_bed(grains, self.bed[loc], n)
            out[loc] = grains
        self._entries = entries
        self._margin[todo] = margin
        # a kept body keeps the pose its entries belong to, so that creeping does not add up
        stored = pos.copy()
        if self._entries_were is not None:
            kept = np.ones(n, dtype=bool)
            kept[todo] = False
            count = np.diff(start)
            rank = np.arange(len(pos)) - np.repeat(start[:-1], count)
            sel = np.repeat(kept, count)
            stored[sel] = self._pos[np.repeat(self._start[:-1], count)[sel] + rank[sel]]
        self._entries_were = True
        self._pos, self._rad, self._start = stored, rad, start
        self.recomputed = len(todo)
        return out


def rigid_velocity(
    solid: SolidFraction, position: FloatArray, velocity: FloatArray, omega: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rigid velocity of the owning body at the staggered velocity locations (Eq. (A.3.61)).

    Parameters
    ----------
    solid : SolidFraction
        With ``fcc``, ``cfc`` and ``ccf`` computed.
    position : (N, 3) ndarray
        Centres of mass (m).
    velocity : (N, 3) ndarray
        Velocities of the centres of mass (m/s).
    omega : (N, 3) ndarray
        Angular velocities in the world frame (rad/s).

    Returns
    -------
    us_fcc, vs_cfc, ws_ccf : ndarray
        ``u_s = v_G + omega x (x - x_G)`` components (m/s), 0 where no body owns the location.
    """
    sparse = sparse_solids(_only(solid, LOCATIONS_UVW))
    out = []
    for loc in LOCATIONS_UVW:
        full = np.zeros(solid.owner[loc].size)
        full[sparse[loc].index] = sparse_rigid_velocity_at(sparse[loc], position, velocity, omega)
        out.append(full.reshape(solid.owner[loc].shape))
    return out[0], out[1], out[2]


def _only(solid: SolidFraction, locations: tuple[str, ...]) -> SolidFraction:
    missing = [loc for loc in locations if loc not in solid.owner]
    if missing:
        raise CouplerError(f"solid fraction: locations {', '.join(missing)} were not computed")
    return SolidFraction(
        grid=solid.grid,
        alpha={loc: solid.alpha[loc] for loc in locations},
        owner={loc: solid.owner[loc] for loc in locations},
        n_bodies=solid.n_bodies,
    )


def blend_solid_velocity(
    u_p: FloatArray, u_s: FloatArray, alpha: FloatArray, rho_s: FloatArray | float, rho_f: FloatArray
) -> FloatArray:
    """Mass-weighted reset of the velocity towards the rigid velocity (Eq. (A.3.70)).

    Parameters
    ----------
    u_p : ndarray
        Velocity component after the pressure correction (m/s).
    u_s : ndarray
        Rigid velocity of the owning body at the same locations (m/s).
    alpha : ndarray
        Solid fraction at the same locations.
    rho_s : ndarray or float
        Density of the owning body (kg/m3).
    rho_f : ndarray
        Local fluid mixture density, water or air or between (kg/m3).

    Returns
    -------
    ndarray
        ``u = (rho_s alpha u_s + rho_f (1 - alpha) u_p) / (rho_s alpha + rho_f (1 - alpha))`` (m/s).

    Notes
    -----
    The reset is the stress of the solid (rigidity, contact) acting on the mixture
    (Eqs. (A.3.57)-(A.3.64)); at ``alpha = 1`` it imposes ``u_s``, at ``alpha = 0`` it leaves
    ``u_p``.
    """
    m_s = rho_s * alpha
    m_f = rho_f * (1.0 - alpha)
    return (m_s * u_s + m_f * u_p) / (m_s + m_f)


def _pad(arr: FloatArray, axis: int, periodic: bool) -> FloatArray:
    """One ghost layer on each side of a cell-centred axis: periodic copy or zero gradient."""
    width = [(0, 0)] * arr.ndim
    width[axis] = (1, 1)
    return np.pad(arr, width, mode="wrap" if periodic else "edge")


def face_average(grid: Grid, field_ccc: FloatArray, axis: int) -> FloatArray:
    """Arithmetic mean of a cell-centred field on the faces normal to ``axis``.

    Boundary faces take the adjacent cell (zero gradient) or, along a periodic axis, the mean
    of the two cells that meet there.
    """
    padded = _pad(field_ccc, axis, grid.periodic[axis])
    lo = [slice(None)] * 3
    hi = [slice(None)] * 3
    lo[axis], hi[axis] = slice(0, -1), slice(1, None)
    return 0.5 * (padded[tuple(lo)] + padded[tuple(hi)])


def viscous_force_density(
    grid: Grid, u_fcc: FloatArray, v_cfc: FloatArray, w_ccf: FloatArray, mu_ccc: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Viscous force per unit volume ``div(2 mu_eff S)`` at the three face families (N/m3).

    Parameters
    ----------
    grid : Grid
        The fluid grid.
    u_fcc, v_cfc, w_ccf : ndarray
        Face velocities (m/s).
    mu_ccc : ndarray
        Effective dynamic viscosity ``rho (nu + nu_t)`` at cell centres (Pa s).

    Returns
    -------
    fx_fcc, fy_cfc, fz_ccf : ndarray

    Notes
    -----
    ``f_a = d/dx_b [ mu (du_a/dx_b + du_b/dx_a) ]`` on the MAC stencil: the normal stress
    ``2 mu du_a/dx_a`` at cell centres, the shear stresses at cell edges with ``mu`` the mean
    of the four cells around the edge. Outside a wall the velocity is continued with zero
    gradient, and faces on a wall get no force (grains never occupy wall faces' control volumes
    with a significant fraction there; the wall is a DEM plane).
    """
    h = grid.spacing
    per = grid.periodic
    vel = (u_fcc, v_cfc, w_ccf)
    out = []
    for a in range(3):
        ua = vel[a]
        shape = ua.shape
        f = np.zeros(shape)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a], hi[a] = slice(0, -1), slice(1, None)
        tau_aa = 2.0 * mu_ccc * (ua[tuple(hi)] - ua[tuple(lo)]) / h[a]
        if per[a]:
            tp = _pad(tau_aa, a, True)
            f += (tp[tuple(hi)] - tp[tuple(lo)]) / h[a]
        else:
            inner = [slice(None)] * 3
            inner[a] = slice(1, -1)
            f[tuple(inner)] += (tau_aa[tuple(hi)] - tau_aa[tuple(lo)]) / h[a]
        for b in range(3):
            if b == a:
                continue
            lob = [slice(None)] * 3
            hib = [slice(None)] * 3
            lob[b], hib[b] = slice(0, -1), slice(1, None)
            up = _pad(ua, b, per[b])
            dua_db = (up[tuple(hib)] - up[tuple(lob)]) / h[b]
            vp = _pad(vel[b], a, per[a])
            dub_da = (vp[tuple(hi)] - vp[tuple(lo)]) / h[a]
            mp = _pad(_pad(mu_ccc, a, per[a]), b, per[b])
            mu_a = 0.5 * (mp[tuple(hi)] + mp[tuple(lo)])
            mu_e = 0.5 * (mu_a[tuple(hib)] + mu_a[tuple(lob)])
            tau_ab = mu_e * (dua_db + dub_da)
            f += (tau_ab[tuple(hib)] - tau_ab[tuple(lob)]) / h[b]
        if not per[a]:
            first = [slice(None)] * 3
            last = [slice(None)] * 3
            first[a], last[a] = 0, -1
            f[tuple(first)] = 0.0
            f[tuple(last)] = 0.0
        out.append(f)
    return out[0], out[1], out[2]


def pressure_force_density(grid: Grid, p_ccc: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``-grad P`` at the three face families (N/m3); 0 on wall faces."""
    out = []
    for a in range(3):
        h = grid.spacing[a]
        shape = grid.face_shape(a)
        f = np.zeros(shape)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a], hi[a] = slice(0, -1), slice(1, None)
        if grid.periodic[a]:
            pp = _pad(p_ccc, a, True)
            f[...] = -(pp[tuple(hi)] - pp[tuple(lo)]) / h
        else:
            inner = [slice(None)] * 3
            inner[a] = slice(1, -1)
            f[tuple(inner)] = -(p_ccc[tuple(hi)] - p_ccc[tuple(lo)]) / h
        out.append(f)
    return out[0], out[1], out[2]


def fluid_force_density(
    grid: Grid,
    p_ccc: FloatArray,
    u_fcc: FloatArray | None = None,
    v_cfc: FloatArray | None = None,
    w_ccf: FloatArray | None = None,
    mu_ccc: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fluid force per unit volume ``f = -grad P + div(2 mu_eff S)`` at the faces (Eq. (A.3.43)).

    Parameters
    ----------
    grid : Grid
        The fluid grid.
    p_ccc : ndarray
        Pressure (Pa), including the hydrostatic part, so that buoyancy comes out of it.
    u_fcc, v_cfc, w_ccf : ndarray, optional
        Face velocities (m/s); with ``mu_ccc`` they add the viscous part.
    mu_ccc : ndarray, optional
        Effective dynamic viscosity (Pa s).

    Returns
    -------
    fx_fcc, fy_cfc, fz_ccf : ndarray
    """
    fx, fy, fz = pressure_force_density(grid, p_ccc)
    if mu_ccc is not None and u_fcc is not None and v_cfc is not None and w_ccf is not None:
        vx, vy, vz = viscous_force_density(grid, u_fcc, v_cfc, w_ccf, mu_ccc)
        fx, fy, fz = fx + vx, fy + vy, fz + vz
    return fx, fy, fz


def integrate_fluid_force(
    solid: SolidFraction,
    fx_fcc: FloatArray,
    fy_cfc: FloatArray,
    fz_ccf: FloatArray,
    position: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Fluid force and torque on each body, the alpha-weighted volume integral (A.3.43, A.3.56).

    Parameters
    ----------
    solid : SolidFraction
        With ``fcc``, ``cfc`` and ``ccf`` computed.
    fx_fcc, fy_cfc, fz_ccf : ndarray
        Force density components at their faces (N/m3), e.g. from :func:`fluid_force_density`.
    position : (N, 3) ndarray
        Centres of mass (m).

    Returns
    -------
    force, torque : (N, 3) ndarray
        ``F_b = sum alpha f V`` (N) and ``N_b = sum alpha (x - x_G) x f V`` (N m) over the
        locations the body owns.

    Notes
    -----
    Each component is summed at its own staggered location, so no interpolation enters; along a
    periodic axis the duplicate last face is left out.
    """
    sparse = sparse_solids(_only(solid, LOCATIONS_UVW))
    densities = dict(zip(LOCATIONS_UVW, (fx_fcc, fy_cfc, fz_ccf), strict=True))
    return integrate_sparse_force(sparse, densities, position, weighted=True)


def integrate_sparse_force(
    solids: Mapping[str, SparseSolid],
    force_density: Mapping[str, FloatArray],
    position: FloatArray,
    weighted: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """Force and torque on each body from its covered locations only (A.3.43, A.3.56).

    Parameters
    ----------
    solids : mapping of str to SparseSolid
        The lattices that carry the force components: staggered ones (``fcc``, ``cfc``,
        ``ccf``) each give their component, a collocated one (OpenFOAM's cells) all three.
    force_density : mapping of str to ndarray
        Per lattice: the force density (N/m3) on the whole lattice (its shape, + (3,) when
        collocated) or at its covered locations only ((M,) or (M, 3)).
    position : (N, 3) ndarray
        Centres of mass (m); owners ``>= N`` (the bed) are left out.
    weighted : bool, optional
        ``True``: ``F_b = sum alpha f V`` (the A.3.43 integral); ``False``: ``sum f V`` over the
        covered locations (the exchange force, whose integrand carries the fraction already).

    Returns
    -------
    force, torque : (N, 3) ndarray
        ``F_b`` (N) and ``N_b = sum w (x - x_G) x f V`` (N m) over the locations ``b`` owns, summed
        in lattice order (the numbers of :func:`integrate_fluid_force`, bit for bit). Along a
        periodic axis the duplicate last face is left out.
    """
    pos = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
    force = np.zeros((pos.shape[0], 3))
    torque = np.zeros((pos.shape[0], 3))
    for loc, solid in solids.items():
        lattice = solid.lattice
        origin, spacing, counts, wrap, period = _lattice_arrays(lattice)
        dens = np.asarray(force_density[loc], dtype=np.float64)
        comps = (lattice.component,) if lattice.component is not None else (0, 1, 2)
        collocated = lattice.component is None
        flat_size = lattice.size
        if dens.shape[: dens.ndim - (1 if collocated else 0)] == tuple(lattice.shape):
            dens = dens.reshape((flat_size, 3) if collocated else (flat_size,))[solid.index]
        elif dens.shape[0] != solid.size:
            raise CouplerError(f"integrate_sparse_force: {loc}: force density of shape {dens.shape}")
        weight = solid.alpha if weighted else np.ones(solid.size)
        skip_axis, skip_from = -1, 0
        for a in range(3):
            if wrap[a] > 0 and counts[a] > wrap[a]:
                skip_axis, skip_from = a, int(wrap[a])
        for c in comps:
            values = np.ascontiguousarray(dens[:, c] if collocated else dens)
            sparse_component_force(
                origin, spacing, period, counts, skip_axis, skip_from, solid.index, weight, solid.owner,
                values, pos, int(c), force, torque,
            )  # fmt: skip
    return force, torque
