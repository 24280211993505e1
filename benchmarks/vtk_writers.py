"""VTK output: coupler's own XML writers against meshio, on the shipped flume's grid and a clump bed.

The question of issue 13 was whether to write the VTK series through meshio. meshio 5 has no
rectilinear grid (the fluid snapshot would become an unstructured grid of hexahedra, with
explicit points and connectivity) and no PolyData (.vtp); both writers get the same cell and
point data here. Best of 3 (grid) and 5 (spheres). Last line: ``RESULT meshio_over_handwritten_vtk=<ratio>``
(meshio time over ours on the fluid grid; above 1 means ours is faster).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coupler.results import write_rectilinear_vtr, write_spheres_vtp  # noqa: E402


def _best(f, n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    import meshio  # only the benchmark needs it (not a dependency of coupler)

    nx, ny, nz = 120, 30, 84  # cases/gravel_flume.toml at 0.01 m: 302,400 cells
    xs, ys, zs = (np.linspace(0, length, n + 1) for length, n in ((1.2, nx), (0.3, ny), (0.84, nz)))
    rng = np.random.default_rng(0)
    cells = {
        "velocity": rng.random((nx, ny, nz, 3)).astype(np.float32),
        "pressure": rng.random((nx, ny, nz)),
        "alpha_water": rng.random((nx, ny, nz)).astype(np.float32),
        "solid_fraction": rng.random((nx, ny, nz)).astype(np.float32),
    }
    tmp = Path(tempfile.mkdtemp())

    def meshio_grid() -> None:
        x, y, z = np.meshgrid(xs, ys, zs, indexing="ij")
        pts = np.stack([x.ravel(order="F"), y.ravel(order="F"), z.ravel(order="F")], axis=1)
        i, j, k = (a.ravel(order="F") for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))

        def nid(a, b, c):
            return a + (nx + 1) * (b + (ny + 1) * c)

        hexa = np.stack(
            [nid(i, j, k), nid(i + 1, j, k), nid(i + 1, j + 1, k), nid(i, j + 1, k),
             nid(i, j, k + 1), nid(i + 1, j, k + 1), nid(i + 1, j + 1, k + 1), nid(i, j + 1, k + 1)],
            axis=1,
        )  # fmt: skip
        data = {name: [v.reshape(nx * ny * nz, -1, order="F").squeeze()] for name, v in cells.items()}
        meshio.write(tmp / "grid.vtu", meshio.Mesh(pts, [("hexahedron", hexa)], cell_data=data), binary=True)

    t_ours = _best(lambda: write_rectilinear_vtr(tmp / "grid.vtr", xs, ys, zs, cells), 3)
    t_meshio = _best(meshio_grid, 3)
    n = 4500  # about 300 clumps of 15 spheres
    centres = rng.random((n, 3))
    radii = rng.random(n) * 0.02
    pdata = {"body": np.arange(n) // 15, "speed": rng.random(n), "velocity": rng.random((n, 3))}
    t_sp_ours = _best(lambda: write_spheres_vtp(tmp / "s.vtp", centres, radii, pdata), 5)

    def meshio_spheres() -> None:
        mesh = meshio.Mesh(centres, [("vertex", np.arange(n)[:, None])], point_data={"radius": radii, **pdata})
        meshio.write(tmp / "s.vtu", mesh, binary=True)

    t_sp_meshio = _best(meshio_spheres, 5)
    size = {p: os.path.getsize(tmp / p) / 1e6 for p in ("grid.vtr", "grid.vtu")}
    print(f"meshio {meshio.__version__}")
    print("| output | coupler writer | meshio | meshio / coupler |")
    print("|---|---|---|---|")
    print(
        f"| fluid snapshot, 302,400 cells, 4 fields | {t_ours:.3f} s (.vtr, {size['grid.vtr']:.1f} MB) | "
        f"{t_meshio:.3f} s (.vtu hexahedra, {size['grid.vtu']:.1f} MB) | {t_meshio / t_ours:.2f} |"
    )
    print(
        f"| 4,500 spheres, 4 arrays | {1e3 * t_sp_ours:.1f} ms (.vtp) | {1e3 * t_sp_meshio:.1f} ms (.vtu) | "
        f"{t_sp_meshio / t_sp_ours:.2f} |"
    )
    print(f"RESULT meshio_over_handwritten_vtk={t_meshio / t_ours:.3f}")


if __name__ == "__main__":
    main()
