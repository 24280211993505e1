"""Initial state of the grains and the fixed rough bed, shared by both paths.

The native DEM and LIGGGHTS start from exactly the state this module builds: the
same seed gives the same classes, positions (centres of mass), orientations and
velocities. Placement never overlaps bounding spheres, so a scene starts without
contact forces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from coupler.case import Box, Case
from coupler.errors import CaseError
from coupler.grains import Grain, grain_templates

__all__ = [
    "InitialBodies",
    "initial_bodies",
    "initial_run_results",
    "fixed_bed_spheres",
    "bed_top",
    "class_counts",
    "random_quaternions",
    "BED_POROSITY",
    "rotation_matrix",
]

FloatArray = npt.NDArray[np.float64]

#: Porosity assumed to turn ``grains.packing_height`` into a number of grains.
BED_POROSITY = 0.4


@dataclass(frozen=True)
class InitialBodies:
    """Initial bodies: templates (one per class) and per-body state (world frame, SI)."""

    templates: list[Grain]
    class_names: list[str]
    class_index: npt.NDArray[np.int64]
    position: FloatArray
    quaternion: FloatArray
    velocity: FloatArray
    omega: FloatArray
    #: Time each body enters the box (s): 0 for the grains there at the start, the schedule of
    #: ``grains.feed`` for the fed ones (:mod:`coupler.feed`); None: all there at the start.
    entry_time: FloatArray | None = None
    feed: object | None = None

    @property
    def count(self) -> int:
        return len(self.class_index)

    @property
    def entry_times(self) -> FloatArray:
        """:attr:`entry_time`, zeros when no grain is fed (s)."""
        return np.zeros(self.count) if self.entry_time is None else self.entry_time

    @property
    def diameter(self) -> FloatArray:
        """Equivalent-volume diameter of each body (m)."""
        d = np.array([g.equivalent_diameter for g in self.templates])
        return d[self.class_index]

    @property
    def mass(self) -> FloatArray:
        m = np.array([g.mass for g in self.templates])
        return m[self.class_index]


def random_quaternions(rng: np.random.Generator, n: int) -> FloatArray:
    """Uniformly distributed unit quaternions (scalar first), Shoemake's method."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    q = np.stack(
        [
            a * np.sin(2 * np.pi * u2),
            a * np.cos(2 * np.pi * u2),
            b * np.sin(2 * np.pi * u3),
            b * np.cos(2 * np.pi * u3),
        ],
        axis=1,
    )
    q[q[:, 0] < 0] *= -1.0
    return q


def class_counts(fractions: npt.ArrayLike, masses: npt.ArrayLike, total: int, basis: str) -> npt.NDArray[np.int64]:
    """Grains per class for ``total`` grains: by number or by mass fractions (largest remainder)."""
    f = np.asarray(fractions, dtype=np.float64)
    if basis == "mass":
        f = f / np.asarray(masses, dtype=np.float64)
    f = f / f.sum()
    exact = f * total
    counts = np.floor(exact).astype(np.int64)
    short = total - counts.sum()
    for k in np.argsort(-(exact - counts), kind="stable")[:short]:
        counts[k] += 1
    return counts


def bed_top(case: Case) -> float:
    """Highest z (m) of the fixed bed (the domain bottom without a bed)."""
    bed = case.bed
    z0 = case.domain.lower[2] if bed is None or bed.elevation is None else bed.elevation
    if bed is None or bed.type == "flat":
        return z0
    centres, radii = fixed_bed_spheres(case)
    return float((centres[:, 2] + radii).max()) if len(radii) else z0


def fixed_bed_spheres(case: Case) -> tuple[FloatArray, FloatArray]:
    """Centres (M, 3) and radii (M,) of the immovable spheres of a rough bed (m).

    ``hexagonal``: close-packed rows (spacing d along x, d sqrt(3)/2 across), layers
    stacked in the hollows (d sqrt(2/3) apart). ``random``: the same lattice with the
    centres jittered by up to 0.2 d in x, y and 0.25 d downward in z (seeded), a rough
    surface without gaps larger than a sphere.
    """
    bed = case.bed
    if bed is None or bed.type != "grains":
        return np.zeros((0, 3)), np.zeros(0)
    assert bed.grain_diameter is not None
    d = bed.grain_diameter
    lo, hi = np.array(case.domain.lower), np.array(case.domain.upper)
    z0 = lo[2] if bed.elevation is None else bed.elevation
    periodic = case.boundaries.periodic
    rng = np.random.default_rng(bed.seed)
    dy = d * math.sqrt(3.0) / 2.0
    centres = []
    for layer in range(bed.layers):
        shift_x = 0.5 * d if layer % 2 else 0.0
        shift_y = dy / 3.0 if layer % 2 else 0.0
        z = z0 + d / 2.0 + layer * d * math.sqrt(2.0 / 3.0)
        ny = int(math.floor((hi[1] - lo[1]) / dy)) if periodic[1] else int(math.floor((hi[1] - lo[1] - d) / dy)) + 1
        for j in range(max(ny, 1)):
            y = lo[1] + (d / 2.0 if not periodic[1] else 0.0) + j * dy + shift_y
            row_shift = 0.5 * d if j % 2 else 0.0
            nx = int(math.floor((hi[0] - lo[0]) / d)) if periodic[0] else int(math.floor((hi[0] - lo[0] - d) / d)) + 1
            for i in range(max(nx, 1)):
                x = lo[0] + (d / 2.0 if not periodic[0] else 0.0) + i * d + (row_shift + shift_x) % d
                if not periodic[0] and x > hi[0] - d / 2.0 + 1e-12:
                    continue
                if not periodic[1] and y > hi[1] - d / 2.0 + 1e-12:
                    continue
                centres.append((x, y, z))
    c = np.array(centres, dtype=np.float64).reshape(-1, 3)
    if bed.arrangement == "random" and len(c):
        c[:, 0:2] += rng.uniform(-0.2 * d, 0.2 * d, size=(len(c), 2))
        c[:, 2] += rng.uniform(-0.25 * d, 0.0, size=len(c))
        for axis in (0, 1):
            if periodic[axis]:
                c[:, axis] = lo[axis] + np.mod(c[:, axis] - lo[axis], hi[axis] - lo[axis])
            else:
                c[:, axis] = np.clip(c[:, axis], lo[axis] + d / 2.0, hi[axis] - d / 2.0)
        c[:, 2] = np.maximum(c[:, 2], z0 + d / 2.0 - 0.25 * d)
    return c, np.full(len(c), d / 2.0)


def _placement_region(case: Case) -> Box:
    assert case.grains is not None
    if case.grains.region is not None:
        return case.grains.region
    lower = list(case.domain.lower)
    lower[2] = bed_top(case)
    return Box(lower=tuple(lower), upper=case.domain.upper)


def initial_bodies(case: Case) -> InitialBodies:
    """The bodies of a case (deterministic for ``grains.seed``): the grains there at the start,
    then those of ``grains.feed`` (parked upstream of the box until their entry time, :mod:`coupler.feed`).

    Raises
    ------
    CaseError
        Bodies that do not fit, overlap at start or lie outside the domain; a feed that cannot fit.
    """
    bodies = _starting_bodies(case)
    if case.grains is None or case.grains.feed is None:
        return bodies
    from coupler.feed import feed_schedule

    grains = bodies.templates
    schedule = feed_schedule(case, [g.mass for g in grains], [g.bounding_radius for g in grains])
    k = schedule.count
    cat = np.concatenate
    return InitialBodies(
        grains, bodies.class_names, cat([bodies.class_index, schedule.class_index]),
        cat([bodies.position, schedule.park_positions()]),
        cat([bodies.quaternion, np.tile([1.0, 0.0, 0.0, 0.0], (k, 1))]),
        cat([bodies.velocity, np.zeros((k, 3))]), cat([bodies.omega, np.zeros((k, 3))]),
        entry_time=cat([np.zeros(bodies.count), schedule.entry_time]), feed=schedule,
    )


def _starting_bodies(case: Case) -> InitialBodies:
    """The grains in the box at t = 0."""
    spec = case.grains
    if spec is None:
        return InitialBodies([], [], np.zeros(0, np.int64), *(np.zeros((0, k)) for k in (3, 4, 3, 3)))
    templates = grain_templates(case)
    grains = [t.grain for t in templates]
    names = [t.name for t in templates]
    src = case.source_path
    if spec.initial is not None:
        return _from_run(case, templates)
    rng = np.random.default_rng(spec.seed)
    if spec.placement == "explicit":
        index = np.array([names.index(b.class_name) for b in spec.bodies], dtype=np.int64)
        position = np.array([b.position for b in spec.bodies], dtype=np.float64)
        quaternion = np.array([b.quaternion for b in spec.bodies], dtype=np.float64)
        quaternion /= np.linalg.norm(quaternion, axis=1, keepdims=True)
        velocity = np.array([b.velocity for b in spec.bodies], dtype=np.float64)
        omega = np.array([b.omega for b in spec.bodies], dtype=np.float64)
        _check_inside(case, grains, index, position, quaternion)
        return InitialBodies(grains, names, index, position, quaternion, velocity, omega)

    region = _placement_region(case)
    masses = np.array([g.mass for g in grains])
    if spec.count is not None:
        total = spec.count
    else:
        assert spec.packing_height is not None
        number = class_counts([t.fraction for t in templates], masses, 10**6, spec.fraction_basis) / 1e6
        mean_volume = float(np.sum(number * np.array([g.volume for g in grains])))
        area = (region.upper[0] - region.lower[0]) * (region.upper[1] - region.lower[1])
        total = max(1, int(round((1.0 - BED_POROSITY) * area * spec.packing_height / mean_volume)))
    counts = class_counts([t.fraction for t in templates], masses, total, spec.fraction_basis)
    index = rng.permutation(np.repeat(np.arange(len(grains)), counts)).astype(np.int64)
    bounding = np.array([g.bounding_radius for g in grains])[index]
    if spec.placement == "lattice":
        position = _lattice(region, bounding, rng, src)
    else:
        position = _random_sequential(region, bounding, rng, src)
    quaternion = random_quaternions(rng, total) if spec.random_orientation else np.tile([1.0, 0, 0, 0], (total, 1))
    velocity = np.tile(np.asarray(spec.initial_velocity, dtype=np.float64), (total, 1))
    omega = np.zeros((total, 3))
    return InitialBodies(grains, names, index, position, quaternion, velocity, omega)


#: Depth (fraction of a sphere's radius) by which a grain from an earlier run may rest in a wall: the
#: initial-overlap tolerance of the DEM (coupler.native.dem.model refuses more).
WALL_OVERLAP_TOLERANCE = 0.01


def initial_run_results(case: Case) -> Path:
    """The ``results.h5`` that ``grains.initial.run`` names (relative to the case file's folder).

    Raises
    ------
    CaseError
        If it does not exist (``coupler validate`` checks this too).
    """
    spec = case.grains.initial
    path = Path(spec.run).expanduser()
    if not path.is_absolute():
        source = Path(case.source_path)
        path = (source.parent if source.suffix else Path.cwd()) / path
    if path.is_dir():
        path = path / "results.h5"
    if not path.is_file():
        raise CaseError(f"{case.source_path}: grains.initial.run: {path} does not exist (want a run folder or its "
                        "results.h5)")
    return path


def _from_run(case: Case, templates: list) -> InitialBodies:
    """The grains of a frame of an earlier run (``grains.initial``), checked against this case.

    Every class the run's grains belong to must be a class of this case with the same name and
    the same clump (sphere centres and radii to 1e-9 m, density): the shapes come from the case,
    the poses and velocities from the run. Grains that had left the run's domain are dropped.
    """
    from coupler.case import loads_case
    from coupler.grains import grain_templates
    from coupler.results import ResultsReader

    spec = case.grains.initial
    path = initial_run_results(case)
    key = "grains.initial"
    try:
        with ResultsReader(path) as r:
            if not r.has_bodies or r.n_frames == 0:
                raise CaseError(f"{case.source_path}: {key}.run: {path} holds no grain frames")
            n = r.n_frames
            frame = spec.frame if spec.frame >= 0 else n + spec.frame
            if not 0 <= frame < n:
                raise CaseError(f"{case.source_path}: {key}.frame: {spec.frame} is outside the run's {n} frames")
            t = float(r.time[frame])
            state = {name: r.bodies(name)[frame] for name in ("position", "quaternion", "velocity", "omega")}
            cls = r.bodies("class")
            exit_time = r.bodies("exit_time")
            run_toml = str(r.attrs["case_toml"])
    except OSError as exc:
        raise CaseError(f"{case.source_path}: {key}.run: cannot read {path}: {exc}") from None
    run_case = loads_case(run_toml, source=str(path))
    run_templates = grain_templates(run_case)
    names = [tpl.name for tpl in templates]
    index = np.empty(len(cls), dtype=np.int64)
    for k in range(len(run_templates)):
        theirs = run_templates[k]
        if theirs.name not in names:
            raise CaseError(f"{case.source_path}: grains.classes: the run's class '{theirs.name}' is not a class of "
                            f"this case ({', '.join(names)})")
        ours = templates[names.index(theirs.name)]
        a, b = theirs.grain.spheres_body, ours.grain.spheres_body
        same = (len(a.radii) == len(b.radii) and np.allclose(a.radii, b.radii, rtol=0, atol=1e-9)
                and np.allclose(a.centres, b.centres, rtol=0, atol=1e-9)
                and abs(theirs.grain.mass - ours.grain.mass) <= 1e-9 * ours.grain.mass)
        if not same:
            raise CaseError(f"{case.source_path}: grains.classes: class '{theirs.name}' differs from the run's "
                            "(diameter, shape, shape seed or density): the grains would change shape")
        index[cls == k] = names.index(theirs.name)
    keep = ~(np.isfinite(exit_time) & (exit_time <= t))
    velocity = state["velocity"][keep]
    omega = state["omega"][keep]
    if spec.velocity == "rest":
        velocity, omega = np.zeros_like(velocity), np.zeros_like(omega)
    grains = [tpl.grain for tpl in templates]
    position, quaternion = state["position"][keep], state["quaternion"][keep]
    try:
        # a settled grain rests on a wall by up to the DEM's initial-overlap tolerance
        _check_inside(case, grains, index[keep], position, quaternion, slack=WALL_OVERLAP_TOLERANCE)
    except CaseError as exc:
        raise CaseError(f"{case.source_path}: {key}: the run's grains do not fit this domain: "
                        f"{str(exc).split(': ', 2)[-1]}") from None
    return InitialBodies(grains, names, index[keep], position, quaternion, velocity, omega)


def _lattice(region: Box, bounding: FloatArray, rng: np.random.Generator, src: str) -> FloatArray:
    """Cubic lattice of pitch 2 max(bounding) * 1.02, filled from the bottom, jittered in the slack."""
    pitch = 2.0 * bounding.max() * 1.02
    lo, hi = np.array(region.lower), np.array(region.upper)
    n_axis = np.floor((hi - lo) / pitch).astype(int)
    capacity = int(np.prod(n_axis))
    if n_axis.min() < 1 or capacity < len(bounding):
        raise CaseError(
            f"{src}: grains.count: {len(bounding)} grains do not fit a lattice of pitch {pitch:.4g} m in the region "
            f"{region.lower}..{region.upper} (room for {max(capacity, 0)})"
        )
    ii, jj, kk = np.meshgrid(*(np.arange(n) for n in n_axis), indexing="ij")
    order = np.lexsort((ii.ravel(), jj.ravel(), kk.ravel()))
    cells = np.stack([ii.ravel(), jj.ravel(), kk.ravel()], axis=1)[order][: len(bounding)]
    margin = (hi - lo - n_axis * pitch) / 2.0
    centres = lo + margin + (cells + 0.5) * pitch
    slack = (pitch / 2.0 - bounding)[:, None] * 0.9
    return centres + rng.uniform(-1.0, 1.0, size=centres.shape) * slack


def _random_sequential(region: Box, bounding: FloatArray, rng: np.random.Generator, src: str) -> FloatArray:
    """Random sequential insertion of non-overlapping bounding spheres (largest first)."""
    lo, hi = np.array(region.lower), np.array(region.upper)
    n = len(bounding)
    order = np.argsort(-bounding, kind="stable")
    cell = 2.0 * bounding.max()
    grid: dict[tuple[int, int, int], list[int]] = {}
    placed = np.zeros((n, 3))
    for count, body in enumerate(order):
        r = bounding[body]
        if np.any(hi - lo < 2 * r):
            raise CaseError(f"{src}: grains.region: a grain of bounding radius {r:.4g} m does not fit the region")
        for _ in range(2000):
            p = lo + r + rng.random(3) * (hi - lo - 2 * r)
            key = tuple((p // cell).astype(int))
            clash = False
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for dz in (-1, 0, 1):
                        for other in grid.get((key[0] + dx, key[1] + dy, key[2] + dz), ()):
                            if np.sum((placed[other] - p) ** 2) < (bounding[other] + r) ** 2:
                                clash = True
                                break
                        if clash:
                            break
                    if clash:
                        break
                if clash:
                    break
            if not clash:
                placed[body] = p
                grid.setdefault(key, []).append(int(body))
                break
        else:
            raise CaseError(
                f"{src}: grains.count: could not place {n} grains without overlap in the region "
                f"{region.lower}..{region.upper} (placed {count}); enlarge grains.region or use fewer grains"
            )
    return placed


def _check_inside(
    case: Case, grains: list[Grain], index: npt.NDArray[np.int64], position: FloatArray, quaternion: FloatArray,
    slack: float = 0.0,
) -> None:
    """Refuse a body with a sphere outside the domain (by more than ``slack`` of its radius)."""
    lo, hi = np.array(case.domain.lower), np.array(case.domain.upper)
    periodic = np.array(case.boundaries.periodic)
    for body, (k, p, q) in enumerate(zip(index, position, quaternion, strict=True)):
        spheres = grains[k].spheres_body
        world = p + spheres.centres @ rotation_matrix(q).T
        r = spheres.radii[:, None] * (1.0 - slack)
        outside = ((world - r < lo - 1e-12) | (world + r > hi + 1e-12)) & ~periodic
        if outside.any():
            raise CaseError(
                f"{case.source_path}: grains.bodies[{body}].position: body {body} at {p.tolist()} has spheres "
                f"outside the domain {case.domain.lower}..{case.domain.upper}"
            )


def rotation_matrix(q: npt.ArrayLike) -> FloatArray:
    """Body-to-world rotation matrix of a unit quaternion (scalar first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
