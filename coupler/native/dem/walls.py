"""Wall planes, exit faces and periodic axes of a DEM scene, from a case's boundaries and bed.

``no_slip``, ``free_slip`` and ``inflow`` faces are wall planes; ``periodic`` pairs wrap;
``outflow`` faces and the open top (``atmosphere``) let bodies leave: a body whose
centre of mass crosses such a face gets its exit time and is frozen. A flat bed is a
wall plane at ``bed.elevation``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = ["Walls", "walls_from_case", "FACES"]

FACES = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")


@dataclass
class Walls:
    """Planes ``(x - point) . normal >= 0`` is inside; exits and periodic axes.

    Attributes
    ----------
    point, normal : (W, 3) float64
        A point (m) and the inward unit normal of each wall.
    friction : (W,) float64
        Coulomb coefficient of each wall.
    names : list of str
    exit_axis, exit_side : (E,) int64
        Axis (0, 1, 2) and side (+1 upper face, -1 lower face) of each exit face.
    exit_coordinate : (E,) float64, m
    periodic : (3,) bool
    """

    point: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    normal: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    friction: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    names: list[str] = field(default_factory=list)
    exit_axis: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    exit_side: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    exit_coordinate: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    periodic: npt.NDArray[np.bool_] = field(default_factory=lambda: np.zeros(3, np.bool_))

    def add_plane(self, name: str, point: npt.ArrayLike, normal: npt.ArrayLike, friction: float) -> None:
        """Append a wall plane (normal normalised, pointing into the domain)."""
        n = np.asarray(normal, dtype=np.float64)
        n = n / np.linalg.norm(n)
        self.point = np.vstack([self.point, np.asarray(point, dtype=np.float64)[None]])
        self.normal = np.vstack([self.normal, n[None]])
        self.friction = np.append(self.friction, float(friction))
        self.names.append(name)

    def add_exit(self, axis: int, side: int, coordinate: float) -> None:
        self.exit_axis = np.append(self.exit_axis, np.int64(axis))
        self.exit_side = np.append(self.exit_side, np.int64(side))
        self.exit_coordinate = np.append(self.exit_coordinate, float(coordinate))


def walls_from_case(case) -> Walls:  # noqa: ANN001 - coupler.case.Case
    """The walls, exits and periodic axes of a case (see module docstring)."""
    walls = Walls()
    lower = np.asarray(case.domain.lower, dtype=np.float64)
    upper = np.asarray(case.domain.upper, dtype=np.float64)
    mu = case.contact.mu_wall
    bed = case.bed
    bed_plane = None
    if bed is not None and bed.type == "flat":
        bed_plane = lower[2] if bed.elevation is None else bed.elevation
    for name in FACES:
        axis = "xyz".index(name[0])
        side = 1 if name.endswith("max") else -1
        boundary = case.boundaries.face(name)
        coord = upper[axis] if side > 0 else lower[axis]
        if boundary.type == "periodic":
            walls.periodic[axis] = True
        elif boundary.is_wall:
            if name == "z_min" and bed_plane is not None and bed_plane > coord:
                continue  # the bed plane replaces the bottom
            point = lower.copy() if side < 0 else upper.copy()
            normal = np.zeros(3)
            normal[axis] = -side
            walls.add_plane(name, point, normal, mu)
        else:  # outflow or atmosphere
            walls.add_exit(axis, side, coord)
    if bed_plane is not None and (bed_plane > lower[2] or not case.boundaries.z_min.is_wall):
        walls.add_plane("bed", (lower[0], lower[1], bed_plane), (0.0, 0.0, 1.0), mu)
    return walls
