"""OpenFOAM field files (``volScalarField``, ``volVectorField``, ...): read and write.

A field file holds ``dimensions``, ``internalField`` (``uniform X`` or ``nonuniform List<T>``)
and ``boundaryField`` (one sub-dictionary per patch: ``type`` and its parameters, often a
``value``). Files are written in ASCII or in binary (``arch "LSB;label=32;scalar=64"``); an
all-equal list is written ``uniform`` in both formats, as OpenFOAM itself does, and the reader
accepts either form.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.errors import CouplerError
from coupler.foam.dictionary import (
    COMPONENTS,
    Dimensions,
    FoamFile,
    Nonuniform,
    Quoted,
    Uniform,
    read_foam_file,
    write_foam_file,
)

__all__ = [
    "FIELD_KINDS",
    "DIMENSIONLESS",
    "FoamField",
    "field_kind",
    "read_field",
    "write_field",
]

#: Dimension set of a dimensionless field.
DIMENSIONLESS = Dimensions((0, 0, 0, 0, 0, 0, 0))

#: Field class -> OpenFOAM primitive type of its values.
FIELD_KINDS: dict[str, str] = {
    f"{geo}{prim}Field": kind
    for geo in ("vol", "surface", "point")
    for prim, kind in (("Scalar", "scalar"), ("Vector", "vector"), ("SymmTensor", "symmTensor"),
                       ("Tensor", "tensor"), ("SphericalTensor", "sphericalTensor"))
}


def field_kind(field_class: str) -> str:
    """OpenFOAM value type (``scalar``, ``vector``, ...) of a field class such as ``volVectorField``."""
    try:
        return FIELD_KINDS[field_class]
    except KeyError:
        raise CouplerError(f"unknown field class {field_class!r}; known: {sorted(FIELD_KINDS)}") from None


FieldValue = float | tuple[float, ...] | npt.NDArray[np.float64]


@dataclass
class FoamField:
    """One OpenFOAM field: what a ``0/U`` or ``0.5/alpha.water`` file holds.

    Parameters
    ----------
    name
        Object name (the file name), e.g. ``U``, ``p_rgh``, ``alpha.water``.
    field_class
        ``volScalarField``, ``volVectorField``, ...
    dimensions
        SI dimension set (kg m s K mol A cd exponents).
    internal
        Cell values: a number / tuple (uniform) or an array of shape (n_cells,) or (n_cells, k).
    boundary
        Patch name -> patch dictionary (``type`` and parameters). A ``value`` (or any other
        entry) may be a number, tuple, :class:`Uniform`, or an array (written ``nonuniform``).
    location
        Time folder written in the header (``"0"``).
    extra
        Other top-level entries (kept in order after ``boundaryField``).
    """

    name: str
    field_class: str
    dimensions: Dimensions
    internal: FieldValue
    boundary: dict[str, dict[str, Any]] = field(default_factory=dict)
    location: str = "0"
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return field_kind(self.field_class)

    def internal_values(self, n_cells: int) -> npt.NDArray[np.float64]:
        """Cell values as an array of shape (n_cells,) or (n_cells, k), uniform values expanded."""
        ncomp = COMPONENTS[self.kind]
        arr = np.asarray(self.internal, dtype=np.float64)
        if arr.ndim == 0 or (ncomp > 1 and arr.ndim == 1):
            shape = (n_cells,) if ncomp == 1 else (n_cells, ncomp)
            return np.broadcast_to(arr, shape).copy()
        if arr.shape[0] != n_cells:
            raise CouplerError(f"field {self.name}: {arr.shape[0]} cell values for a mesh of {n_cells} cells")
        return arr

    def patch_values(self, patch: str, n_faces: int, key: str = "value") -> npt.NDArray[np.float64]:
        """Values of ``boundaryField.<patch>.<key>`` expanded to (n_faces,) or (n_faces, k)."""
        try:
            entry = self.boundary[patch][key]
        except KeyError:
            raise CouplerError(f"field {self.name}: boundaryField.{patch}.{key} is not set") from None
        ncomp = COMPONENTS[self.kind]
        arr = np.asarray(entry.value if isinstance(entry, Uniform) else entry, dtype=np.float64)
        if arr.ndim == 0 or (ncomp > 1 and arr.ndim == 1):
            return np.broadcast_to(arr, (n_faces,) if ncomp == 1 else (n_faces, ncomp)).copy()
        return arr


def _to_foam_value(value: Any, kind: str, collapse_uniform: bool) -> Any:
    """Python value of a field entry -> Uniform / Nonuniform (others unchanged)."""
    if isinstance(value, Uniform | Nonuniform):
        return value
    ncomp = COMPONENTS[kind]
    if isinstance(value, np.ndarray):
        arr = np.asarray(value, dtype=np.int32 if kind == "label" else np.float64)
        if arr.ndim == 0 or (ncomp > 1 and arr.ndim == 1 and arr.shape[0] == ncomp and ncomp != 1):
            return Uniform(float(arr) if arr.ndim == 0 else tuple(float(v) for v in arr))
        expected = 1 if ncomp == 1 else 2
        if arr.ndim != expected or (ncomp > 1 and arr.shape[1] != ncomp):
            raise CouplerError(f"List<{kind}> values must have shape (N,{'' if ncomp == 1 else ncomp}), "
                               f"got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise CouplerError(f"List<{kind}> values hold NaN or infinity")
        if collapse_uniform and arr.shape[0] > 0 and np.all(arr == arr[0]):
            first = arr[0]
            return Uniform(float(first) if ncomp == 1 else tuple(float(v) for v in first))
        return Nonuniform(arr, kind)
    if isinstance(value, int | float) and not isinstance(value, bool):
        if ncomp != 1:
            raise CouplerError(f"a {kind} value needs {ncomp} components, got the number {value!r}")
        return Uniform(float(value))
    if isinstance(value, tuple | list) and len(value) == ncomp and ncomp > 1 and all(
        isinstance(v, int | float) for v in value
    ):
        return Uniform(tuple(float(v) for v in value))
    return value


_FIELD_VALUE_KEYS = frozenset({"value", "inletValue", "refValue", "refGradient", "gradient", "p0", "U0",
                               "uniformValue", "jump", "valueFraction", "phi0"})


def _entry_kind(key: str, kind: str) -> str:
    # a mixed condition's blending weight is a scalar whatever the field's type
    return "scalar" if key == "valueFraction" else kind


def _from_foam_value(value: Any) -> Any:
    if isinstance(value, Uniform):
        return value.value
    if isinstance(value, Nonuniform):
        return value.values
    return value


def read_field(path: str | os.PathLike[str]) -> FoamField:
    """Read an OpenFOAM field file (ASCII or binary; uniform or nonuniform values).

    Returns
    -------
    FoamField
        ``internal`` is a float / tuple for ``uniform`` and an array for ``nonuniform``; in the
        boundary dictionaries ``uniform``/``nonuniform`` entries become floats/tuples/arrays likewise.

    Raises
    ------
    CouplerError
        ``path: reason`` if the file is missing, malformed, or not a field.
    """
    p = Path(path)
    foam = read_foam_file(p)
    header = foam.header
    if not isinstance(foam.body, dict):
        raise CouplerError(f"{p}: not a field file (its body is a list)")
    body = dict(foam.body)
    field_class = str(header.get("class", ""))
    kind = FIELD_KINDS.get(field_class)
    if kind is None:
        raise CouplerError(f"{p}: FoamFile class {field_class!r} is not a field class")
    for key in ("dimensions", "internalField"):
        if key not in body:
            raise CouplerError(f"{p}: {key}: missing entry")
    dims = body.pop("dimensions")
    if not isinstance(dims, Dimensions):
        raise CouplerError(f"{p}: dimensions: expected [kg m s K mol A cd], found {dims!r}")
    internal = body.pop("internalField")
    if not isinstance(internal, Uniform | Nonuniform):
        raise CouplerError(f"{p}: internalField: expected 'uniform' or 'nonuniform', found {internal!r}")
    if isinstance(internal, Nonuniform) and internal.kind not in (None, kind):
        raise CouplerError(f"{p}: internalField: List<{internal.kind}> in a {field_class}")
    boundary_raw = body.pop("boundaryField", {})
    if not isinstance(boundary_raw, dict):
        raise CouplerError(f"{p}: boundaryField: expected a dictionary")
    boundary: dict[str, dict[str, Any]] = {}
    for patch, entries in boundary_raw.items():
        if not isinstance(entries, dict):
            raise CouplerError(f"{p}: boundaryField.{patch}: expected a dictionary")
        boundary[patch] = {k: _from_foam_value(v) for k, v in entries.items()}
    internal_value = _from_foam_value(internal)
    if isinstance(internal, Nonuniform) and internal.values.size == 0:
        ncomp = COMPONENTS[kind]
        internal_value = np.zeros((0,) if ncomp == 1 else (0, ncomp))
    return FoamField(
        name=str(header.get("object", p.name)),
        field_class=field_class,
        dimensions=dims,
        internal=internal_value,
        boundary=boundary,
        location=str(header.get("location", p.parent.name)),
        extra=body,
    )


def write_field(
    path: str | os.PathLike[str],
    foam_field: FoamField,
    *,
    binary: bool = True,
    precision: int = 17,
    collapse_uniform: bool = True,
) -> Path:
    """Write a field file; returns its path.

    Parameters
    ----------
    path
        Destination file (e.g. ``case/0/U``); folders are created.
    foam_field
        The field. Arrays become ``nonuniform List<T>``; numbers and tuples ``uniform``.
    binary
        ``format binary`` with raw little-endian float64 lists (bit-exact), else ASCII.
    precision
        Significant digits of ASCII floats; 17 (default) reproduces float64 exactly.
    collapse_uniform
        Write an all-equal array as ``uniform`` (OpenFOAM does the same).

    Raises
    ------
    CouplerError
        If a value has the wrong shape for the field class or holds NaN/inf.
    """
    kind = foam_field.kind
    internal = _to_foam_value(
        np.asarray(foam_field.internal, dtype=np.float64)
        if isinstance(foam_field.internal, np.ndarray) else foam_field.internal,
        kind, collapse_uniform,
    )
    if not isinstance(internal, Uniform | Nonuniform):
        raise CouplerError(f"field {foam_field.name}: internalField must be a number, a {kind} or an array")
    boundary: dict[str, dict[str, Any]] = {}
    for patch, entries in foam_field.boundary.items():
        if "type" not in entries:
            raise CouplerError(f"field {foam_field.name}: boundaryField.{patch}.type: missing")
        boundary[patch] = {
            k: (_to_foam_value(v, _entry_kind(k, kind), collapse_uniform)
                if k in _FIELD_VALUE_KEYS or isinstance(v, np.ndarray) else v)
            for k, v in entries.items()
        }
    header = {
        "version": "2.0",
        "format": "binary" if binary else "ascii",
        "class": foam_field.field_class,
        "location": Quoted(foam_field.location),
        "object": foam_field.name,
    }
    body: dict[str, Any] = {"dimensions": foam_field.dimensions, "internalField": internal,
                            "boundaryField": boundary}
    body.update(foam_field.extra)
    return write_foam_file(path, FoamFile(header, body), precision=precision)


