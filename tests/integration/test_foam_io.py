"""Field and dictionary IO against the real OpenFOAM v1912 (Debian): blockMesh, checkMesh,
foamDictionary, foamFormatConvert (OpenFOAM reads coupler's files and rewrites them) and a
solver start; coupler reads OpenFOAM's output back: binary bit-exact, ASCII to the precision
OpenFOAM wrote.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from coupler.case import loads_case
from coupler.foam.case_writer import write_foam_case
from coupler.foam.dictionary import Dimensions, parse_foam, read_foam_file, write_foam_file
from coupler.foam.fields import DIMENSIONLESS, FoamField, read_field, write_field
from coupler.foam.mesh import FACES, BoxGrid
from coupler.foam.run import count_time_steps, prepare_mesh, time_folders
from coupler.foam.runner import foam_environment, run_foam_program, run_solver
from tests.conftest import require_openfoam

pytestmark = pytest.mark.openfoam

BOX = """
name = "io_box"
[domain]
lower = [0.0, 0.0, 0.0]
upper = [0.4, 0.3, 0.2]
cell_size = [0.1, 0.1, 0.1]
[fluid]
[boundaries]
x_min = {type = "periodic"}
x_max = {type = "periodic"}
y_min = {type = "no_slip"}
y_max = {type = "free_slip"}
z_min = {type = "no_slip"}
z_max = {type = "outflow"}
[time]
end = 0.002
dt = 0.001
"""

VELOCITY = Dimensions((0, 1, -1, 0, 0, 0, 0))


def _foam_dictionary(case_dir: Path, *args: str) -> str:
    env = dict(foam_environment(), PWD=str(case_dir))
    out = subprocess.run(["foamDictionary", *args], cwd=case_dir, env=env, capture_output=True, text=True,
                         timeout=60, check=False)
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout.strip()


def _test_fields(grid: BoxGrid) -> list[FoamField]:
    rng = np.random.default_rng(1912)
    n = grid.n_cells
    ny_faces = grid.face_count("y_min")
    nz_faces = grid.face_count("z_max")
    cyclic = {"x_min": {"type": "cyclic"}, "x_max": {"type": "cyclic"}}
    return [
        FoamField("T", "volScalarField", DIMENSIONLESS, rng.normal(size=n) * 1e3, {
            **cyclic,
            "y_min": {"type": "fixedValue", "value": rng.normal(size=ny_faces)},
            "y_max": {"type": "zeroGradient"},
            "z_min": {"type": "fixedValue", "value": 273.15},
            "z_max": {"type": "inletOutlet", "inletValue": 1.5, "value": rng.normal(size=nz_faces)},
        }),
        FoamField("Tu", "volScalarField", DIMENSIONLESS, 0.125, {
            **cyclic, "y_min": {"type": "zeroGradient"}, "y_max": {"type": "zeroGradient"},
            "z_min": {"type": "fixedValue", "value": -2.0}, "z_max": {"type": "zeroGradient"},
        }),
        FoamField("V", "volVectorField", VELOCITY, rng.normal(size=(n, 3)), {
            **cyclic,
            "y_min": {"type": "fixedValue", "value": rng.normal(size=(ny_faces, 3))},
            "y_max": {"type": "slip"},
            "z_min": {"type": "noSlip"},
            "z_max": {"type": "inletOutlet", "inletValue": (0.0, 0.0, 0.0), "value": rng.normal(size=(nz_faces, 3))},
        }),
        FoamField("Vu", "volVectorField", VELOCITY, (0.1, -0.2, 0.3), {
            **cyclic, "y_min": {"type": "fixedValue", "value": (1.0, 2.0, 3.0)}, "y_max": {"type": "slip"},
            "z_min": {"type": "noSlip"}, "z_max": {"type": "zeroGradient"},
        }),
    ]


def _assert_same(a: FoamField, b: FoamField, rtol: float) -> None:
    """Equal internal and boundary values: exactly (rtol = 0) or to a relative tolerance."""
    def close(x: object, y: object, what: str) -> None:
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        assert x.shape == y.shape, what
        if rtol == 0.0:
            assert np.array_equal(x, y), what
        else:
            np.testing.assert_allclose(x, y, rtol=rtol, atol=0.0, err_msg=what)

    assert a.field_class == b.field_class and a.dimensions == b.dimensions
    close(a.internal, b.internal, f"{a.name}.internalField")
    for patch, entries in a.boundary.items():
        assert b.boundary[patch]["type"] == entries["type"], (a.name, patch)
        for key in ("value", "inletValue"):
            if key in entries:
                close(entries[key], b.boundary[patch][key], f"{a.name}.{patch}.{key}")


@pytest.fixture(scope="module")
def box(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, BoxGrid]:
    require_openfoam()
    case = loads_case(BOX, source="io_box.toml")
    fc = write_foam_case(case, tmp_path_factory.mktemp("foam_io") / "box", write_format="binary")
    prepare_mesh(fc)
    return fc.path, fc.grid


def test_mesh_passes_checkmesh_and_matches_openfoams_geometry(box: tuple[Path, BoxGrid]) -> None:
    path, grid = box
    log = run_foam_program("checkMesh", path)
    text = log.read_text()
    assert "Mesh OK." in text
    assert f"cells:            {grid.n_cells}" in text
    run_foam_program("postProcess", path, ["-func", "writeCellCentres", "-time", "0"])
    centres = read_field(path / "0" / "C")
    np.testing.assert_allclose(centres.internal, grid.cell_centres(), rtol=0, atol=1e-12)
    boundary = read_foam_file(path / "constant" / "polyMesh" / "boundary").body
    patches = dict(boundary)
    assert list(patches) == list(FACES)
    assert patches["x_min"]["type"] == "cyclic" and patches["x_min"]["neighbourPatch"] == "x_max"
    assert patches["y_min"]["type"] == "wall" and patches["z_max"]["type"] == "patch"
    for face in FACES:
        assert patches[face]["nFaces"] == grid.face_count(face)
        if face[0] != "x":  # cyclic patches carry no face values in C
            np.testing.assert_allclose(centres.boundary[face]["value"], grid.face_centres(face), rtol=0, atol=1e-12)


def test_dictionaries_read_by_foamdictionary(box: tuple[Path, BoxGrid]) -> None:
    path, _ = box
    assert _foam_dictionary(path, "system/fvSolution", "-entry", "solvers.p.solver", "-value") == "GAMG"
    assert _foam_dictionary(path, "system/controlDict", "-entry", "application", "-value") == "pimpleFoam"
    assert _foam_dictionary(path, "system/controlDict", "-entry", "deltaT", "-value") == "0.001"
    assert _foam_dictionary(path, "system/blockMeshDict", "-entry", "convertToMeters", "-value") == "1"
    boundary = _foam_dictionary(path, "system/blockMeshDict", "-entry", "boundary", "-value")
    patches = [entry[0] for entry in parse_foam(f"b {boundary};").body["b"]]
    assert patches == list(FACES)
    assert _foam_dictionary(path, "0/U", "-entry", "boundaryField.y_max.type", "-value") == "slip"
    dims = _foam_dictionary(path, "0/p", "-entry", "dimensions", "-value")
    assert parse_foam(f"d {dims};").body["d"] == Dimensions((0, 2, -2, 0, 0, 0, 0))


@pytest.mark.parametrize("fmt", ["binary", "ascii"])
def test_fields_round_trip_through_openfoam(box: tuple[Path, BoxGrid], tmp_path: Path, fmt: str) -> None:
    """coupler writes; OpenFOAM (foamFormatConvert) reads and rewrites; coupler reads back."""
    path, grid = box
    case = tmp_path / "case"
    case.mkdir()
    for sub in ("system", "constant"):
        subprocess.run(["cp", "-r", str(path / sub), str(case / sub)], check=True)
    fields = _test_fields(grid)
    ascii_precision = 12
    for f in fields:
        write_field(case / "0" / f.name, f, binary=fmt == "binary", precision=ascii_precision)
    mine = {f.name: read_field(case / "0" / f.name) for f in fields}
    for f in fields:
        # what coupler wrote reads back as the source values (binary: exact; ASCII: 12 digits)
        _assert_same(f, mine[f.name], rtol=0.0 if fmt == "binary" else 5e-12)
    control = read_foam_file(case / "system" / "controlDict")
    control.body["writeFormat"] = fmt  # type: ignore[index]
    control.body["writePrecision"] = 17  # type: ignore[index]
    write_foam_file(case / "system" / "controlDict", control)
    before = {f.name: (case / "0" / f.name).read_bytes() for f in fields}
    log = run_foam_program("foamFormatConvert", case, ["-noConstant"])
    assert "Writing" in log.read_text() or "writing" in log.read_text()
    for f in fields:
        rewritten = (case / "0" / f.name).read_bytes()
        assert b"Version:" in rewritten and rewritten != before[f.name]  # OpenFOAM's banner: its own file now
        back = read_field(case / "0" / f.name)
        # OpenFOAM read exactly what coupler wrote and wrote it back bit-exact (17 digits in ASCII)
        _assert_same(mine[f.name], back, rtol=0.0)


def test_ascii_read_to_openfoams_written_precision(box: tuple[Path, BoxGrid], tmp_path: Path) -> None:
    path, grid = box
    case = tmp_path / "case"
    case.mkdir()
    for sub in ("system", "constant"):
        subprocess.run(["cp", "-r", str(path / sub), str(case / sub)], check=True)
    fields = _test_fields(grid)
    for f in fields:
        write_field(case / "0" / f.name, f, binary=True)
    control = read_foam_file(case / "system" / "controlDict")
    control.body["writeFormat"] = "ascii"  # type: ignore[index]
    control.body["writePrecision"] = 8  # type: ignore[index]
    write_foam_file(case / "system" / "controlDict", control)
    run_foam_program("foamFormatConvert", case, ["-noConstant"])
    for f in fields:
        assert b"format      ascii;" in (case / "0" / f.name).read_bytes()
        _assert_same(f, read_field(case / "0" / f.name), rtol=5e-8)


def test_solver_starts_on_coupler_fields_and_its_output_reads_back(box: tuple[Path, BoxGrid], tmp_path: Path) -> None:
    path, grid = box
    case = tmp_path / "case"
    case.mkdir()
    for sub in ("system", "constant", "0"):
        subprocess.run(["cp", "-r", str(path / sub), str(case / sub)], check=True)
    (case / "0" / "C").unlink(missing_ok=True)
    u0 = np.zeros((grid.n_cells, 3))
    u0[:, 0] = 0.01 * np.sin(2 * np.pi * grid.cell_centres()[:, 0] / 0.4)
    U = read_field(case / "0" / "U")
    U.internal = u0
    write_field(case / "0" / "U", U)
    log = run_solver(case, "pimpleFoam")
    assert count_time_steps(log) == 2
    times = [t for t, _ in time_folders(case)]
    assert times == [0.0, 0.001, 0.002]
    u1 = read_field(case / "0.002" / "U").internal_values(grid.n_cells)
    assert u1.shape == (grid.n_cells, 3) and np.all(np.isfinite(u1))
    # viscous decay over 2 ms changes a 1 cm/s wave by far less than its amplitude
    assert 0.0 < np.max(np.abs(u1 - u0)) < 0.01
