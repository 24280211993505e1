"""Neighbour search: cell lists from sorted (cell id, sphere id) pairs and Verlet lists.

Pure numba kernels. Two sorts build the cell lists:

* :func:`bitonic_argsort`: the thesis's bitonic network (A.4.2). Keys are padded to a
  power of two with values larger than any cell; every compare-exchange of a stage is
  independent and the stage runs in parallel (``prange``). Ties are broken by the
  sphere id (the network sorts the composite key ``cell * N_pad + id``), so the result
  equals ``numpy.argsort(keys, kind="stable")``.
* :func:`counting_argsort`: histogram of cell ids, prefix sum, stable scatter (O(N + C)).

The Verlet list holds each pair once (i < j) in CSR form, rows sorted by j, with cutoff
``r_i + r_j + skin``; spheres of one body are never paired, nor two fixed spheres.

References
----------
Thesis appendix A.4.2 (bitonic sort, work ``n (n + 1) 2^(n - 2)`` compare-exchanges for
``N = 2^n``). Batcher, K. E. (1968). Sorting networks and their applications. AFIPS 32.
"""

import numpy as np
from numba import njit, prange

__all__ = [
    "cell_keys",
    "bitonic_argsort",
    "counting_argsort",
    "cell_starts",
    "build_verlet_list",
    "transfer_history",
    "reverse_list",
    "max_displacement_sq",
]


@njit(cache=True, parallel=True)
def cell_keys(sphere_position, include, lower, cell_size, n_cells, box_length, periodic):
    """Linear cell id of every sphere; excluded spheres get ``prod(n_cells)`` (sorted last).

    Parameters
    ----------
    sphere_position : (S, 3) float64, m
    include : (S,) bool
        Spheres taking part in contacts.
    lower : (3,) float64, m
        Lower corner of the cell grid.
    cell_size : (3,) float64, m
    n_cells : (3,) int64
    box_length : (3,) float64, m
    periodic : (3,) bool
        On periodic axes the coordinate is wrapped; on the others it is clamped to the grid.

    Returns
    -------
    (S,) int64
    """
    n = sphere_position.shape[0]
    keys = np.empty(n, dtype=np.int64)
    total = n_cells[0] * n_cells[1] * n_cells[2]
    for s in prange(n):
        if not include[s]:
            keys[s] = total
            continue
        key = 0
        for a in range(2, -1, -1):  # z slowest: key = (c_z n_y + c_y) n_x + c_x
            x = sphere_position[s, a] - lower[a]
            if periodic[a]:
                x = x - box_length[a] * np.floor(x / box_length[a])
            c = int(np.floor(x / cell_size[a]))
            if c < 0:
                c = 0
            elif c >= n_cells[a]:
                c = n_cells[a] - 1
            key = key * n_cells[a] + c
        keys[s] = key
    return keys


@njit(cache=True, parallel=True)
def _bitonic_stage(a, j, k):
    half = a.shape[0] // 2
    for p in prange(half):
        i = (p // j) * 2 * j + (p % j)
        l = i + j
        ascending = (i & k) == 0
        if (a[i] > a[l]) == ascending:
            t = a[i]
            a[i] = a[l]
            a[l] = t


@njit(cache=True)
def bitonic_argsort(keys):
    """Stable argsort of non-negative int64 ``keys`` by a parallel bitonic network.

    Parameters
    ----------
    keys : (N,) int64
        Non-negative keys (cell ids), N any size.

    Returns
    -------
    (N,) int64
        Permutation ``order`` with ``keys[order]`` ascending, ties by index.
    """
    n = keys.shape[0]
    if n == 0:
        return np.empty(0, dtype=np.int64)
    n_pad = 1
    while n_pad < n:
        n_pad *= 2
    kmax = 0
    for i in range(n):
        if keys[i] > kmax:
            kmax = keys[i]
    a = np.empty(n_pad, dtype=np.int64)
    for i in range(n):
        a[i] = keys[i] * n_pad + i
    for i in range(n, n_pad):
        a[i] = (kmax + 1) * n_pad + i  # padding: larger than any cell
    k = 2
    while k <= n_pad:
        j = k // 2
        while j >= 1:
            _bitonic_stage(a, j, k)
            j //= 2
        k *= 2
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[i] = a[i] % n_pad
    return order


@njit(cache=True)
def counting_argsort(keys, n_keys):
    """Stable argsort of int64 ``keys`` in ``[0, n_keys)`` by counting sort (O(N + n_keys))."""
    count = np.zeros(n_keys + 1, dtype=np.int64)
    for i in range(keys.shape[0]):
        count[keys[i] + 1] += 1
    for c in range(n_keys):
        count[c + 1] += count[c]
    order = np.empty(keys.shape[0], dtype=np.int64)
    for i in range(keys.shape[0]):
        c = keys[i]
        order[count[c]] = i
        count[c] += 1
    return order


@njit(cache=True)
def cell_starts(keys, order, n_total_cells):
    """CSR pointers: spheres of cell c are ``order[start[c]:start[c + 1]]``."""
    start = np.zeros(n_total_cells + 2, dtype=np.int64)
    for i in range(keys.shape[0]):
        start[keys[i] + 1] += 1
    for c in range(n_total_cells + 1):
        start[c + 1] += start[c]
    return start


@njit(cache=True)
def _axis_offsets(n, reach_cells, periodic):  # pragma: no cover - numba
    """First offset and count of the neighbour cells along one axis, ``reach_cells`` either side."""
    if periodic and 2 * reach_cells + 1 >= n:
        return 0, n  # every cell once (wrapped)
    return -reach_cells, 2 * reach_cells + 1


@njit(cache=True, parallel=True)
def _scan_rows(sphere_position, sphere_radius, sphere_body, n_rows, include, keys, order, start,
               n_cells, box_length, periodic, skin, slots, counts, sorted_xyzr, sorted_body):
    """Partners ``j > i`` of each row ``i`` into ``slots[i, :]`` (as many as fit, unsorted) and their
    number into ``counts[i]`` (which may exceed the slot capacity: the caller then retries).

    Row ``i`` scans the cells within ``r_i + r_max + skin`` of its own cell along each axis
    (``r_max`` the largest included radius): with cells smaller than the largest cutoff a small
    sphere scans fewer candidates than the 27 cells of the largest cutoff would hold."""
    capacity = slots.shape[1]
    total = n_cells[0] * n_cells[1] * n_cells[2]
    r_max = 0.0
    for m in range(sorted_xyzr.shape[0]):
        if include[order[m]] and sorted_xyzr[m, 3] > r_max:
            r_max = sorted_xyzr[m, 3]
    for i in prange(n_rows):
        count = 0
        if include[i] and keys[i] < total:
            key = keys[i]
            cx = key % n_cells[0]
            cy = (key // n_cells[0]) % n_cells[1]
            cz = key // (n_cells[0] * n_cells[1])
            bi = sphere_body[i]
            ri = sphere_radius[i]
            xi = (sphere_position[i, 0], sphere_position[i, 1], sphere_position[i, 2])
            reach = ri + r_max + skin
            o1, c1 = _axis_offsets(n_cells[1], int(np.ceil(reach * n_cells[1] / box_length[1])), periodic[1])
            o2, c2 = _axis_offsets(n_cells[2], int(np.ceil(reach * n_cells[2] / box_length[2])), periodic[2])
            px = periodic[0]
            py = periodic[1]
            pz = periodic[2]
            k0 = int(np.ceil(reach * n_cells[0] / box_length[0]))
            # the cells of one (z, y) row are consecutive in the cell order: one range of the sorted
            # spheres per row (two where a periodic x wraps)
            if px and 2 * k0 + 1 >= n_cells[0]:
                xa0, xb0, xa1, xb1 = 0, n_cells[0] - 1, 0, -1
            elif px and cx - k0 < 0:
                xa0, xb0, xa1, xb1 = 0, cx + k0, cx - k0 + n_cells[0], n_cells[0] - 1
            elif px and cx + k0 >= n_cells[0]:
                xa0, xb0, xa1, xb1 = cx - k0, n_cells[0] - 1, 0, cx + k0 - n_cells[0]
            else:
                xa0, xb0, xa1, xb1 = max(0, cx - k0), min(n_cells[0] - 1, cx + k0), 0, -1
            for dz in range(o2, o2 + c2):
                z = cz + dz
                if pz:
                    z = z % n_cells[2]
                elif z < 0 or z >= n_cells[2]:
                    continue
                for dy in range(o1, o1 + c1):
                    y = cy + dy
                    if py:
                        y = y % n_cells[1]
                    elif y < 0 or y >= n_cells[1]:
                        continue
                    base = (z * n_cells[1] + y) * n_cells[0]
                    for part in range(2):
                        lo_cell = base + (xa0 if part == 0 else xa1)
                        hi_cell = base + (xb0 if part == 0 else xb1)
                        if hi_cell < lo_cell:
                            continue
                        for m in range(start[lo_cell], start[hi_cell + 1]):
                            j = order[m]
                            if j <= i or (bi >= 0 and sorted_body[m] == bi):
                                continue
                            dx = sorted_xyzr[m, 0] - xi[0]
                            dy_ = sorted_xyzr[m, 1] - xi[1]
                            dz_ = sorted_xyzr[m, 2] - xi[2]
                            if px:
                                dx -= box_length[0] * np.floor(dx / box_length[0] + 0.5)
                            if py:
                                dy_ -= box_length[1] * np.floor(dy_ / box_length[1] + 0.5)
                            if pz:
                                dz_ -= box_length[2] * np.floor(dz_ / box_length[2] + 0.5)
                            cut = ri + sorted_xyzr[m, 3] + skin
                            if dx * dx + dy_ * dy_ + dz_ * dz_ < cut * cut:
                                if count < capacity:
                                    slots[i, count] = j
                                count += 1
        counts[i] = count


@njit(cache=True, parallel=True)
def _compact_rows(slots, counts, row_start, neighbour):
    """Copy the slot rows into CSR order, each row sorted by j (insertion sort: rows are short)."""
    for i in prange(counts.shape[0]):
        lo = row_start[i]
        for p in range(counts[i]):
            v = slots[i, p]
            q = lo + p - 1
            while q >= lo and neighbour[q] > v:
                neighbour[q + 1] = neighbour[q]
                q -= 1
            neighbour[q + 1] = v


@njit(cache=True)
def build_verlet_list(sphere_position, sphere_radius, sphere_body, n_rows, include, keys, order, start,
                      n_cells, box_length, periodic, skin):
    """Verlet list (CSR, rows sorted) of sphere pairs closer than ``r_i + r_j + skin``.

    Parameters
    ----------
    sphere_position : (S + M, 3) float64, m
    sphere_radius : (S + M,) float64, m
    sphere_body : (S + M,) int64
        -1 for fixed spheres (which come after the S moving ones).
    n_rows : int
        S: only moving spheres own rows.
    include : (S + M,) bool
    keys, order, start : int64 arrays
        Cell ids, sorted order and cell pointers (:func:`cell_keys`, a sort, :func:`cell_starts`).
    n_cells : (3,) int64
    box_length : (3,) float64, m
    periodic : (3,) bool
    skin : float
        Verlet skin, m.

    Returns
    -------
    row_start : (n_rows + 1,) int64
    neighbour : (K,) int64
    """
    # candidates in cell order, contiguous (the scan reads them cell by cell)
    n_all = order.shape[0]
    sorted_xyzr = np.empty((n_all, 4))
    sorted_body = np.empty(n_all, dtype=np.int64)
    for m in range(n_all):
        j = order[m]
        for a in range(3):
            sorted_xyzr[m, a] = sphere_position[j, a]
        sorted_xyzr[m, 3] = sphere_radius[j]
        sorted_body[m] = sphere_body[j]
    # one scan into fixed-size slots per row; a rare overflow repeats it with the capacity found
    capacity = 32
    counts = np.zeros(n_rows, dtype=np.int64)
    while True:
        slots = np.empty((n_rows, capacity), dtype=np.int64)
        _scan_rows(sphere_position, sphere_radius, sphere_body, n_rows, include, keys, order, start,
                   n_cells, box_length, periodic, skin, slots, counts, sorted_xyzr, sorted_body)
        largest = counts.max() if n_rows > 0 else 0
        if largest <= capacity:
            break
        capacity = largest
    row_start = np.zeros(n_rows + 1, dtype=np.int64)
    for i in range(n_rows):
        row_start[i + 1] = row_start[i] + counts[i]
    neighbour = np.empty(row_start[n_rows], dtype=np.int64)
    _compact_rows(slots, counts, row_start, neighbour)
    return row_start, neighbour


@njit(cache=True, parallel=True)
def transfer_history(old_start, old_neighbour, old_shear, new_start, new_neighbour, new_shear):
    """Copy the contact history (all columns) of pairs present in both lists (rows sorted: a merge)."""
    for i in prange(new_start.shape[0] - 1):
        p = old_start[i]
        p_end = old_start[i + 1] if i + 1 < old_start.shape[0] else p
        for k in range(new_start[i], new_start[i + 1]):
            j = new_neighbour[k]
            while p < p_end and old_neighbour[p] < j:
                p += 1
            if p < p_end and old_neighbour[p] == j:
                for c in range(new_shear.shape[1]):
                    new_shear[k, c] = old_shear[p, c]
            else:
                for c in range(new_shear.shape[1]):
                    new_shear[k, c] = 0.0


@njit(cache=True)
def reverse_list(row_start, neighbour, n_spheres):
    """Transposed list: for each sphere j, the pair indices k with ``neighbour[k] == j``."""
    start = np.zeros(n_spheres + 1, dtype=np.int64)
    for k in range(neighbour.shape[0]):
        start[neighbour[k] + 1] += 1
    for s in range(n_spheres):
        start[s + 1] += start[s]
    fill = start[:-1].copy()
    pairs = np.empty(neighbour.shape[0], dtype=np.int64)
    for i in range(row_start.shape[0] - 1):
        for k in range(row_start[i], row_start[i + 1]):
            j = neighbour[k]
            pairs[fill[j]] = k
            fill[j] += 1
    return start, pairs


@njit(cache=True, parallel=True)
def max_displacement_sq(sphere_position, reference, n_rows, box_length, periodic):
    """Largest squared displacement (m^2) of the first ``n_rows`` spheres since ``reference``."""
    worst = np.zeros(n_rows)
    for s in prange(n_rows):
        d2 = 0.0
        for a in range(3):
            d = sphere_position[s, a] - reference[s, a]
            if periodic[a]:
                d -= box_length[a] * np.floor(d / box_length[a] + 0.5)
            d2 += d * d
        worst[s] = d2
    return worst.max() if n_rows > 0 else 0.0
