"""Cheap safety checks shared by every engine: finite state and the memory a case needs.

``check_finite`` is what a run loop calls at output times: a NaN or an infinity in the
state ends the run with one line naming the quantity, the time and the step, so that no
run ends "ok" with non-finite results (everything written before stays on disk).

``estimate_memory`` sizes a case before anything is allocated (cells x fields, spheres
with their neighbour lists and contact histories) so that ``coupler validate`` and
``coupler run`` refuse a case that cannot fit this machine in well under a second, with
both numbers.

``check_fixed_dt`` refuses a fixed ``time.dt`` above the stable step that the physics of the
case allows from the start: ``time.cfl`` times the smallest of the advective limit for the
fastest speed the scene is given or makes (initial velocity, inflow, the free-fall speed
``sqrt(2 g h)`` of the water column), the viscous, gravity and capillary limits, as the native
fluid's ``stable_dt`` rule. It runs before the run folder exists, for every fluid engine.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.errors import CaseError, CouplerError
from coupler.signals import raise_pending

__all__ = [
    "NonFiniteStateError",
    "check_finite",
    "MemoryEstimate",
    "check_fixed_dt",
    "fixed_dt_limit",
    "speed_scale",
    "estimate_memory",
    "memory_limit",
    "check_memory",
    "format_bytes",
    "BYTES_PER_CELL",
    "BYTES_PER_SPHERE",
    "BYTES_PER_BODY",
    "MAX_SPHERES_PER_CLUMP",
]

#: Peak bytes per fluid cell by fluid engine. Native: measured peak RSS of a free-surface dam break
#: (517 B/cell at 2.5e5 cells, multigrid) plus a margin for the coupled run's face solid fractions;
#: OpenFOAM: interFoam's usual 1 GB per million cells plus the exchange buffers.
BYTES_PER_CELL = {"native": 800.0, "openfoam": 1500.0}
#: Bytes per DEM sphere: pose-derived centres, radii, predictors, displacements, the Verlet half
#: list (about 16 neighbours with index and tangential history) and the sort keys.
BYTES_PER_SPHERE = 1024.0
#: Bytes per rigid body: pose, momenta, inertia, forces, output rows.
BYTES_PER_BODY = 512.0
#: Most spheres in one generated clump (``Grain.from_axes`` builds 5-30).
MAX_SPHERES_PER_CLUMP = 30
#: Porosity used to turn ``grains.packing_height`` into a grain count (as the placement does).
_POROSITY = 0.4


class NonFiniteStateError(CouplerError):
    """A run's state holds NaN or infinity (a blow-up); what was written before is kept."""


def check_finite(name: str, array: npt.ArrayLike, time: float, step: int) -> None:
    """Raise one line if ``array`` holds a NaN or an infinity.

    Parameters
    ----------
    name : str
        The quantity, as the user knows it (``"grain velocity"``, ``"fluid pressure"``).
    array : array_like
        The state to check (any shape; checked in one vectorised pass).
    time : float
        Simulated time (s) of the state.
    step : int
        Step count of the state.

    Raises
    ------
    NonFiniteStateError
        ``non-finite grain velocity at t = 0.012 s (step 480): 6 of 6 values are NaN or inf
        (first at index (0, 0))``.
    """
    raise_pending()
    values = np.asarray(array)
    if values.size == 0 or values.dtype.kind not in "fc":
        return
    finite = np.isfinite(values)
    if finite.all():
        return
    bad = int(values.size - np.count_nonzero(finite))
    first = tuple(int(i) for i in np.unravel_index(int(np.argmin(finite.ravel())), values.shape))
    raise NonFiniteStateError(
        f"non-finite {name} at t = {time:.6g} s (step {step}): {bad} of {values.size} values are NaN or inf "
        f"(first at index {first}); the frames written before are kept"
    )


@dataclass(frozen=True)
class MemoryEstimate:
    """What a case needs before it runs: counts and bytes."""

    cells: int
    spheres: int
    bodies: int
    bytes: float

    @property
    def dominant_key(self) -> str:
        """The case key that drives the estimate (named in a refusal)."""
        return "domain.cell_size" if self.cells * 800.0 >= self.spheres * BYTES_PER_SPHERE else "grains.count"


def _spheres_per_clump(spec: Any) -> int:
    if spec.shape == "sphere":
        return 1
    if spec.shape == "spheres":
        return len(spec.spheres or ())
    return MAX_SPHERES_PER_CLUMP


def _initial_count(case: Any) -> int:
    """Bodies of the earlier run a case starts from (``grains.initial``); 0 if it cannot be read here."""
    from pathlib import Path

    import h5py

    run = Path(case.grains.initial.run)
    if not run.is_absolute() and case.source_path not in ("", "<string>"):
        run = Path(case.source_path).parent / run
    path = run / "results.h5" if run.is_dir() else run
    try:
        with h5py.File(path, "r", libver="latest", swmr=True) as f:
            return int(f["bodies/diameter"].shape[0])
    except (OSError, KeyError, ValueError):
        return 0


def _grain_count(case: Any) -> int:
    grains = case.grains
    if getattr(grains, "initial", None) is not None:
        return _initial_count(case)
    if grains.placement == "explicit":
        return len(grains.bodies)
    if grains.count is not None:
        return int(grains.count)
    # packing_height: grains of the smallest class filling the footprint to that height.
    region = grains.region
    lower = region.lower if region is not None else case.domain.lower
    upper = region.upper if region is not None else case.domain.upper
    area = abs(upper[0] - lower[0]) * abs(upper[1] - lower[1])
    d_min = min(c.diameter for c in grains.classes)
    volume = math.pi / 6.0 * d_min**3
    return int(math.ceil(area * grains.packing_height * (1.0 - _POROSITY) / volume))


def _bed_spheres(case: Any) -> int:
    bed = case.bed
    if bed is None or bed.type != "grains" or bed.grain_diameter is None:
        return 0
    nx, ny = (case.domain.size[a] / bed.grain_diameter for a in range(2))
    return int(math.ceil((nx + 1) * (ny + 1) * 1.2)) * int(bed.layers)


def estimate_memory(case: Any) -> MemoryEstimate:
    """Peak memory (bytes) a case needs, from counts only (nothing is allocated).

    Notes
    -----
    bytes = cells B_cell(engine) + spheres B_sphere + bodies B_body, with the fluid term only
    when the case has a fluid; a clump of a generated shape counts as the largest clump
    (``MAX_SPHERES_PER_CLUMP`` spheres), so the estimate is an upper bound for grains.
    """
    nx, ny, nz = case.domain.shape
    cells = int(nx) * int(ny) * int(nz)
    fluid_bytes = 0.0
    if case.fluid is not None:
        fluid_bytes = float(cells) * BYTES_PER_CELL.get(case.coupling.fluid_engine, BYTES_PER_CELL["native"])
    bodies = spheres = 0
    if case.grains is not None:
        bodies = _grain_count(case)
        per_clump = max(_spheres_per_clump(c) for c in case.grains.classes)
        spheres = bodies * per_clump
    spheres += _bed_spheres(case)
    total = fluid_bytes + spheres * BYTES_PER_SPHERE + bodies * BYTES_PER_BODY
    return MemoryEstimate(cells=cells, spheres=spheres, bodies=bodies, bytes=total)


def _parse_bytes(text: str) -> float:
    text = text.strip().upper().removesuffix("B")
    scale = {"K": 2.0**10, "M": 2.0**20, "G": 2.0**30, "T": 2.0**40}
    if text and text[-1] in scale:
        return float(text[:-1]) * scale[text[-1]]
    return float(text)


def memory_limit() -> float:
    """Bytes a case may need on this machine: ``COUPLER_MEMORY_LIMIT`` (e.g. ``64G``) or 90 % of RAM."""
    override = os.environ.get("COUPLER_MEMORY_LIMIT")
    if override:
        try:
            return _parse_bytes(override)
        except ValueError:
            raise CouplerError(f"COUPLER_MEMORY_LIMIT: '{override}' is not a size (e.g. 64G or 68719476736)") from None
    try:
        return 0.9 * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError):
        return math.inf


def format_bytes(n: float) -> str:
    """``1.5 GB`` style (powers of 1024)."""
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1024.0 or unit == "PB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{n:.0f} B"
        n /= 1024.0
    return f"{n:.3g} PB"


def check_memory(case: Any, estimate: MemoryEstimate | None = None) -> MemoryEstimate:
    """Refuse a case whose estimate exceeds :func:`memory_limit` (one line, both numbers)."""
    est = estimate_memory(case) if estimate is None else estimate
    limit = memory_limit()
    if est.bytes > limit:
        raise CaseError(
            f"{case.source_path}: {est.dominant_key}: the case needs about {format_bytes(est.bytes)} "
            f"({est.cells:.4g} cells, {est.spheres:.4g} spheres) but this machine allows {format_bytes(limit)} "
            "(COUPLER_MEMORY_LIMIT overrides)"
        )
    return est


def speed_scale(case: Any) -> tuple[float, str]:
    """Fastest speed (m/s) the scene starts with or makes, and what it is.

    The largest of: the initial velocity, the free-fall speed ``sqrt(2 |g| h)`` of the deepest
    water column (free surface: ``fluid.water_depth`` or the height of ``fluid.water_region``),
    each inflow's speed (``velocity``, or the largest discharge over its wet face: the whole
    face, or width x ``depth`` with a free surface); at least 1 mm/s.
    """
    from coupler.case import FACES

    fluid = case.fluid
    speeds = [(float(np.linalg.norm(fluid.initial_velocity)), "the initial velocity")]
    g = float(np.linalg.norm(case.domain.gravity))
    depth = max([fluid.water_depth or 0.0]
                + [(fluid.water_region.upper[2] - fluid.water_region.lower[2]) if fluid.water_region else 0.0])
    if fluid.free_surface and depth > 0:
        speeds.append((math.sqrt(2.0 * g * depth), f"free fall of the {depth:.3g} m water column"))
    for face in FACES:
        b = case.boundaries.face(face)
        if b.type != "inflow":
            continue
        if b.velocity is not None:
            speeds.append((float(b.velocity), f"the {face} inflow"))
            continue
        normal = "xyz".index(face[0])
        sizes = [case.domain.size[a] for a in range(3) if a != normal]
        area = sizes[0] * sizes[1]
        if b.depth is not None and fluid.free_surface:
            area = area / case.domain.size[2] * b.depth  # side face: width x depth
        q = max(row[1] for row in b.hydrograph) if b.hydrograph else float(b.discharge or 0.0)
        speeds.append((q / area, f"the {face} inflow"))
    speed, what = max(speeds, key=lambda item: item[0])
    return (speed, what) if speed >= 1e-3 else (1e-3, "the 1 mm/s floor")


def fixed_dt_limit(case: Any) -> tuple[float, str]:
    """The largest stable fixed step (s) the physics allows from the start, and which limit binds.

    ``time.cfl`` times the smallest of: the advective limit ``h_min / speed`` (:func:`speed_scale`;
    a Courant number ``dt speed / h_min`` of ``time.cfl``), the viscous ``1 / (2 nu_max sum 1/h^2)``
    (the larger phase viscosity with a free surface), the gravity ``sqrt(h_min / |g|)`` and the
    capillary ``sqrt((rho_w + rho_a) h^3 / (4 pi sigma))`` limits, as
    :meth:`coupler.native.fluid.FluidModel.stable_dt`.
    """
    fluid = case.fluid
    shape = np.asarray(case.domain.shape)
    spacing = np.asarray(case.domain.size, dtype=float) / shape
    active = [a for a in range(3) if shape[a] > 1] or [0, 1, 2]
    h_min = float(min(spacing[a] for a in active))
    speed, what = speed_scale(case)
    limits = [(h_min / speed, f"advective limit for {speed:.3g} m/s ({what}) on {h_min:.3g} m cells")]
    nu = float(case.fluids.water.viscosity)
    if fluid.free_surface:
        nu = max(nu, float(case.fluids.air.viscosity))
    viscous = 1.0 / (2.0 * nu * sum(1.0 / spacing[a] ** 2 for a in active))
    limits.append((viscous, f"viscous limit for nu = {nu:.3g} m2/s"))
    g = float(np.linalg.norm(case.domain.gravity))
    if g > 0.0:
        limits.append((math.sqrt(h_min / g), f"gravity limit sqrt(h / g) on {h_min:.3g} m cells"))
    if fluid.surface_tension > 0.0:
        rho_sum = case.fluids.water.density + case.fluids.air.density
        limits.append((math.sqrt(rho_sum * h_min**3 / (4.0 * math.pi * fluid.surface_tension)), "capillary limit"))
    dt, which = min(limits, key=lambda item: item[0])
    return float(case.time.cfl) * dt, which


def check_fixed_dt(case: Any) -> None:
    """Refuse a fixed ``time.dt`` above :func:`fixed_dt_limit` (one line with the Courant number and the limit).

    Raises
    ------
    CaseError
        ``time.dt: the fixed step 0.05 s exceeds the stable limit 0.007827 s (time.cfl 0.5 x the
        advective limit for 1.6 m/s (free fall of the 0.13 m water column) on 0.025 m cells); its
        Courant number is 3.19 (limit 0.5); ...``.
    """
    if case.fluid is None or case.time.dt is None:
        return
    dt = float(case.time.dt)
    limit, which = fixed_dt_limit(case)
    if dt > limit * (1.0 + 1e-9):
        spacing = np.asarray(case.domain.size, dtype=float) / np.asarray(case.domain.shape)
        speed, _ = speed_scale(case)
        courant = dt * speed / float(np.min(spacing))
        raise CaseError(
            f"{case.source_path}: time.dt: the fixed step {dt:.4g} s exceeds the stable limit {limit:.4g} s "
            f"(time.cfl {case.time.cfl:g} x the {which}); its Courant number is {courant:.3g} "
            f"(limit {case.time.cfl:g}); lower time.dt or leave it unset (adaptive)"
        )
