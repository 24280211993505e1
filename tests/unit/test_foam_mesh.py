"""Box grid -> blockMeshDict, cell and face numbering (coupler.foam.mesh).

The face order is checked against OpenFOAM's own face centres in tests/integration/test_foam_io.py.
"""

from __future__ import annotations

import numpy as np

from coupler.case import loads_case
from coupler.foam.dictionary import dumps_foam, parse_foam
from coupler.foam.mesh import FACES, BoxGrid, block_mesh_dict

CASE = """
name = "box"
[domain]
lower = [0.0, -0.1, 0.0]
upper = [0.4, 0.2, 0.2]
cell_size = [0.1, 0.1, 0.05]
[fluid]
[boundaries]
x_min = {type = "periodic"}
x_max = {type = "periodic"}
y_min = {type = "free_slip"}
z_max = {type = "atmosphere"}
[time]
end = 0.1
"""


def test_block_mesh_dict_names_patches_after_the_faces() -> None:
    case = loads_case(CASE)
    body = parse_foam(dumps_foam(block_mesh_dict(case))).body  # as OpenFOAM reads the file
    assert body["blocks"] == ["hex", list(range(8)), [4, 3, 4], "simpleGrading", [1, 1, 1]]
    assert body["vertices"][0] == [0.0, -0.1, 0.0] and body["vertices"][6] == [0.4, 0.2, 0.2]
    patches = dict(body["boundary"])
    assert list(patches) == list(FACES)
    assert patches["x_min"]["type"] == "cyclic" and patches["x_min"]["neighbourPatch"] == "x_max"
    assert patches["x_max"]["neighbourPatch"] == "x_min"
    assert patches["y_min"]["type"] == "wall" and patches["y_max"]["type"] == "wall"
    assert patches["z_max"]["type"] == "patch"
    # each face's 4 vertices lie on that face of the box
    verts = np.array(body["vertices"])
    for face in FACES:
        axis = "xyz".index(face[0])
        coords = verts[patches[face]["faces"][0], axis]
        bound = case.domain.lower[axis] if face.endswith("min") else case.domain.upper[axis]
        assert np.all(coords == bound), face


def test_cell_order_is_x_fastest_and_converts_both_ways() -> None:
    grid = BoxGrid((0.0, 0.0, 0.0), (3.0, 2.0, 4.0), (3, 2, 4))
    c = grid.cell_centres()
    assert c[:4].tolist() == [[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [2.5, 0.5, 0.5], [0.5, 1.5, 0.5]]
    assert c[6].tolist() == [0.5, 0.5, 1.5]
    arr = np.random.default_rng(0).normal(size=(3, 2, 4, 3))
    flat = grid.to_foam_order(arr)
    assert flat[1 + 3 * (1 + 2 * 2)].tolist() == arr[1, 1, 2].tolist()
    assert np.array_equal(grid.from_foam_order(flat), arr)
    assert np.array_equal(grid.from_foam_order(grid.to_foam_order(arr[..., 0])), arr[..., 0])


def test_face_centres_cells_and_normals() -> None:
    grid = BoxGrid((0.0, 0.0, 0.0), (3.0, 2.0, 4.0), (3, 2, 4))
    centres = grid.cell_centres()
    for face in FACES:
        fc = grid.face_centres(face)
        assert fc.shape == (grid.face_count(face), 3)
        cells = grid.face_cells(face)
        n = grid.inward_normal(face)
        spacing = grid.spacing
        # the adjacent cell's centre is half a cell inward from the face centre
        np.testing.assert_allclose(centres[cells], fc + 0.5 * spacing * n, rtol=0, atol=1e-12)
    assert grid.face_area("x_min") == 1.0 and grid.cell_volume == 1.0
