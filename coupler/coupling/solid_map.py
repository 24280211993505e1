"""Body poses -> solid fraction and rigid velocity on any fluid's locations; per-body sums back.

The map is engine-agnostic: it works on the :class:`~coupler.coupling.participant.Lattice` sets a
fluid participant names (the native fluid's staggered ``fcc``/``cfc``/``ccf`` and ``ccc``,
OpenFOAM's cell centres ``cell``), so the native and the external path see the same solid to
round-off (the same kernels on the same points).

* **Solid fraction** of the union of each body's spheres, ``n_sub^3`` sub-samples per control
  volume, the owner of a location being the body with the largest share there, never a single
  sphere (:func:`coupler.native.solid_kernels.union_solid_fraction`).
* **Fixed bed**: immovable spheres (and for a flat bed, the cells below its elevation) computed
  once; it is owner ``n_bodies``, at rest, and owns a location where its fraction exceeds the
  grains'; ``alpha = min(1, alpha_grains + alpha_bed)``.
* **Rigid velocity** ``u_s = v_G + omega x (x - x_G)`` of the owner (Eq. (A.3.61)), minimum image
  across periodic axes.
* **Reset masks**: the *limit* reset (``u = u_s`` wherever ``alpha > 0``) for owners flagged in
  ``limit_owner``, the mass-weighted *blend* of Eq. (A.3.70) elsewhere (``solid_limit`` 0/1).
* **Per-body sums** ``F_b = sum w f V``, ``N_b = sum w (x - x_G) x f V`` over the locations the
  body owns, ``w = alpha`` (weighted) or 1 (Eqs. (A.3.43), (A.3.56)); on a staggered set only its
  own component enters, and along a periodic axis the duplicate last face is left out.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from coupler.coupling.participant import Lattice
from coupler.errors import CouplerError
from coupler.native.solid_kernels import (
    integrate_component_force,
    overlay_bodies_on_bed,
    owner_density_and_limit,
    rigid_velocity_component,
    union_solid_fraction,
)

__all__ = ["FixedBed", "SolidMap", "bed_from_case", "native_lattices"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Sub-samples per axis of the solid fraction (error: coupler.native.solid.solid_fraction).
SOLID_SUBSAMPLES = 4


@dataclass(frozen=True)
class FixedBed:
    """The immovable bed: spheres and, for a flat bed, the level below which all is solid.

    Attributes
    ----------
    centres : (M, 3) ndarray
        Bed sphere centres (m).
    radii : (M,) ndarray
        Bed sphere radii (m).
    level : float or None
        Flat-bed elevation (m): a control volume below it is solid in proportion to the part of
        its height below the level.
    density : float
        kg/m3 (it enters the blend of Eq. (A.3.70)).
    """

    centres: FloatArray
    radii: FloatArray
    level: float | None
    density: float


def bed_from_case(case: object) -> FixedBed | None:
    """The case's fixed bed (``[bed]``), None without one."""
    bed = case.bed
    if bed is None:
        return None
    from coupler.placement import fixed_bed_spheres

    centres, radii = fixed_bed_spheres(case)
    level = None
    if bed.type == "flat":
        level = float(case.domain.lower[2] if bed.elevation is None else bed.elevation)
    density = float(case.grains.density) if case.grains is not None else 2650.0
    return FixedBed(np.asarray(centres, dtype=np.float64).reshape(-1, 3), np.asarray(radii, dtype=np.float64),
                    level, density)


def native_lattices(lower: npt.ArrayLike, shape: tuple[int, int, int], spacing: npt.ArrayLike,
                    periodic: tuple[bool, bool, bool]) -> dict[str, Lattice]:
    """The four location sets of a staggered (MAC) grid: ``fcc``, ``cfc``, ``ccf``, ``ccc``.

    Face set ``a`` has ``n_a + 1`` locations along axis ``a`` at ``lower + i h``; the others sit at
    cell centres ``lower + (i + 1/2) h`` (coupler.native.grid).
    """
    lo = np.asarray(lower, dtype=np.float64)
    h = np.asarray(spacing, dtype=np.float64)
    out = {}
    for name, comp in (("fcc", 0), ("cfc", 1), ("ccf", 2), ("ccc", None)):
        origin = np.array([lo[a] + (0.0 if a == comp else 0.5 * h[a]) for a in range(3)])
        counts = tuple(int(shape[a]) + (1 if a == comp else 0) for a in range(3))
        wrap = tuple(int(shape[a]) for a in range(3))
        out[name] = Lattice(origin, h.copy(), counts, tuple(bool(p) for p in periodic), wrap, comp)
    return out


def _duplicate_cut(lat: Lattice) -> tuple[slice, ...]:
    """Index that drops the repeated last location along periodic axes."""
    wrap = lat.wrap_counts
    return tuple(slice(0, int(wrap[a])) if wrap[a] and lat.shape[a] > wrap[a] else slice(None) for a in range(3))


def _copy_duplicates(lat: Lattice, arrays: tuple[np.ndarray, ...]) -> None:
    wrap = lat.wrap_counts
    for a in range(3):
        if wrap[a] and lat.shape[a] > wrap[a]:
            first = [slice(None)] * 3
            last = [slice(None)] * 3
            first[a], last[a] = 0, -1
            for arr in arrays:
                arr[tuple(last)] = arr[tuple(first)]


class SolidMap:
    """Solid fraction, owners and rigid velocity of a set of bodies on a fluid's lattices.

    Parameters
    ----------
    lattices : dict of str to Lattice
        The fluid's location sets (:meth:`FluidParticipant.lattices`).
    sphere_radius : (S,) ndarray
        Radii of the bodies' spheres (m).
    sphere_body : (S,) int ndarray
        Body of each sphere, ``0 .. n_bodies - 1``.
    body_density : (N,) ndarray
        Density of each body (kg/m3).
    bed : FixedBed or None
        The fixed bed (owner ``n_bodies``, at rest).
    limit_owner : (N + 1,) bool ndarray or None
        Owners (bodies, then the bed) reset with the limit ``u = u_s``; None: none (all blend).
    n_sub : int
        Sub-samples per axis and control volume.
    """

    def __init__(
        self,
        lattices: Mapping[str, Lattice],
        sphere_radius: npt.ArrayLike,
        sphere_body: npt.ArrayLike,
        body_density: npt.ArrayLike,
        bed: FixedBed | None = None,
        limit_owner: npt.ArrayLike | None = None,
        n_sub: int = SOLID_SUBSAMPLES,
    ) -> None:
        self.lattices = dict(lattices)
        self.sphere_radius = np.ascontiguousarray(sphere_radius, dtype=np.float64).reshape(-1)
        self.sphere_body = np.asarray(sphere_body, dtype=np.int64).reshape(-1)
        self.body_density = np.asarray(body_density, dtype=np.float64).reshape(-1)
        self.n_bodies = len(self.body_density)
        if self.sphere_body.size and (self.sphere_body.min() < 0 or self.sphere_body.max() >= self.n_bodies):
            raise CouplerError(f"SolidMap: sphere body ids must lie in 0..{self.n_bodies - 1}")
        if len(self.sphere_radius) != len(self.sphere_body):
            raise CouplerError(f"SolidMap: {len(self.sphere_radius)} radii, {len(self.sphere_body)} body ids")
        self.bed = bed
        self.n_sub = int(n_sub)
        limit = np.zeros(self.n_bodies + 1, dtype=bool)
        if limit_owner is not None:
            limit[:] = np.asarray(limit_owner, dtype=bool).reshape(-1)
        self.limit_owner = limit
        self.owner_density = np.append(self.body_density, bed.density if bed is not None else 0.0)
        self.alpha: dict[str, FloatArray] = {}
        self.owner: dict[str, IntArray] = {}
        self._cache = None
        self._bed_alpha = {name: self._bed_fraction(lat) for name, lat in self.lattices.items()} if bed else {}
        #: the bed alone per set: (min(1, alpha_bed), owner n_bodies where alpha_bed > 0, else -1)
        self._bed_base = {
            name: (np.minimum(1.0, a_b), np.where(a_b > 0.0, self.n_bodies, -1).astype(np.int64))
            for name, a_b in self._bed_alpha.items()
        }
        self.collocated = next((n for n, lat in self.lattices.items() if lat.component is None), None)

    # ------------------------------------------------------------------ solid fraction
    def _union(self, lat: Lattice, pos: FloatArray, rad: FloatArray, body: IntArray,
               n_bodies: int) -> tuple[FloatArray, IntArray]:
        order = np.argsort(body, kind="stable")
        pos, rad = np.ascontiguousarray(pos[order]), np.ascontiguousarray(rad[order])
        start = np.zeros(n_bodies + 1, dtype=np.int64)
        np.cumsum(np.bincount(body, minlength=n_bodies), out=start[1:])
        alpha, owner = union_solid_fraction(np.asarray(lat.origin, dtype=np.float64),
                                            np.asarray(lat.spacing, dtype=np.float64),
                                            np.asarray(lat.shape, dtype=np.int64), lat.wrap_counts,
                                            pos, rad, start, self.n_sub)
        _copy_duplicates(lat, (alpha, owner))
        return alpha, owner

    def _bed_fraction(self, lat: Lattice) -> FloatArray:
        bed = self.bed
        assert bed is not None
        alpha, _ = self._union(lat, bed.centres, bed.radii, np.zeros(len(bed.radii), np.int64), 1)
        if bed.level is not None:
            dz = float(lat.spacing[2])
            z = lat.axis(2)
            below = np.clip((bed.level - (z - 0.5 * dz)) / dz, 0.0, 1.0)
            alpha = np.minimum(1.0, alpha + below[None, None, :])
        return alpha

    def update(self, sphere_position: npt.ArrayLike, active: npt.ArrayLike | None = None) -> None:
        """Solid fraction and owners at the given sphere centres (m); inactive bodies leave.

        Bodies are mapped only on the locations within their reach, in parallel, and a body whose
        spheres moved less than half its sub-sample margin since it was last mapped is not mapped
        again (:class:`coupler.native.solid.SolidCache`): the result is bit for bit that of mapping
        every body afresh.
        """
        from coupler.native.solid import SolidCache

        pos = np.ascontiguousarray(sphere_position, dtype=np.float64).reshape(-1, 3)
        rad, body = self.sphere_radius, self.sphere_body
        if active is not None:
            keep = np.asarray(active, dtype=bool)[body]
            pos, rad, body = pos[keep], rad[keep], body[keep]
        if self._cache is None:
            self._cache = SolidCache(self.lattices, self.n_bodies, n_sub=self.n_sub)
        sparse = self._cache.update(pos, rad, body)
        for name in self.lattices:
            entries = sparse[name]
            if self.bed is None:
                alpha, owner = entries.dense()
            else:
                # the bed alone, then the bodies' covered locations over it (one pass over those)
                base_alpha, base_owner = self._bed_base[name]
                alpha, owner = base_alpha.copy(), base_owner.copy()
                overlay_bodies_on_bed(entries.index, entries.alpha, entries.owner, self._bed_alpha[name].reshape(-1),
                                      self.n_bodies, alpha.reshape(-1), owner.reshape(-1))
            self.alpha[name], self.owner[name] = alpha, owner

    # ------------------------------------------------------------------ what the fluid needs
    def reset_masks(self, name: str) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
        """Locations of set ``name`` reset with the limit, and those blended by Eq. (A.3.70)."""
        alpha, owner = self.alpha[name], self.owner[name]
        covered = alpha > 0.0
        full = covered & (owner >= 0) & self.limit_owner[np.clip(owner, 0, self.n_bodies)]
        return full, covered & ~full

    def solid_velocity(self, position: npt.ArrayLike, velocity: npt.ArrayLike,
                       omega: npt.ArrayLike) -> dict[str, FloatArray]:
        """Rigid velocity of the owner (Eq. (A.3.61)) per set: its component, or all three (m/s)."""
        n = self.n_bodies
        pos, vel, om = (np.zeros((n + 1, 3)) for _ in range(3))
        pos[:n], vel[:n], om[:n] = position, velocity, omega
        out = {}
        for name, lat in self.lattices.items():
            args = (np.asarray(lat.origin, dtype=np.float64), np.asarray(lat.spacing, dtype=np.float64),
                    lat.period, self.owner[name], pos, vel, om)
            if lat.component is not None:
                out[name] = rigid_velocity_component(*args, lat.component)
            else:
                out[name] = np.stack([rigid_velocity_component(*args, c) for c in range(3)], axis=-1)
        return out

    def fluid_fields(self, position: npt.ArrayLike, velocity: npt.ArrayLike,
                     omega: npt.ArrayLike) -> dict[str, dict[str, FloatArray]]:
        """``solid_fraction``, ``solid_velocity``, ``solid_density``, ``solid_limit`` per set."""
        density, limit = {}, {}
        for name in self.lattices:
            owner = self.owner[name]
            rho, lim = np.empty(owner.shape), np.empty(owner.shape)
            # one pass: the owner's density, and the limit set of reset_masks as 0/1
            owner_density_and_limit(self.alpha[name].reshape(-1), owner.reshape(-1), self.owner_density,
                                    self.limit_owner, rho.reshape(-1), lim.reshape(-1))
            density[name], limit[name] = rho, lim
        return {
            "solid_fraction": dict(self.alpha),
            "solid_velocity": self.solid_velocity(position, velocity, omega),
            "solid_density": density,
            "solid_limit": limit,
        }

    # ------------------------------------------------------------------ sums per body
    def reduce(self, values: Mapping[str, npt.ArrayLike], position: npt.ArrayLike, weight: str = "alpha",
               per_volume: bool = True) -> tuple[FloatArray, FloatArray]:
        """Force (N) and torque about ``position`` (N m) per body from per-location values.

        Parameters
        ----------
        values : dict of str to ndarray
            Per set: a force density (N/m3, ``per_volume``) or a force per location (N); on a
            staggered set its component, on a collocated set ``(..., 3)``. Sets not given are
            skipped.
        position : (N, 3) ndarray
            Centres of mass (m).
        weight : {"alpha", "covered"}
            ``w = alpha`` (the volume integral over the solid, Eq. (A.3.43)) or ``w = 1`` at every
            covered location the body owns (the reset's momentum).
        per_volume : bool
            ``values`` are densities (multiplied by the control volume) or already forces.
        """
        n = self.n_bodies
        pos = np.zeros((n + 1, 3))
        pos[:n] = position
        force = np.zeros((n + 1, 3))
        torque = np.zeros((n + 1, 3))
        for name, f in values.items():
            lat = self.lattices[name]
            cut = _duplicate_cut(lat)
            alpha = self.alpha[name]
            w = alpha if weight == "alpha" else (alpha > 0.0).astype(np.float64)
            w = np.ascontiguousarray(w[cut])
            owner = np.ascontiguousarray(self.owner[name][cut])
            dens = np.asarray(f, dtype=np.float64)
            if not per_volume:
                dens = dens / lat.cell_volume
            origin = np.asarray(lat.origin, dtype=np.float64)
            spacing = np.asarray(lat.spacing, dtype=np.float64)
            comps = [lat.component] if lat.component is not None else [0, 1, 2]
            for c in comps:
                d = dens[cut] if lat.component is not None else dens[..., c][cut]
                integrate_component_force(origin, spacing, lat.period, w, owner, np.ascontiguousarray(d), pos, c,
                                          force, torque)
        return force[:n], torque[:n]

    def moved_fluid_mass(self, fluid_density: Mapping[str, npt.ArrayLike], limit_weights: bool) -> FloatArray:
        """Fluid mass moved with each body per velocity component (kg), ``(N, 3)``.

        With ``limit_weights`` the weight is 1 at limit-reset locations and ``alpha`` at blended
        ones (the fluid the reset carries with the grain); otherwise ``alpha`` everywhere on the
        collocated set (the fluid that fills the grain in the one-fluid model).
        """
        n = self.n_bodies
        out = np.zeros((n, 3))
        if limit_weights:
            sets = [(name, lat) for name, lat in self.lattices.items() if lat.component is not None]
            if not sets:
                sets = [(self.collocated, self.lattices[self.collocated])]
            for name, lat in sets:
                full, part = self.reset_masks(name)
                alpha, owner = self.alpha[name], self.owner[name]
                w = np.where(full, 1.0, np.where(part, alpha, 0.0))
                cut = _duplicate_cut(lat)
                w, owner, rho = w[cut], owner[cut], np.asarray(fluid_density[name])[cut]
                sel = (w > 0.0) & (owner >= 0) & (owner < n)
                m = np.bincount(owner[sel], weights=(rho * w)[sel], minlength=n) * lat.cell_volume
                if lat.component is not None:
                    out[:, lat.component] = m
                else:
                    out[:] = m[:, None]
            return out
        name = self.collocated
        if name is None:
            raise CouplerError("SolidMap: the fluid has no collocated (cell-centred) location set")
        lat = self.lattices[name]
        owner, alpha, rho = self.owner[name], self.alpha[name], np.asarray(fluid_density[name])
        sel = (owner >= 0) & (owner < n)
        m = np.bincount(owner[sel], weights=(alpha * rho)[sel], minlength=n) * lat.cell_volume
        out[:] = m[:, None]
        return out

    def body_volume(self) -> FloatArray:
        """Volume per body from the collocated set it owns, ``sum alpha V`` (m3)."""
        name = self.collocated
        if name is None:
            raise CouplerError("SolidMap: the fluid has no collocated (cell-centred) location set")
        own, alpha = self.owner[name], self.alpha[name]
        sel = (own >= 0) & (own < self.n_bodies)
        return np.bincount(own[sel], weights=alpha[sel], minlength=self.n_bodies) * self.lattices[name].cell_volume

    def cell_fraction(self) -> FloatArray:
        """Solid fraction on the collocated set (the ``solid_fraction`` output field)."""
        if self.collocated is None:
            raise CouplerError("SolidMap: the fluid has no collocated (cell-centred) location set")
        return self.alpha[self.collocated]
