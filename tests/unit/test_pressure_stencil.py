"""The variable-density pressure operator against a stencil assembled by hand (Eqs. (A.4.3)-(A.4.5)).

The oracle does not share the code's assembly: every coefficient is written out cell by cell as

    (L phi)_i = sum_nb 2 / ((rho_i + rho_nb) h^2) (phi_nb - phi_i)          (A.4.3)-(A.4.5)

with, on an open-atmosphere (Dirichlet) face, the face value phi = 0 half a cell away and the
face density that of the cell, ``2 / (rho_i h^2) (0 - phi_i)``; no term through a wall
(Neumann); across a periodic end the neighbour is the cell at the other end.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from coupler.native.grid import Grid
from coupler.native.pressure import PoissonProblem, assemble_sparse, solve_pressure

SPACING = (0.01, 0.02, 0.015)


def _densities(seed: int) -> np.ndarray:
    """Water, air and gravel (998, 1.2, 2650 kg/m3) scattered over 3x3x3 cells, every pair present."""
    rng = np.random.default_rng(seed)
    return rng.choice(np.array([998.2, 1.204, 2650.0]), size=(3, 3, 3))


def _hand_laplacian(
    phi: np.ndarray, rho: np.ndarray, periodic: tuple[bool, bool, bool], dirichlet: tuple[int, ...]
) -> np.ndarray:
    """``L phi`` of (A.4.3)-(A.4.5), one cell and one neighbour at a time."""
    n = phi.shape
    out = np.zeros(n)
    for i, j, k in itertools.product(range(n[0]), range(n[1]), range(n[2])):
        cell = (i, j, k)
        total = 0.0
        for axis in range(3):
            h = SPACING[axis]
            for side, step in ((0, -1), (1, +1)):
                nb = list(cell)
                nb[axis] += step
                if 0 <= nb[axis] < n[axis] or periodic[axis]:
                    nb[axis] %= n[axis]
                    nb = tuple(nb)
                    total += 2.0 / ((rho[cell] + rho[nb]) * h * h) * (phi[nb] - phi[cell])
                elif dirichlet[2 * axis + side]:
                    # phi = 0 on the face, half a cell away: gradient (0 - phi) / (h / 2)
                    total += 1.0 / (rho[cell] * h) * (0.0 - phi[cell]) / (0.5 * h)
                # a wall: no flux
        out[cell] = total
    return out


CONFIGS = {
    "closed_open_top": ((False, False, False), (0, 0, 0, 0, 0, 1)),
    "periodic_x_open_top_and_outlet": ((True, False, False), (0, 0, 0, 1, 0, 1)),
    "periodic_xy_all_neumann": ((True, True, False), (0, 0, 0, 0, 0, 0)),
}


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_operator_matches_hand_assembled_3x3x3_variable_density_stencil(name: str, seed: int) -> None:
    periodic, dirichlet = CONFIGS[name]
    rho = _densities(seed)
    assert len(np.unique(rho)) == 3
    grid = Grid((0.0, 0.0, 0.0), (3, 3, 3), SPACING, periodic)
    problem = PoissonProblem.from_density(grid, rho, dirichlet)
    phi = np.random.default_rng(10 + seed).standard_normal((3, 3, 3))
    expected = _hand_laplacian(phi, rho, periodic, dirichlet)
    scale = np.max(np.abs(expected))
    # round-off of a 7-term sum with coefficients over 4 decades: 1e-13 relative
    assert np.max(np.abs(problem.apply(phi) - expected)) <= 1e-13 * scale
    matrix = (assemble_sparse(problem) @ phi.ravel()).reshape(phi.shape)
    assert np.max(np.abs(matrix - expected)) <= 1e-13 * scale


def test_face_coefficients_are_harmonic_in_specific_volume() -> None:
    """One face between water and air, written out: 2 / ((998.2 + 1.204) dx^2), not 1 / (998.2 dx^2)
    nor 1 / (1.204 dx^2) (a one-sided face density differs from it by a factor 1.0012 or 830)."""
    rho = np.full((2, 1, 1), 998.2)
    rho[1] = 1.204
    grid = Grid((0.0, 0.0, 0.0), (2, 1, 1), SPACING, (False, False, False))
    problem = PoissonProblem.from_density(grid, rho, (0, 0, 0, 0, 0, 0))
    dx = SPACING[0]
    assert problem.cx[1, 0, 0] == pytest.approx(2.0 / ((998.2 + 1.204) * dx * dx), rel=1e-14)
    assert problem.cx[0, 0, 0] == pytest.approx(1.0 / (998.2 * dx * dx), rel=1e-14)
    assert problem.cx[2, 0, 0] == pytest.approx(1.0 / (1.204 * dx * dx), rel=1e-14)


def test_solution_satisfies_the_hand_stencil() -> None:
    """The solver's phi, put into the hand stencil, gives back the right side (to the tolerance)."""
    periodic, dirichlet = CONFIGS["closed_open_top"]
    rho = _densities(7)
    grid = Grid((0.0, 0.0, 0.0), (3, 3, 3), SPACING, periodic)
    problem = PoissonProblem.from_density(grid, rho, dirichlet)
    rhs = np.random.default_rng(8).standard_normal((3, 3, 3))
    for solver in ("sor", "multigrid"):
        phi, report = solve_pressure(solver, problem, rhs, tolerance=1e-10)
        residual = rhs - _hand_laplacian(phi, rho, periodic, dirichlet)
        assert np.linalg.norm(residual) <= 1e-9 * np.linalg.norm(rhs), (solver, report)
