"""The case's box grid as an OpenFOAM mesh: ``blockMeshDict``, cell and face geometry.

One hexahedral block with ``domain.shape`` cells and uniform grading, so the cells are
exactly the native solver's cells. blockMesh numbers the cells with x fastest, then y, then
z (``cell = i + nx (j + ny k)``): :meth:`BoxGrid.to_foam_order` and
:meth:`BoxGrid.from_foam_order` convert between that flat order and (nx, ny, nz) arrays.
The six boundary patches are named after the case's faces (``x_min`` ... ``z_max``); a
periodic pair becomes two ``cyclic`` patches that name each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.case import Case, Domain
from coupler.errors import CaseError
from coupler.foam.dictionary import FoamFile

__all__ = ["FACES", "BoxGrid", "block_mesh_dict", "patch_type"]

#: Case faces, in the order of the patches in the mesh.
FACES: tuple[str, ...] = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")

# blockMesh vertex numbering of the box (0..3 at z_min counter-clockwise, 4..7 above them)
_CORNERS = ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1))
# each face's vertices, ordered so that the right-hand normal points out of the block
_FACE_VERTICES = {
    "x_min": (0, 4, 7, 3),
    "x_max": (1, 2, 6, 5),
    "y_min": (0, 1, 5, 4),
    "y_max": (3, 7, 6, 2),
    "z_min": (0, 3, 2, 1),
    "z_max": (4, 5, 6, 7),
}
_OPPOSITE = {"x_min": "x_max", "x_max": "x_min", "y_min": "y_max", "y_max": "y_min",
             "z_min": "z_max", "z_max": "z_min"}
_PATCH_TYPES = {"no_slip": "wall", "free_slip": "wall", "inflow": "patch", "outflow": "patch",
                "atmosphere": "patch", "periodic": "cyclic"}


def patch_type(boundary_type: str) -> str:
    """OpenFOAM patch type (``wall``, ``patch``, ``cyclic``) of a case boundary type."""
    try:
        return _PATCH_TYPES[boundary_type]
    except KeyError:
        raise CaseError(f"boundary type {boundary_type!r} unknown; valid: {sorted(_PATCH_TYPES)}") from None


@dataclass(frozen=True)
class BoxGrid:
    """A uniform box grid in OpenFOAM's cell numbering.

    Parameters
    ----------
    lower, upper
        Opposite corners of the box (m).
    shape
        Number of cells along x, y, z.
    """

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]
    shape: tuple[int, int, int]

    @classmethod
    def from_domain(cls, domain: Domain) -> BoxGrid:
        return cls(tuple(map(float, domain.lower)), tuple(map(float, domain.upper)),  # type: ignore[arg-type]
                   tuple(domain.shape))  # type: ignore[arg-type]

    @property
    def n_cells(self) -> int:
        nx, ny, nz = self.shape
        return nx * ny * nz

    @property
    def spacing(self) -> npt.NDArray[np.float64]:
        """Cell size along each axis (m)."""
        return (np.asarray(self.upper) - np.asarray(self.lower)) / np.asarray(self.shape)

    @property
    def cell_volume(self) -> float:
        """Volume of one cell (m3)."""
        return float(np.prod(self.spacing))

    def axis_centres(self, axis: int) -> npt.NDArray[np.float64]:
        """Cell-centre coordinates (m) along one axis, ascending."""
        return self.lower[axis] + (np.arange(self.shape[axis]) + 0.5) * self.spacing[axis]

    def axis_edges(self, axis: int) -> npt.NDArray[np.float64]:
        """Cell-face coordinates (m) along one axis (shape[axis] + 1 of them)."""
        return np.linspace(self.lower[axis], self.upper[axis], self.shape[axis] + 1)

    def to_foam_order(self, values: npt.NDArray[Any]) -> npt.NDArray[Any]:
        """(nx, ny, nz[, k]) array -> OpenFOAM's flat cell order (n_cells[, k])."""
        arr = np.asarray(values)
        if arr.shape[:3] != self.shape:
            raise CaseError(f"grid array has shape {arr.shape[:3]}, the mesh has {self.shape} cells")
        return arr.reshape((self.n_cells, *arr.shape[3:]), order="F") if arr.ndim == 3 else (
            np.stack([arr[..., c].reshape(self.n_cells, order="F") for c in range(arr.shape[3])], axis=1))

    def from_foam_order(self, values: npt.NDArray[Any]) -> npt.NDArray[Any]:
        """OpenFOAM flat cell values (n_cells[, k]) -> (nx, ny, nz[, k]) array."""
        arr = np.asarray(values)
        if arr.shape[0] != self.n_cells:
            raise CaseError(f"{arr.shape[0]} cell values for a mesh of {self.n_cells} cells")
        if arr.ndim == 1:
            return arr.reshape(self.shape, order="F")
        return np.stack([arr[:, c].reshape(self.shape, order="F") for c in range(arr.shape[1])], axis=-1)

    def cell_centres(self) -> npt.NDArray[np.float64]:
        """Cell centres (n_cells, 3) in OpenFOAM order (m)."""
        x, y, z = np.meshgrid(self.axis_centres(0), self.axis_centres(1), self.axis_centres(2), indexing="ij")
        return np.stack([self.to_foam_order(x), self.to_foam_order(y), self.to_foam_order(z)], axis=1)

    def _face_axes(self, face: str) -> tuple[int, int, int]:
        """(normal axis, outer loop axis, inner loop axis) of a patch's faces in blockMesh order."""
        return {"x": (0, 2, 1), "y": (1, 0, 2), "z": (2, 0, 1)}[face[0]]

    def face_count(self, face: str) -> int:
        normal, a, b = self._face_axes(face)
        return self.shape[a] * self.shape[b]

    def face_centres(self, face: str) -> npt.NDArray[np.float64]:
        """Face centres (n_faces, 3) of a patch in blockMesh's face order (m).

        blockMesh walks x faces with z outer and y inner, y faces with x outer and z inner,
        z faces with x outer and y inner (checked against OpenFOAM's own face centres in
        tests/integration/test_foam_io.py).
        """
        if face not in _FACE_VERTICES:
            raise CaseError(f"face {face!r} unknown; valid: {list(FACES)}")
        normal, outer, inner = self._face_axes(face)
        co, ci = np.meshgrid(self.axis_centres(outer), self.axis_centres(inner), indexing="ij")
        out = np.empty((co.size, 3))
        out[:, outer] = co.ravel()
        out[:, inner] = ci.ravel()
        out[:, normal] = self.lower[normal] if face.endswith("min") else self.upper[normal]
        return out

    def face_cells(self, face: str) -> npt.NDArray[np.int64]:
        """Index (OpenFOAM order) of the cell next to each face of a patch, in face order."""
        centres = self.face_centres(face) + 0.5 * self.spacing * self.inward_normal(face)
        ijk = np.floor((centres - np.asarray(self.lower)) / self.spacing).astype(np.int64)
        ijk = np.clip(ijk, 0, np.asarray(self.shape) - 1)
        nx, ny, _ = self.shape
        return ijk[:, 0] + nx * (ijk[:, 1] + ny * ijk[:, 2])

    def face_area(self, face: str) -> float:
        """Area of one face of a patch (m2)."""
        normal, a, b = self._face_axes(face)
        return float(self.spacing[a] * self.spacing[b])

    def inward_normal(self, face: str) -> npt.NDArray[np.float64]:
        """Unit normal of a patch pointing into the domain."""
        n = np.zeros(3)
        n[self._face_axes(face)[0]] = 1.0 if face.endswith("min") else -1.0
        return n


def block_mesh_dict(case: Case) -> FoamFile:
    """``system/blockMeshDict`` for the case's domain and boundaries.

    Parameters
    ----------
    case
        The case; ``domain`` gives the box and cell counts, ``boundaries`` the patch types.

    Returns
    -------
    FoamFile
        One hex block, ``convertToMeters 1``, six patches named after the case's faces.
    """
    grid = BoxGrid.from_domain(case.domain)
    lo, hi = grid.lower, grid.upper
    vertices = [[hi[a] if corner[a] else lo[a] for a in range(3)] for corner in _CORNERS]
    boundary: list[Any] = []
    for face in FACES:
        kind = case.boundaries.face(face).type
        entry: dict[str, Any] = {"type": patch_type(kind)}
        if kind == "periodic":
            entry["neighbourPatch"] = _OPPOSITE[face]
        entry["faces"] = [list(_FACE_VERTICES[face])]
        boundary.append((face, entry))
    body: dict[str, Any] = {
        "convertToMeters": 1,
        "vertices": vertices,
        "blocks": [("hex", list(range(8)), list(grid.shape), "simpleGrading", [1, 1, 1])],
        "edges": [],
        "boundary": boundary,
        "mergePatchPairs": [],
    }
    header = {"version": "2.0", "format": "ascii", "class": "dictionary", "object": "blockMeshDict"}
    return FoamFile(header, body)
