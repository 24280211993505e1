"""Gravel feed at the inlet (``grains.feed``): grains that enter the flume at a set mass rate.

A flume run by a sediment feeder gets grains at a constant mass rate ``R`` (kg/s), shared among
the fed classes by their mass fractions ``w_c`` (the ``fraction`` of each ``[[grains.classes]]``
entry, on a mass basis, renormalised over the fed classes). Each class keeps its own clock: its
``j``-th grain (mass ``m_c``) is due when the middle of its mass is,

    t_{c,j} = start + (j + 1/2) m_c / (w_c R),                                      j = 0, 1, ...

so that by a time ``t`` the class has received ``w_c R (t - start)`` to within half of one of its
grains, and all classes together ``R (t - start)`` to within half a grain of each class. The schedule to
``time.end`` is known before the run: its grains are appended to the initial ones
(:func:`coupler.placement.initial_bodies`), parked outside the box upstream (``PARK_OFFSET``) and
inactive (no motion, no contacts, no solid fraction) until they are due. A due grain enters at a
random position and orientation inside ``grains.feed.region`` where none of its spheres touches a
wall, the fixed bed or an active grain (up to ``PLACEMENT_TRIES`` draws per DEM call); when the
region is full it waits for the next call (its actual entry time is kept, ``DemModel.entry_time``).
Only the native DEM feeds (LIGGGHTS is refused by the case check).

**Recirculation** (``grains.feed.recirculate = true``): the flume's sediment return, as in a
recirculating laboratory flume. A grain that leaves the box (the kernel freezes it where it crossed
the exit face and dates the exit) enters again, the same body with its class and shape, at the
start of the next DEM call (:meth:`coupler.native.dem.model.DemModel.recirculate`), in the feed
region at the feed velocity where it touches nothing, by the same draws as a fed grain
(:func:`free_entry`); when the region is full it waits, frozen past the exit, for the next call.
So the number of grains in the box is conserved to the grains waiting for a place. Every exit is
logged (body, time, position: ``results.h5`` ``/exits``), since a body may now leave many times;
``/bodies/exit_time`` keeps its first exit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.errors import CaseError

__all__ = ["FeedSchedule", "check_feed", "feed_schedule", "MAX_FED_GRAINS", "PARK_OFFSET", "PLACEMENT_TRIES"]

FloatArray = npt.NDArray[np.float64]
#: Largest number of grains a feed may schedule to ``time.end`` (each is a body of the DEM).
MAX_FED_GRAINS = 20_000
#: Distance (m) upstream of the box where the grains wait for their entry time.
PARK_OFFSET = 1.0
#: Random positions tried per due grain and DEM call before it waits for the next call.
PLACEMENT_TRIES = 40


@dataclass(frozen=True)
class FeedSchedule:
    """The fed grains of a run, in entry order.

    Attributes
    ----------
    class_index : (K,) int
        Class (template) of each fed grain.
    entry_time : (K,) float
        Time it is due (s).
    lower, upper : (3,) float
        The entry region (m): every sphere of an entering grain lies inside it.
    velocity : (3,) float
        Entry velocity (m/s).
    seed : int
        Seed of the entry positions and orientations.
    rate : float
        The set mass rate (kg/s); 0 for a recirculation without a feed.
    recirculate : bool
        Grains that leave enter again in the region (see the module docstring).
    """

    class_index: npt.NDArray[np.int64]
    entry_time: FloatArray
    lower: FloatArray
    upper: FloatArray
    velocity: FloatArray
    seed: int
    rate: float
    recirculate: bool = False

    @property
    def count(self) -> int:
        return len(self.class_index)

    def park_positions(self) -> FloatArray:
        """Where the grains wait (m): a row upstream of the box, ``PARK_OFFSET`` before ``lower``."""
        centre = 0.5 * (self.lower + self.upper)
        out = np.tile(centre, (self.count, 1))
        out[:, 0] = self.lower[0] - PARK_OFFSET
        return out


def _default_region(case: Any, bounding_max: float) -> tuple[FloatArray, FloatArray]:
    from coupler.placement import bed_top

    lower = np.array(case.domain.lower, dtype=np.float64)
    upper = np.array(case.domain.upper, dtype=np.float64)
    lower[2] = bed_top(case)
    upper[0] = lower[0] + 4.0 * bounding_max
    return lower, upper


def _default_velocity(case: Any) -> FloatArray:
    b = case.boundaries.face("x_min")
    if b.type == "inflow" and b.velocity is not None:
        return np.array([float(b.velocity), 0.0, 0.0])
    return np.zeros(3)


def feed_schedule(case: Any, masses: npt.ArrayLike, bounding: npt.ArrayLike) -> FeedSchedule | None:
    """The feed of ``case`` to ``time.end`` (None without ``grains.feed``).

    Parameters
    ----------
    case : coupler.case.Case
    masses, bounding : (C,) arrays
        Mass (kg) and bounding radius (m) of each class template.

    Raises
    ------
    CaseError
        A region smaller than a fed grain, or more than :data:`MAX_FED_GRAINS` grains to ``time.end``.
    """
    spec = case.grains
    feed = spec.feed if spec is not None else None
    if feed is None:
        return None
    src = case.source_path
    names = [c.name for c in spec.classes]
    fed = [names.index(n) for n in feed.classes] if feed.classes is not None else list(range(len(names)))
    fed = sorted(set(fed))
    masses = np.asarray(masses, dtype=np.float64)
    bounding = np.asarray(bounding, dtype=np.float64)
    fractions = np.array([spec.classes[k].fraction for k in fed], dtype=np.float64)
    if spec.fraction_basis == "number":
        fractions = fractions * masses[fed]
    share = fractions / fractions.sum()
    if feed.region is not None:
        lower, upper = np.array(feed.region.lower, float), np.array(feed.region.upper, float)
    else:
        lower, upper = _default_region(case, float(bounding[fed].max()))
    for k in fed:
        if np.any(upper - lower < 2.0 * bounding[k]):
            raise CaseError(
                f"{src}: grains.feed.region: {lower.round(4).tolist()}..{upper.round(4).tolist()} m is smaller than "
                f"a grain of class {names[k]} (bounding diameter {2.0 * bounding[k]:.4g} m)"
            )
    rate = 0.0 if feed.rate is None else float(feed.rate)
    velocity = np.array(feed.velocity, float) if feed.velocity is not None else _default_velocity(case)
    if rate == 0.0:
        return FeedSchedule(np.zeros(0, np.int64), np.zeros(0), lower, upper, velocity, int(spec.seed), 0.0,
                            bool(feed.recirculate))
    span = case.time.end - feed.start
    expected = sum(math.floor(span * share[i] * feed.rate / masses[k] + 0.5) for i, k in enumerate(fed))
    if expected > MAX_FED_GRAINS:
        raise CaseError(
            f"{src}: grains.feed.rate: {feed.rate:g} kg/s over {span:g} s feeds {expected} grains, above the "
            f"{MAX_FED_GRAINS} the native DEM takes as a feed"
        )
    times, classes = [], []
    for i, k in enumerate(fed):
        period = masses[k] / (share[i] * feed.rate)
        n = max(0, math.floor(span / period * (1.0 + 1e-12) + 0.5))
        times.append(feed.start + period * (np.arange(n) + 0.5))
        classes.append(np.full(n, k, dtype=np.int64))
    t = np.concatenate(times) if times else np.zeros(0)
    c = np.concatenate(classes) if classes else np.zeros(0, np.int64)
    order = np.lexsort((c, t))
    return FeedSchedule(c[order], t[order], lower, upper, velocity, int(spec.seed), rate, bool(feed.recirculate))


def check_feed(case: Any) -> None:
    """Refuse a feed that cannot run (``coupler validate``; a run refuses it when it builds the DEM)."""
    if case.grains is None or case.grains.feed is None:
        return
    from coupler.grains import grain_templates

    grains = [t.grain for t in grain_templates(case)]
    feed_schedule(case, [g.mass for g in grains], [g.bounding_radius for g in grains])


def random_unit_quaternion(rng: np.random.Generator) -> FloatArray:
    """One uniformly distributed unit quaternion, scalar first (Shoemake)."""
    u1, u2, u3 = rng.random(3)
    a, b = math.sqrt(1.0 - u1), math.sqrt(u1)
    q = np.array([a * math.sin(2 * math.pi * u2), a * math.cos(2 * math.pi * u2),
                  b * math.sin(2 * math.pi * u3), b * math.cos(2 * math.pi * u3)])
    return -q if q[0] < 0 else q


def free_entry(
    offsets: FloatArray,
    radii: FloatArray,
    bounding: float,
    lower: FloatArray,
    upper: FloatArray,
    other_centres: FloatArray,
    other_radii: FloatArray,
    wall_point: FloatArray,
    wall_normal: FloatArray,
    rng: np.random.Generator,
    tries: int = PLACEMENT_TRIES,
) -> tuple[FloatArray, FloatArray] | None:
    """A centre of mass (m) and orientation where a clump touches nothing, or None.

    Parameters
    ----------
    offsets : (S, 3) array
        The clump's sphere centres in its body frame (m); ``radii`` (S,) their radii (m).
    bounding : float
        Its bounding radius about the centre of mass (m): the centre is drawn in the region
        shrunk by it, so every sphere lies inside ``lower..upper``.
    other_centres, other_radii : (M, 3), (M,)
        Spheres already there (active grains and the fixed bed).
    wall_point, wall_normal : (W, 3)
        Wall planes, inward normals: each sphere must clear them by its radius.
    """
    from coupler.placement import rotation_matrix

    lo, hi = lower + bounding, upper - bounding
    reach = bounding + (float(other_radii.max()) if len(other_radii) else 0.0)
    near_box = np.all((other_centres > lo - reach) & (other_centres < hi + reach), axis=1) if len(other_radii) else None
    centres = other_centres[near_box] if near_box is not None else np.zeros((0, 3))
    r_other = other_radii[near_box] if near_box is not None else np.zeros(0)
    for _ in range(tries):
        p = lo + rng.random(3) * (hi - lo)
        q = random_unit_quaternion(rng)
        world = p + offsets @ rotation_matrix(q).T
        if len(wall_normal):
            clear = ((world[:, None, :] - wall_point[None]) * wall_normal[None]).sum(axis=2) - radii[:, None]
            if clear.min() < 0.0:
                continue
        if len(r_other):
            gap = np.linalg.norm(world[:, None, :] - centres[None], axis=2) - radii[:, None] - r_other[None]
            if gap.min() < 0.0:
                continue
        return p, q
    return None
