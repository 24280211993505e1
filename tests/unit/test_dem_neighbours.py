"""Neighbour search: bitonic == counting sort == brute force; bitonic == numpy argsort."""

import numpy as np
import pytest
from numba import njit

from coupler.native.dem.neighbours_kernels import (
    bitonic_argsort,
    build_verlet_list,
    cell_keys,
    cell_starts,
    counting_argsort,
    reverse_list,
)


@pytest.mark.parametrize("n", [1, 7, 1000, 1023, 1025, 4096, 12345])
def test_bitonic_equals_numpy_stable_argsort(n):
    rng = np.random.default_rng(n)
    keys = rng.integers(0, max(2, n // 10), n).astype(np.int64)  # many ties
    expected = np.argsort(keys, kind="stable")
    np.testing.assert_array_equal(bitonic_argsort(keys), expected)
    np.testing.assert_array_equal(counting_argsort(keys, int(keys.max()) + 1), expected)


@njit(cache=True)
def _brute_force_flags(position, radius, body, n_rows, skin, box, periodic):
    """Obvious O(N^2) double loop: pairs i < j (i < n_rows) closer than r_i + r_j + skin, not one body."""
    out_i = []
    out_j = []
    n = len(radius)
    for i in range(n_rows):
        for j in range(i + 1, n):
            if body[i] >= 0 and body[j] == body[i]:
                continue
            d2 = 0.0
            for a in range(3):
                d = position[j, a] - position[i, a]
                if periodic[a]:
                    d -= box[a] * np.round(d / box[a])
                d2 += d * d
            cut = radius[i] + radius[j] + skin
            if d2 < cut * cut:
                out_i.append(i)
                out_j.append(j)
    return out_i, out_j


def brute_force_pairs(position, radius, body, n_rows, skin, box, periodic):
    """All pairs of the brute-force reference as a set."""
    i, j = _brute_force_flags(position, radius, body, n_rows, skin, box, periodic)
    return set(zip(i, j, strict=True))


def _lists(position, radius, body, n_rows, skin, lower, upper, periodic, bitonic, cells_per_cutoff=1):
    box = upper - lower
    cutoff = (2 * radius.max() + skin) / cells_per_cutoff
    n_cells = np.maximum(1, np.floor(box / cutoff)).astype(np.int64)
    cell = box / n_cells
    include = np.ones(len(radius), dtype=np.bool_)
    keys = cell_keys(position, include, lower, cell, n_cells, box, periodic)
    total = int(np.prod(n_cells))
    order = bitonic_argsort(keys) if bitonic else counting_argsort(keys, total + 1)
    start = cell_starts(keys, order, total)
    row_start, neighbour = build_verlet_list(position, radius, body, n_rows, include, keys, order, start,
                                             n_cells, box, periodic, skin)
    rows = np.repeat(np.arange(n_rows), np.diff(row_start))
    assert all(np.all(np.diff(neighbour[row_start[i]:row_start[i + 1]]) > 0) for i in range(n_rows))
    return {(int(i), int(j)) for i, j in zip(rows, neighbour, strict=True)}, row_start, neighbour


@pytest.mark.parametrize("cells_per_cutoff", [1, 3])
@pytest.mark.parametrize(("periodic", "length"), [((False, False, False), 1.0), ((True, False, True), 1.0),
                                                  ((True, False, False), 0.05)])
def test_neighbour_lists_agree_with_brute_force(periodic, length, cells_per_cutoff):
    """Cells of the largest cutoff and of a third of it (each sphere scans its own reach, several cells
    either side, wrapped on periodic axes; a thin periodic x scanned whole)."""
    rng = np.random.default_rng(11)
    n = 10_000 if length == 1.0 else 1000
    n_fixed = 500
    lower = np.zeros(3)
    upper = np.array([length, 0.6, 0.5])
    position = rng.uniform(lower, upper, (n, 3))
    position[:50] += rng.uniform(-0.02, 0.02, (50, 3))  # some just outside the grid
    radius = rng.choice([0.004, 0.006, 0.01], n)
    body = np.repeat(np.arange(n // 4), 4).astype(np.int64)[:n]
    body[n - n_fixed:] = -1  # fixed spheres after the moving ones
    n_rows = n - n_fixed
    periodic = np.array(periodic)
    skin = 0.002
    if periodic.any():
        position = lower + np.mod(position - lower, upper - lower) * periodic + position * ~periodic
    expected = brute_force_pairs(position, radius, body, n_rows, skin, upper - lower, periodic)
    counting, row_start, neighbour = _lists(position, radius, body, n_rows, skin, lower, upper, periodic, False,
                                            cells_per_cutoff)
    bitonic, _, _ = _lists(position, radius, body, n_rows, skin, lower, upper, periodic, True, cells_per_cutoff)
    assert len(expected) > (2000 if length == 1.0 else 10)
    assert counting == expected
    assert bitonic == expected
    rev_start, rev_pair = reverse_list(row_start, neighbour, n)
    for j in (0, 17, n - 1):
        ks = rev_pair[rev_start[j]:rev_start[j + 1]]
        assert set(neighbour[ks].tolist()) <= {j}
        assert len(ks) == sum(1 for (_, b) in expected if b == j)
