"""OpenFOAM field files (coupler.foam.fields): ASCII and binary, uniform and nonuniform, boundaries."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from coupler.errors import CouplerError
from coupler.foam.dictionary import Dimensions, read_foam_file
from coupler.foam.fields import DIMENSIONLESS, FoamField, read_field, write_field

VELOCITY = Dimensions((0, 1, -1, 0, 0, 0, 0))


def _fields(rng: np.random.Generator) -> list[FoamField]:
    n, m = 40, 6
    return [
        FoamField("T", "volScalarField", DIMENSIONLESS, rng.normal(size=n),
                  {"x_min": {"type": "fixedValue", "value": rng.normal(size=m)},
                   "x_max": {"type": "zeroGradient"},
                   "z_max": {"type": "inletOutlet", "inletValue": 0.0, "value": 0.25}}),
        FoamField("U", "volVectorField", VELOCITY, rng.normal(size=(n, 3)),
                  {"x_min": {"type": "fixedValue", "value": rng.normal(size=(m, 3))},
                   "x_max": {"type": "noSlip"},
                   "z_max": {"type": "pressureInletOutletVelocity", "value": (0.0, 0.0, 0.0)}}),
        FoamField("Tu", "volScalarField", DIMENSIONLESS, 2.5, {"x_min": {"type": "cyclic"}}),
        FoamField("Uu", "volVectorField", VELOCITY, (1.0, -2.0, 0.5), {"x_min": {"type": "slip"}}),
    ]


@pytest.mark.parametrize("binary", [True, False])
def test_round_trip_is_exact(tmp_path: Path, binary: bool) -> None:
    rng = np.random.default_rng(11)
    for field in _fields(rng):
        path = write_field(tmp_path / field.name, field, binary=binary)
        back = read_field(path)
        assert back.name == field.name and back.field_class == field.field_class
        assert back.dimensions == field.dimensions
        assert np.array_equal(np.asarray(back.internal), np.asarray(field.internal))
        assert set(back.boundary) == set(field.boundary)
        for patch, entries in field.boundary.items():
            assert set(back.boundary[patch]) == set(entries)
            for key, value in entries.items():
                assert np.array_equal(np.asarray(back.boundary[patch][key]), np.asarray(value)), (patch, key)


def test_ascii_written_to_a_chosen_precision(tmp_path: Path) -> None:
    values = np.random.default_rng(2).normal(size=50)
    field = FoamField("T", "volScalarField", DIMENSIONLESS, values, {"a": {"type": "zeroGradient"}})
    back = read_field(write_field(tmp_path / "T", field, binary=False, precision=8))
    np.testing.assert_allclose(back.internal, values, rtol=5e-8, atol=0.0)


def test_all_equal_list_is_written_uniform_and_read_either_way(tmp_path: Path) -> None:
    field = FoamField("U", "volVectorField", VELOCITY, np.tile([0.1, 0.0, -0.2], (30, 1)),
                      {"a": {"type": "fixedValue", "value": np.ones((4, 3))}})
    for binary in (True, False):
        path = write_field(tmp_path / "U", field, binary=binary)
        raw = read_foam_file(path).body
        assert str(raw["internalField"].__class__.__name__) == "Uniform"
        back = read_field(path)
        assert back.internal == (0.1, 0.0, -0.2)
        assert np.array_equal(back.internal_values(30), field.internal)
        assert np.array_equal(back.patch_values("a", 4), np.ones((4, 3)))
    kept = read_field(write_field(tmp_path / "U2", field, collapse_uniform=False))
    assert isinstance(kept.internal, np.ndarray) and kept.internal.shape == (30, 3)


def test_binary_layout_is_openfoams(tmp_path: Path) -> None:
    values = np.array([1.0, -2.0, 3.5])
    path = write_field(tmp_path / "p", FoamField("p", "volScalarField", DIMENSIONLESS, values,
                                                  {"w": {"type": "zeroGradient"}}))
    data = path.read_bytes()
    assert b'format          binary;' in data and b'arch            "LSB;label=32;scalar=64";' in data
    assert b"nonuniform List<scalar> \n3\n(" + values.astype("<f8").tobytes() + b")" in data


def test_bad_values_are_refused(tmp_path: Path) -> None:
    with pytest.raises(CouplerError, match=r"shape \(N,3\)"):
        write_field(tmp_path / "U", FoamField("U", "volVectorField", VELOCITY, np.zeros((5, 2))))
    with pytest.raises(CouplerError, match="NaN"):
        write_field(tmp_path / "T", FoamField("T", "volScalarField", DIMENSIONLESS, np.array([1.0, np.nan])))
    with pytest.raises(CouplerError, match="boundaryField.a.type: missing"):
        write_field(tmp_path / "T", FoamField("T", "volScalarField", DIMENSIONLESS, 0.0, {"a": {"value": 1.0}}))
    (tmp_path / "bad").write_text("FoamFile { class volScalarField; } dimensions [0 0 0 0 0 0 0];")
    with pytest.raises(CouplerError, match="internalField: missing entry"):
        read_field(tmp_path / "bad")
    with pytest.raises(CouplerError, match="cannot read OpenFOAM file"):
        read_field(tmp_path / "missing")


def test_compressed_field_is_read(tmp_path: Path) -> None:
    field = FoamField("T", "volScalarField", DIMENSIONLESS, np.arange(5.0), {"a": {"type": "zeroGradient"}})
    path = write_field(tmp_path / "T", field)
    (tmp_path / "T.gz").write_bytes(gzip.compress(path.read_bytes()))
    path.unlink()
    assert np.array_equal(read_field(tmp_path / "T").internal, np.arange(5.0))
