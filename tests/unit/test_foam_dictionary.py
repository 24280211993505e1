"""FoamFile dictionary parser and writer (coupler.foam.dictionary): syntax, round trips, errors."""

from __future__ import annotations

import numpy as np
import pytest

from coupler.errors import CouplerError
from coupler.foam.dictionary import (
    Dimensions,
    FoamFile,
    Nonuniform,
    Quoted,
    Uniform,
    dumps_foam,
    parse_foam,
)

# Excerpts in the syntax of OpenFOAM v1912's damBreak tutorial (system/fvSolution, fvSchemes,
# constant/polyMesh/boundary): comments, regex keys, macros, words with parentheses, sized lists.
FV_SOLUTION = b"""
/*--------------------------------*- C++ -*----------------------------------*\\
  banner
\\*---------------------------------------------------------------------------*/
FoamFile
{
    version     2.0;
    format      ascii;
    class       dictionary;
    location    "system";
    object      fvSolution;
}
// * * * //
solvers
{
    "alpha.water.*"
    {
        nAlphaCorr      2;
        MULESCorr       yes;
        tolerance       1e-8;   // trailing comment
    }
    p_rgh { solver PCG; preconditioner DIC; tolerance 1e-07; relTol 0.05; }
    p_rghFinal
    {
        $p_rgh;
        relTol          0;
    }
}
/* block
   comment */
divSchemes
{
    div(rhoPhi,U)  Gauss linearUpwind grad(U);
    div(((rho*nuEff)*dev2(T(grad(U))))) Gauss linear;
}
#include "extra"
g               (0 -9.81 0);
dims            [0 1 -2 0 0 0 0];
inGroups        1(wall);
empty           0();
"""


def test_parses_the_tutorial_constructs() -> None:
    foam = parse_foam(FV_SOLUTION, "fvSolution")
    assert foam.header["object"] == "fvSolution"
    assert foam.header["location"] == "system" and isinstance(foam.header["location"], Quoted)
    solvers = foam.body["solvers"]
    key = next(iter(solvers))
    assert key == "alpha.water.*" and isinstance(key, Quoted)
    assert solvers["alpha.water.*"] == {"nAlphaCorr": 2, "MULESCorr": "yes", "tolerance": 1e-8}
    assert solvers["p_rgh"]["relTol"] == 0.05
    assert solvers["p_rghFinal"] == {"$p_rgh": (), "relTol": 0}
    div = foam.body["divSchemes"]
    assert div["div(rhoPhi,U)"] == ("Gauss", "linearUpwind", "grad(U)")
    assert div["div(((rho*nuEff)*dev2(T(grad(U)))))"] == ("Gauss", "linear")
    assert foam.body["#include"] == "extra"
    assert foam.body["g"] == [0, -9.81, 0]
    assert foam.body["dims"] == Dimensions((0, 1, -2, 0, 0, 0, 0))
    assert foam.body["inGroups"] == ["wall"]
    assert foam.body["empty"] == []


def test_written_dictionary_reads_back_equal() -> None:
    foam = parse_foam(FV_SOLUTION, "fvSolution")
    again = parse_foam(dumps_foam(foam), "rewritten")
    assert again.header == foam.header
    assert again.body == foam.body


def test_list_file_with_named_dictionaries() -> None:
    text = b"""FoamFile { version 2.0; format ascii; class polyBoundaryMesh; object boundary; }
    2
    (
        x_min { type cyclic; neighbourPatch x_max; nFaces 12; startFace 100; }
        z_max { type patch; nFaces 16; startFace 112; }
    )
    """
    foam = parse_foam(text)
    assert foam.body == [("x_min", {"type": "cyclic", "neighbourPatch": "x_max", "nFaces": 12, "startFace": 100}),
                         ("z_max", {"type": "patch", "nFaces": 16, "startFace": 112})]
    assert parse_foam(dumps_foam(foam)).body == foam.body


def test_uniform_and_nonuniform_values() -> None:
    text = b"""a uniform 1.5; b uniform (1 2 3);
    c nonuniform List<scalar> 3(1 2.5 -3e-07);
    d nonuniform List<vector> 2((1 2 3) (4 5 6.25));
    e nonuniform List<scalar> 0();"""
    body = parse_foam(text).body
    assert body["a"] == Uniform(1.5)
    assert body["b"] == Uniform((1, 2, 3))
    assert body["c"].kind == "scalar" and body["c"].values.tolist() == [1.0, 2.5, -3e-07]
    assert body["d"].kind == "vector" and body["d"].values.tolist() == [[1, 2, 3], [4, 5, 6.25]]
    assert body["e"].values.shape == (0,)


@pytest.mark.parametrize("fmt", ["ascii", "binary"])
def test_field_lists_round_trip_bit_exact(fmt: str) -> None:
    rng = np.random.default_rng(5)
    scal = rng.normal(size=257) * 10.0 ** rng.integers(-300, 300, size=257)
    vec = rng.normal(size=(31, 3))
    foam = FoamFile({"format": fmt, "class": "dictionary", "object": "x"},
                    {"s": Nonuniform(scal, "scalar"), "v": Nonuniform(vec, "vector"), "after": 1})
    data = dumps_foam(foam)
    if fmt == "binary":
        assert b'arch            "LSB;label=32;scalar=64"' in data
        assert scal.astype("<f8").tobytes() in data  # raw little-endian doubles between ( and )
    back = parse_foam(data).body
    assert np.array_equal(back["s"].values, scal)
    assert np.array_equal(back["v"].values, vec)
    assert back["after"] == 1


def test_ascii_precision_is_honoured() -> None:
    x = np.array([np.pi, -np.e * 1e-9, 1.0 / 3.0])
    foam = FoamFile({"format": "ascii"}, {"s": Nonuniform(x, "scalar")})
    back = parse_foam(dumps_foam(foam, precision=6)).body["s"].values
    np.testing.assert_allclose(back, x, rtol=5e-6, atol=0.0)
    assert not np.array_equal(back, x)


def test_binary_empty_list_written_as_bare_size() -> None:
    # OpenFOAM v1912 writes an empty binary boundary list as "nonuniform 0" (seen on empty patches)
    text = b'FoamFile { format binary; arch "LSB;label=32;scalar=64"; } value nonuniform 0;'
    assert parse_foam(text).body["value"].values.shape == (0,)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (b"a 1;\nb { c 2;", "x.dict:2: missing '}' at end of file"),
        (b"a 1\n}", "x.dict:2: missing ';' before '}'"),
        (b"a nonuniform List<scalar> 3(1 2);", "x.dict:1: nonuniform list announces 3 entries"),
        (b"a nonuniform List<foo> 1(1);", "x.dict:1: unknown field list type 'List<foo>'"),
        (b"a [0 1 2];", "x.dict:1: dimension set needs 5 or 7 exponents, got 3"),
        (b'a "open;', "x.dict:1: unterminated quoted string"),
        (b'FoamFile { format binary; arch "MSB;label=64;scalar=64"; }', "binary arch"),
    ],
)
def test_malformed_input_names_file_line_and_reason(text: bytes, message: str) -> None:
    with pytest.raises(CouplerError) as err:
        parse_foam(text, "x.dict")
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_truncated_binary_list_is_refused() -> None:
    foam = FoamFile({"format": "binary"}, {"s": Nonuniform(np.arange(4.0), "scalar")})
    data = dumps_foam(foam)
    cut = data.replace(np.arange(4.0).tobytes(), np.arange(3.0).tobytes())
    with pytest.raises(CouplerError, match="truncated or corrupt"):
        parse_foam(cut, "cut")


def test_writer_refuses_non_words() -> None:
    with pytest.raises(CouplerError, match="not an OpenFOAM word"):
        dumps_foam(FoamFile({}, {"a b": 1}))
    assert b'"a|b"' in dumps_foam(FoamFile({}, {Quoted("a|b"): 1}))
