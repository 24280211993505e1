"""Boundary conditions of the native fluid: ghost layers and boundary-face velocities.

Types per box face (``case.boundaries``): ``no_slip`` and ``free_slip`` walls, ``periodic``
(paired), ``inflow`` (normal velocity prescribed from a discharge, a hydrograph or a speed,
water below ``depth``), ``outflow`` (zero normal gradient; with no open face the outflow is
shifted so that the net volume flux through the box is zero) and ``atmosphere`` (open top:
pressure zero on the face, zero-gradient tangential velocity, the normal velocity follows the
pressure).

Ghost rules (two layers, ``fluid_kernels.G``), by the mirror cell/face ``m`` inside:

============ ===================== =================== ==================
type         normal velocity       tangential velocity cell scalar
============ ===================== =================== ==================
no_slip      0 on face, ghost -m   ghost -m            ghost m
free_slip    0 on face, ghost -m   ghost m             ghost m
wall func.   0 on face, ghost -m   ghost m (+ stress)  ghost m
periodic     wrap                  wrap                wrap
inflow       prescribed, ghost = f ghost -m            ghost m (alpha: inlet)
outflow      extrapolated, ghost=f ghost m             ghost m
atmosphere   computed, ghost = f   ghost m             ghost m (P: -m)
============ ===================== =================== ==================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from coupler.errors import CaseError
from coupler.native.fluid_kernels import G, gather_ghosted
from coupler.native.grid import Grid

__all__ = [
    "BOUNDARY_TYPES",
    "SIDES",
    "FluidBoundary",
    "FluidBoundaries",
    "pad_cells",
    "pad_faces",
]

FloatArray = npt.NDArray[np.float64]
SIDES = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")
BOUNDARY_TYPES = ("no_slip", "free_slip", "periodic", "inflow", "outflow", "atmosphere")


@dataclass(frozen=True)
class FluidBoundary:
    """One face of the box for the fluid.

    Parameters
    ----------
    type : str
        One of :data:`BOUNDARY_TYPES`.
    velocity : float or None
        Inflow speed into the box (m/s).
    discharge : callable or None
        Inflow discharge ``Q(t)`` (m3/s) through the water part of the face.
    depth : float or None
        Water depth at the inlet (m) above ``base``; None: the whole face is inflow.
    base : float
        Elevation of the inlet bottom (m).
    """

    type: str = "no_slip"
    velocity: float | None = None
    discharge: Callable[[float], float] | None = None
    depth: float | None = None
    base: float = 0.0
    wall_function: bool = False
    roughness: float = 0.0

    def __post_init__(self) -> None:
        if self.type not in BOUNDARY_TYPES:
            raise CaseError(f"boundaries: type: '{self.type}' is not one of {', '.join(BOUNDARY_TYPES)}")
        if self.type == "inflow" and (self.velocity is None) == (self.discharge is None):
            raise CaseError("boundaries: inflow needs exactly one of velocity and discharge")


@dataclass
class FluidBoundaries:
    """The six faces, by name in :data:`SIDES`."""

    sides: dict[str, FluidBoundary] = field(default_factory=lambda: {s: FluidBoundary() for s in SIDES})

    def __post_init__(self) -> None:
        for side in SIDES:
            self.sides.setdefault(side, FluidBoundary())
        for axis in range(3):
            lo, hi = self.sides[SIDES[2 * axis]], self.sides[SIDES[2 * axis + 1]]
            if (lo.type == "periodic") != (hi.type == "periodic"):
                raise CaseError(
                    f"boundaries: {SIDES[2 * axis]} and {SIDES[2 * axis + 1]} must both be periodic or neither"
                )

    @classmethod
    def from_case(cls, case: object) -> FluidBoundaries:
        """Translate ``case.boundaries`` (inflow depth measured from the bed elevation)."""
        base = case.domain.lower[2]
        if case.bed is not None and case.bed.elevation is not None:
            base = case.bed.elevation
        sides = {}
        for side in SIDES:
            b = case.boundaries.face(side)
            if b.type == "inflow":
                discharge = None
                if b.discharge is not None or b.hydrograph is not None:
                    discharge = b.discharge_at
                sides[side] = FluidBoundary("inflow", b.velocity, discharge, b.depth, base)
            else:
                sides[side] = FluidBoundary(b.type, wall_function=b.wall_function, roughness=b.roughness)
        return cls(sides)

    @classmethod
    def uniform(cls, kind: str, **overrides: str) -> FluidBoundaries:
        """All faces of type ``kind`` except the ``side=type`` overrides."""
        sides = {s: FluidBoundary(overrides.get(s, kind)) for s in SIDES}
        return cls(sides)

    def side(self, axis: int, upper: bool) -> FluidBoundary:
        return self.sides[SIDES[2 * axis + int(upper)]]

    @property
    def periodic(self) -> tuple[bool, bool, bool]:
        return tuple(self.sides[SIDES[2 * a]].type == "periodic" for a in range(3))

    @property
    def pressure_dirichlet(self) -> tuple[bool, ...]:
        """Faces where phi = 0 (the open atmosphere)."""
        return tuple(self.sides[s].type == "atmosphere" for s in SIDES)

    # --- boundary-face velocities -------------------------------------------------------

    def inflow_face_velocity(self, grid: Grid, axis: int, upper: bool, t: float) -> FloatArray:
        """Normal velocity (m/s, signed along the axis) on the inflow face ``axis``/``upper``."""
        b = self.side(axis, upper)
        shape = [grid.shape[a] for a in range(3) if a != axis]
        other = [a for a in range(3) if a != axis]
        # water fraction of each face cell from the inlet depth
        if b.depth is not None and axis != 2:
            z_lo = grid.faces(2)[:-1]
            level = b.base + b.depth
            wet_z = np.clip((level - z_lo) / grid.spacing[2], 0.0, 1.0)
            wet = np.broadcast_to(wet_z[None, :], shape) if other == [1, 2] else np.broadcast_to(wet_z[None, :], shape)
        else:
            wet = np.ones(shape)
        face_area = grid.spacing[other[0]] * grid.spacing[other[1]]
        if b.velocity is not None:
            speed = b.velocity
        else:
            area = float(np.sum(wet)) * face_area
            if area <= 0.0:
                raise CaseError(f"boundaries: {SIDES[2 * axis + int(upper)]}: depth: the inlet has no wet cells")
            speed = float(b.discharge(t)) / area
        sign = -1.0 if upper else 1.0
        return sign * speed * wet

    def inflow_alpha(self, grid: Grid, axis: int, upper: bool) -> FloatArray:
        """Water fraction of the ghost cells beyond an inflow face (shape of a face slab)."""
        b = self.side(axis, upper)
        shape = [grid.shape[a] for a in range(3) if a != axis]
        if b.depth is None or axis == 2:
            return np.ones(shape)
        z_lo = grid.faces(2)[:-1]
        wet_z = np.clip((b.base + b.depth - z_lo) / grid.spacing[2], 0.0, 1.0)
        return np.broadcast_to(wet_z[None, :], shape).copy()

    def apply_to_velocity(
        self, grid: Grid, u_fcc: FloatArray, v_cfc: FloatArray, w_ccf: FloatArray, t: float
    ) -> None:
        """Set the boundary-face normal velocities in place (walls, inflow, outflow, periodic)."""
        arrays = (u_fcc, v_cfc, w_ccf)
        has_open = any(self.pressure_dirichlet)
        outflow_faces = []
        for axis, arr in enumerate(arrays):
            n = grid.shape[axis]
            for upper in (False, True):
                b = self.side(axis, upper)
                face = [slice(None)] * 3
                face[axis] = n if upper else 0
                face = tuple(face)
                inner = [slice(None)] * 3
                inner[axis] = n - 1 if upper else 1
                inner = tuple(inner)
                if b.type in ("no_slip", "free_slip"):
                    arr[face] = 0.0
                elif b.type == "periodic" and upper:
                    first = [slice(None)] * 3
                    first[axis] = 0
                    arr[face] = arr[tuple(first)]
                elif b.type == "inflow":
                    arr[face] = self.inflow_face_velocity(grid, axis, upper, t)
                elif b.type == "outflow":
                    value = arr[inner]
                    # never let an outflow face draw fluid in
                    arr[face] = np.maximum(value, 0.0) if upper else np.minimum(value, 0.0)
                    outflow_faces.append((axis, upper, face))
        if outflow_faces and not has_open:
            net = self.net_inflow(grid, u_fcc, v_cfc, w_ccf)
            area = 0.0
            for axis, _, _ in outflow_faces:
                other = [a for a in range(3) if a != axis]
                area += grid.shape[other[0]] * grid.shape[other[1]] * grid.spacing[other[0]] * grid.spacing[other[1]]
            shift = net / area
            for axis, upper, face in outflow_faces:
                arrays[axis][face] += shift if upper else -shift

    def net_inflow(self, grid: Grid, u_fcc: FloatArray, v_cfc: FloatArray, w_ccf: FloatArray) -> float:
        """Volume flux into the box through its faces (m3/s); periodic faces cancel."""
        total = 0.0
        for axis, arr in enumerate((u_fcc, v_cfc, w_ccf)):
            if grid.periodic[axis]:
                continue
            other = [a for a in range(3) if a != axis]
            area = grid.spacing[other[0]] * grid.spacing[other[1]]
            n = grid.shape[axis]
            total += area * (float(np.sum(np.take(arr, 0, axis=axis))) - float(np.sum(np.take(arr, n, axis=axis))))
        return total


def _axis_map(n_cells: int, normal: bool, lo: str, hi: str, negate_atmosphere: bool):
    """Source index and sign of every padded entry along one axis.

    Ghost values along each axis are ``sign * value[source]``; applied axis after axis (as a
    product of signs and a gather), corners come out as if the ghosts were filled in turn.
    """
    n = n_cells + 1 if normal else n_cells
    source = np.empty(n + 2 * G, dtype=np.int64)
    sign = np.ones(n + 2 * G)
    source[G : G + n] = np.arange(n)
    for layer in (1, 2):
        for upper, kind in ((False, lo), (True, hi)):
            dst = G + n - 1 + layer if upper else G - layer
            if normal:
                if kind == "periodic":
                    src = layer if upper else n_cells - layer
                elif kind in ("no_slip", "free_slip"):
                    src = n_cells - layer if upper else layer
                    sign[dst] = -1.0
                else:
                    src = n_cells if upper else 0
            else:
                if kind == "periodic":
                    src = layer - 1 if upper else n_cells - layer
                else:
                    src = n_cells - layer if upper else layer - 1
                    if kind in ("no_slip", "inflow") and negate_atmosphere is None:
                        sign[dst] = -1.0
                    if negate_atmosphere and kind == "atmosphere":
                        sign[dst] = -1.0
            if kind == "periodic":
                src %= n_cells
            source[dst] = min(max(src, 0), n - 1)
    return source, sign


def _ghost_map(grid: Grid, boundaries: FluidBoundaries, location: str):
    """Cached gather indices and signs per axis for ``location`` in
    {"u", "v", "w", "scalar", "pressure"}: ``(index0, index1, index2, sign0, sign1, sign2)``."""
    cache = boundaries.__dict__.setdefault("_ghost_maps", {})
    key = (grid.shape, location)
    if key not in cache:
        maps = []
        for axis in range(3):
            lo = boundaries.side(axis, False).type
            hi = boundaries.side(axis, True).type
            if location in ("u", "v", "w"):
                # a wall-function wall: the log-law stress replaces the resolved one (free-slip ghosts)
                lo = "free_slip" if boundaries.side(axis, False).wall_function else lo
                hi = "free_slip" if boundaries.side(axis, True).wall_function else hi
                normal = "uvw".index(location) == axis
                maps.append(_axis_map(grid.shape[axis], normal, lo, hi, None))
            else:
                maps.append(_axis_map(grid.shape[axis], False, lo, hi, location == "pressure"))
        cache[key] = tuple(np.ascontiguousarray(m[0], dtype=np.int64) for m in maps) + \
            tuple(np.ascontiguousarray(m[1], dtype=np.float64) for m in maps)
    return cache[key]


def _gather(arr: FloatArray, maps) -> FloatArray:
    """The padded copy of ``arr`` through the cached ghost map (one numba pass)."""
    index0, index1, index2 = maps[:3]
    out = np.empty((index0.size, index1.size, index2.size), dtype=np.result_type(arr.dtype, np.float64))
    return gather_ghosted(np.ascontiguousarray(arr), *maps, out)


def pad_faces(arr: FloatArray, normal_axis: int, grid: Grid, boundaries: FluidBoundaries) -> FloatArray:
    """Face velocity with two ghost layers per side (see the module table)."""
    return _gather(arr, _ghost_map(grid, boundaries, "uvw"[normal_axis]))


def pad_cells(
    arr: FloatArray,
    grid: Grid,
    boundaries: FluidBoundaries,
    dirichlet_negate: bool = False,
    inflow_values: dict[tuple[int, bool], FloatArray] | None = None,
) -> FloatArray:
    """Cell field with two ghost layers per side: wrap on periodic axes, mirror elsewhere.

    Parameters
    ----------
    dirichlet_negate : bool
        Ghosts beyond an atmosphere face are ``-m`` (zero on the face): for the pressure.
    inflow_values : dict or None
        Ghost values beyond inflow faces, keyed by ``(axis, upper)``: the inlet water fraction.
    """
    padded = _gather(arr, _ghost_map(grid, boundaries, "pressure" if dirichlet_negate else "scalar"))
    if inflow_values:
        for (axis, upper), values in inflow_values.items():
            n = grid.shape[axis]
            for layer in (1, 2):
                dst = [slice(G, -G)] * 3
                dst[axis] = G + n - 1 + layer if upper else G - layer
                padded[tuple(dst)] = values
    return padded
