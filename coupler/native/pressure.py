"""Variable-density pressure Poisson equation of the fractional step (Eqs. (A.4.1)-(A.4.9)).

    div( (1/rho) grad phi ) = div(u^F) / dt,       phi = P^{n+1} - P^n          (A.4.1), (A.4.2)

discretised on the cell centres with face densities 2 / (rho_i + rho_nb) (A.4.3)-(A.4.5).
Three solvers of the same discrete system:

* ``sor``: red-black successive over-relaxation (A.4.9), numba parallel;
* ``multigrid``: conjugate gradients preconditioned by one geometric multigrid V-cycle
  (symmetric red-black Gauss-Seidel smoothing, cell-block aggregation, coarse face
  coefficients summed over the block face and halved along the normal);
* ``fft``: exact solve by fast Fourier / cosine / sine transforms, valid only when the face
  coefficients are uniform per axis (uniform density: no free surface, no solid).

Boundaries: walls, inflow and outflow faces are Neumann (the normal velocity there is set by
the boundary, not by the pressure); the open atmosphere is Dirichlet ``phi = 0`` on the face.
Without a Dirichlet face the system is singular: the right side is projected to zero mean
and the solution returned with zero mean.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba
import numpy as np
import numpy.typing as npt
import scipy.fft
import scipy.sparse
import scipy.sparse.linalg

from coupler.errors import CouplerError
from coupler.native import pressure_kernels as pk
from coupler.native.grid import Grid
from coupler.native.threads import SERIAL_CELLS, limited_threads, threads_for_pressure

__all__ = [
    "PoissonProblem",
    "PressureReport",
    "PRESSURE_SOLVERS",
    "assemble_sparse",
    "solve_pressure",
    "solve_sor",
    "solve_multigrid_cg",
    "solve_fft",
    "optimal_sor_omega",
]

FloatArray = npt.NDArray[np.float64]
PRESSURE_SOLVERS = ("sor", "multigrid", "fft")


@dataclass
class PressureReport:
    """What one pressure solve did: ``solver``, ``iterations``, final relative ``residual``
    ``||b - L phi|| / ||b||``, wall ``seconds`` and the fractional-step ``stage`` it belongs to
    (``"final"``, or ``"inner"`` for the inner Heun stage)."""

    solver: str
    iterations: int
    residual: float
    seconds: float
    stage: str = "final"


@dataclass
class PoissonProblem:
    """The discrete operator ``L`` of (A.4.1): face coefficients and boundary flags.

    Parameters
    ----------
    cx, cy, cz : arrays
        Face coefficients ``2 / ((rho_i + rho_nb) h^2)`` (m3/kg/m2) at x-, y- and z-faces,
        shapes ``(nx+1, ny, nz)``, ``(nx, ny+1, nz)``, ``(nx, ny, nz+1)``.
    periodic : (3,) bool
    dirichlet : (6,) bool
        ``phi = 0`` on the face, order x_min, x_max, y_min, y_max, z_min, z_max.
    uniform : bool
        True when every coefficient along an axis is the same (the FFT solve is exact).
    """

    cx: FloatArray
    cy: FloatArray
    cz: FloatArray
    periodic: np.ndarray
    dirichlet: np.ndarray
    uniform: bool = False
    # multigrid hierarchy of this operator, built on the first multigrid solve and reused
    # (the two solves of a Heun step share one operator)
    hierarchy: object = field(default=None, repr=False, compare=False)

    @classmethod
    def from_density(
        cls,
        grid: Grid,
        rho_ccc: FloatArray,
        dirichlet: tuple[bool, bool, bool, bool, bool, bool],
    ) -> PoissonProblem:
        """Build the operator of Eqs. (A.4.3)-(A.4.5) from the cell density (kg/m3).

        Boundary faces take the density of their cell; periodic faces the mean of the two
        end cells, so the last face coefficient equals the first.
        """
        coeffs = []
        for axis in range(3):
            h = grid.spacing[axis]
            n = grid.shape[axis]
            shape = list(rho_ccc.shape)
            shape[axis] += 1
            rho_face = np.empty(shape)
            inner = [slice(None)] * 3
            inner[axis] = slice(1, n)
            lo = [slice(None)] * 3
            lo[axis] = slice(0, n - 1)
            hi = [slice(None)] * 3
            hi[axis] = slice(1, n)
            rho_face[tuple(inner)] = 0.5 * (rho_ccc[tuple(lo)] + rho_ccc[tuple(hi)])
            first = [slice(None)] * 3
            first[axis] = slice(0, 1)
            last = [slice(None)] * 3
            last[axis] = slice(n, n + 1)
            cell_first = [slice(None)] * 3
            cell_first[axis] = slice(0, 1)
            cell_last = [slice(None)] * 3
            cell_last[axis] = slice(n - 1, n)
            if grid.periodic[axis]:
                wrap = 0.5 * (rho_ccc[tuple(cell_first)] + rho_ccc[tuple(cell_last)])
                rho_face[tuple(first)] = wrap
                rho_face[tuple(last)] = wrap
            else:
                rho_face[tuple(first)] = rho_ccc[tuple(cell_first)]
                rho_face[tuple(last)] = rho_ccc[tuple(cell_last)]
            coeffs.append(1.0 / (rho_face * h * h))
        first_rho = rho_ccc.flat[0]
        uniform = bool(np.all(rho_ccc == first_rho))
        return cls(
            coeffs[0],
            coeffs[1],
            coeffs[2],
            np.array(grid.periodic, dtype=np.int64),
            np.array(dirichlet, dtype=np.int64),
            uniform,
        )

    @property
    def shape(self) -> tuple[int, int, int]:
        nx = self.cx.shape[0] - 1
        ny = self.cy.shape[1] - 1
        nz = self.cz.shape[2] - 1
        return nx, ny, nz

    @property
    def singular(self) -> bool:
        """True without a Dirichlet face (phi is defined up to a constant)."""
        return not bool(np.any(self.dirichlet))

    def apply(self, phi: FloatArray) -> FloatArray:
        """``L phi``."""
        out = np.empty_like(phi)
        pk.apply_laplacian(phi, self.cx, self.cy, self.cz, self.periodic, self.dirichlet, out)
        return out


def assemble_sparse(problem: PoissonProblem) -> scipy.sparse.csr_matrix:
    """The matrix of ``L`` (C order of the cell index) - for tests and inspection only."""
    nx, ny, nz = problem.shape
    n = nx * ny * nz
    index = np.arange(n).reshape(nx, ny, nz)
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    diag = np.zeros((nx, ny, nz))
    for axis, coeff in enumerate((problem.cx, problem.cy, problem.cz)):
        m = (nx, ny, nz)[axis]
        per = bool(problem.periodic[axis])
        for side, step in ((0, -1), (1, +1)):
            face = np.take(coeff, np.arange(m) + side, axis=axis)
            cell = np.arange(m)
            nb = cell + step
            if per:
                nb = nb % m
                valid = np.ones(m, dtype=bool)
            else:
                valid = (nb >= 0) & (nb < m)
                boundary_cell = np.nonzero(~valid)[0]
                if problem.dirichlet[2 * axis + side] and boundary_cell.size:
                    sl = [slice(None)] * 3
                    sl[axis] = boundary_cell
                    diag[tuple(sl)] -= 2.0 * face[tuple(sl)]
            sl_c = [slice(None)] * 3
            sl_c[axis] = cell[valid]
            sl_nb = [slice(None)] * 3
            sl_nb[axis] = nb[valid]
            weights = face[tuple(sl_c)]
            rows.append(index[tuple(sl_c)].ravel())
            cols.append(index[tuple(sl_nb)].ravel())
            vals.append(weights.ravel())
            diag[tuple(sl_c)] -= weights
    rows.append(index.ravel())
    cols.append(index.ravel())
    vals.append(diag.ravel())
    return scipy.sparse.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )


def _serial_level(shape: tuple[int, ...]) -> bool:
    """Whether a multigrid level of ``shape`` should run on one numba thread while more are
    set: below :data:`coupler.native.threads.SERIAL_CELLS` cells. Every parallel region ends in
    a barrier; on the coarse levels (a few thousand cells) that wait costs more than the work,
    and on a busy 2-core machine each one can cost a scheduler slice (milliseconds)."""
    return numba.get_num_threads() > 1 and int(np.prod(shape)) < SERIAL_CELLS


def _prepare_rhs(problem: PoissonProblem, rhs: FloatArray) -> tuple[FloatArray, float]:
    b = np.ascontiguousarray(rhs, dtype=np.float64)
    if problem.singular:
        b = b - b.mean()
    return b, float(np.sqrt(np.sum(b * b)))


def optimal_sor_omega(problem: PoissonProblem) -> float:
    """Over-relaxation factor ``2 / (1 + sqrt(1 - rho_J^2))`` from the Jacobi spectral radius
    ``rho_J`` of the constant-coefficient operator with the same shape and boundaries."""
    num = 0.0
    den = 0.0
    for axis, coeff in enumerate((problem.cx, problem.cy, problem.cz)):
        n = problem.shape[axis]
        c = float(np.mean(coeff))
        if problem.periodic[axis] and n == 1:
            continue
        if problem.periodic[axis]:
            lam = np.cos(2.0 * np.pi / n) if n > 1 else 1.0
        elif problem.dirichlet[2 * axis] and problem.dirichlet[2 * axis + 1]:
            lam = np.cos(np.pi / (n + 1))
        elif problem.dirichlet[2 * axis] or problem.dirichlet[2 * axis + 1]:
            lam = np.cos(np.pi / (2 * n + 1))
        else:
            lam = np.cos(np.pi / n) if n > 1 else 1.0
        num += 2.0 * c * lam
        den += 2.0 * c
    rho_j = min(num / den, 1.0 - 1e-12)
    return 2.0 / (1.0 + np.sqrt(1.0 - rho_j * rho_j))


def solve_sor(
    problem: PoissonProblem,
    rhs: FloatArray,
    phi: FloatArray | None = None,
    tolerance: float = 1e-8,
    max_iterations: int = 10000,
    omega: float | None = None,
    check_every: int = 10,
) -> tuple[FloatArray, PressureReport]:
    """Red-black SOR (Eq. (A.4.9)) to the relative residual ``tolerance``.

    Parameters
    ----------
    problem : PoissonProblem
    rhs : (nx, ny, nz) array
        ``div(u^F) / dt`` (1/s2).
    phi : array or None
        Initial guess (Pa), updated in place when given.
    tolerance : float
        Relative residual ``||b - L phi||_2 / ||b||_2`` to reach.
    max_iterations : int
        Full (red + black) sweeps allowed; exceeding them raises CouplerError.
    omega : float or None
        Over-relaxation factor, None for :func:`optimal_sor_omega`.
    check_every : int
        Sweeps between residual evaluations.

    Returns
    -------
    phi, PressureReport
    """
    start = time.perf_counter()
    b, norm_b = _prepare_rhs(problem, rhs)
    phi = np.zeros_like(b) if phi is None else phi
    if norm_b == 0.0:
        phi[...] = 0.0
        return phi, PressureReport("sor", 0, 0.0, time.perf_counter() - start)
    w = optimal_sor_omega(problem) if omega is None else omega
    r = np.empty_like(b)
    args = (problem.cx, problem.cy, problem.cz, problem.periodic, problem.dirichlet)
    iterations = 0
    rel = np.sqrt(pk.residual(phi, b, *args, r)) / norm_b
    if rel > 1.0:
        # a warm start worse than zero: start from zero (see solve_multigrid_cg)
        phi[...] = 0.0
        rel = 1.0
    while rel > tolerance:
        if iterations >= max_iterations:
            raise CouplerError(
                f"pressure: SOR did not reach the relative residual {tolerance:g} in {max_iterations} "
                f"sweeps (reached {rel:.3g}); raise fluid.pressure_max_iterations or use the multigrid solver"
            )
        for _ in range(check_every):
            pk.sor_colour_sweep(phi, b, *args, w, 0)
            pk.sor_colour_sweep(phi, b, *args, w, 1)
        iterations += check_every
        rel = np.sqrt(pk.residual(phi, b, *args, r)) / norm_b
    if problem.singular:
        phi -= phi.mean()
    return phi, PressureReport("sor", iterations, float(rel), time.perf_counter() - start)


@dataclass
class _Level:
    problem: PoissonProblem
    factors: tuple[int, int, int]  # nominal coarsening factor to the next level, per axis
    starts: tuple[np.ndarray, np.ndarray, np.ndarray]  # first fine cell of each coarse cell
    counts: tuple[np.ndarray, np.ndarray, np.ndarray]  # fine cells per coarse cell


def _blocks(n: int, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of cells (the last one alone when n is odd) or single cells for factor 1."""
    starts = np.arange(0, n, factor)
    counts = np.diff(np.append(starts, n))
    return starts, counts


def _coarsen(problem: PoissonProblem) -> tuple[PoissonProblem, _Level] | None:
    shape = problem.shape
    factors = tuple(2 if n >= 2 else 1 for n in shape)
    if factors == (1, 1, 1):
        return None
    blocks = [_blocks(n, f) for n, f in zip(shape, factors, strict=True)]
    starts = tuple(b[0] for b in blocks)
    counts = tuple(b[1] for b in blocks)
    coeffs = []
    for axis, coeff in enumerate((problem.cx, problem.cy, problem.cz)):
        # coarse faces sit on the fine faces that bound the blocks
        faces = np.append(starts[axis], shape[axis])
        c = np.take(coeff, faces, axis=axis)
        for other in range(3):
            if other != axis:
                c = np.add.reduceat(c, starts[other], axis=other)
        transverse = np.prod([factors[o] for o in range(3) if o != axis])
        coeffs.append(np.ascontiguousarray(c / (factors[axis] ** 2 * transverse)))
    coarse = PoissonProblem(*coeffs, problem.periodic, problem.dirichlet, problem.uniform)
    return coarse, _Level(problem, factors, starts, counts)


class _Multigrid:
    """Geometric multigrid hierarchy used as a symmetric preconditioner of CG.

    Cells are aggregated in pairs per axis (a lone last cell where the count is odd);
    restriction is the block sum over the nominal block volume and prolongation the injection,
    so restriction is a constant times the transpose of prolongation and the V-cycle with
    reversed post-smoothing is symmetric, as CG needs.
    """

    def __init__(self, problem: PoissonProblem, smoothing: int = 2, coarsest_cells: int = 64) -> None:
        self.levels: list[_Level] = []
        self.smoothing = smoothing
        current = problem
        while True:
            cells = current.shape[0] * current.shape[1] * current.shape[2]
            step = _coarsen(current) if cells > coarsest_cells else None
            if step is None:
                self.levels.append(_Level(current, (1, 1, 1), (), ()))
                break
            coarse, level = step
            self.levels.append(level)
            current = coarse
        bottom = self.levels[-1].problem
        matrix = -assemble_sparse(bottom).tocsc()
        if bottom.singular:
            # a small diagonal shift keeps the (all-Neumann) bottom solve symmetric positive definite
            shift = 1e-10 * float(np.mean(matrix.diagonal()))
            matrix = (matrix + shift * scipy.sparse.identity(matrix.shape[0], format="csc")).tocsc()
        # sparse LU (single-threaded SuperLU): dense BLAS threads stall on a busy machine
        self.bottom_factor = scipy.sparse.linalg.splu(matrix)
        # work arrays per level (correction, residual), reused by every V-cycle
        self._e = [np.empty(level.problem.shape) for level in self.levels]
        self._r = [np.empty(level.problem.shape) for level in self.levels]
        self._b = [np.empty(level.problem.shape) for level in self.levels]

    def _smooth(self, problem: PoissonProblem, phi: FloatArray, b: FloatArray, order: tuple[int, int]) -> None:
        args = (problem.cx, problem.cy, problem.cz, problem.periodic, problem.dirichlet)
        for _ in range(self.smoothing):
            for colour in order:
                pk.sor_colour_sweep(phi, b, *args, 1.0, colour)

    def vcycle(self, level: int, b: FloatArray) -> FloatArray:
        """Approximate solution of ``L e = b`` by one V-cycle from ``level``.

        The returned array is a work buffer of the hierarchy: it is overwritten by the next
        V-cycle, so the caller must use it (or copy it) first.
        """
        entry = self.levels[level]
        problem = entry.problem
        if level == len(self.levels) - 1:
            return self.bottom_factor.solve((-b).ravel()).reshape(b.shape)
        e = self._e[level]
        e[...] = 0.0
        self._smooth(problem, e, b, (0, 1))
        r = self._r[level]
        pk.residual(e, b, problem.cx, problem.cy, problem.cz, problem.periodic, problem.dirichlet, r)
        fx, fy, fz = entry.factors
        rc = self._b[level + 1]
        pk.restrict_sum(r, fx, fy, fz, rc)
        rc /= fx * fy * fz
        # the coarse levels run on one thread (their parallel regions cost more than they share)
        with limited_threads(1 if _serial_level(rc.shape) else None):
            ec = self.vcycle(level + 1, rc)
        pk.prolong_add(ec, fx, fy, fz, e)
        self._smooth(problem, e, b, (1, 0))
        return e


def solve_multigrid_cg(
    problem: PoissonProblem,
    rhs: FloatArray,
    phi: FloatArray | None = None,
    tolerance: float = 1e-8,
    max_iterations: int = 500,
) -> tuple[FloatArray, PressureReport]:
    """Conjugate gradients on ``-L phi = -rhs`` preconditioned by one multigrid V-cycle.

    Parameters and returns as :func:`solve_sor`; ``iterations`` counts CG iterations
    (one V-cycle each).
    """
    start = time.perf_counter()
    b, norm_b = _prepare_rhs(problem, rhs)
    phi = np.zeros_like(b) if phi is None else phi
    if norm_b == 0.0:
        phi[...] = 0.0
        return phi, PressureReport("multigrid", 0, 0.0, time.perf_counter() - start)
    if problem.hierarchy is None:
        problem.hierarchy = _Multigrid(problem)
    mg = problem.hierarchy
    args = (problem.cx, problem.cy, problem.cz, problem.periodic, problem.dirichlet)
    r = np.empty_like(b)
    # r = rhs - L phi ; for A = -L the residual of A phi = -rhs is -r: work with s = -r
    rel = np.sqrt(pk.residual(phi, b, *args, r)) / norm_b
    if rel > 1.0:
        # a warm start worse than zero (e.g. a right side that fell to round-off): the relative
        # residual could then not be reached from it; start from zero
        phi[...] = 0.0
        rel = np.sqrt(pk.residual(phi, b, *args, r)) / norm_b
    iterations = 0
    if rel <= tolerance:
        return phi, PressureReport("multigrid", 0, float(rel), time.perf_counter() - start)
    s = -r
    neg_res = np.empty_like(b)

    def precondition(res: FloatArray) -> FloatArray:
        # z ~ A^{-1} res = -(L^{-1} res) = L^{-1}(-res)
        np.negative(res, out=neg_res)
        z = mg.vcycle(0, neg_res)
        if problem.singular:
            z -= z.mean()
        return z

    z = precondition(s)
    p = z.copy()
    sz = float(pk.dot(s, z))
    ap = np.empty_like(b)
    while True:
        pk.apply_laplacian(p, *args, ap)
        ap *= -1.0
        alpha = sz / float(pk.dot(p, ap))
        rel = float(np.sqrt(pk.cg_update(phi, s, p, ap, alpha))) / norm_b
        iterations += 1
        if rel <= tolerance:
            # confirm with the true residual (the recursive one drifts by round-off)
            rel = np.sqrt(pk.residual(phi, b, *args, r)) / norm_b
            if rel <= tolerance:
                break
            s = -r
        if iterations >= max_iterations:
            raise CouplerError(
                f"pressure: multigrid-CG did not reach the relative residual {tolerance:g} in "
                f"{max_iterations} iterations (reached {rel:.3g}); raise fluid.pressure_max_iterations or "
                "fluid.pressure_tolerance"
            )
        z = precondition(s)
        sz_new = float(pk.dot(s, z))
        beta = sz_new / sz
        sz = sz_new
        pk.cg_direction(p, z, beta)
    if problem.singular:
        phi -= phi.mean()
    return phi, PressureReport("multigrid", iterations, float(rel), time.perf_counter() - start)


def _axis_transform(problem: PoissonProblem, axis: int) -> tuple[str, int | None, FloatArray]:
    """Transform kind, DCT/DST type and eigenvalues of the 1-D operator along ``axis``."""
    n = problem.shape[axis]
    coeff = (problem.cx, problem.cy, problem.cz)[axis]
    c = float(coeff.flat[0])
    k = np.arange(n)
    lo, hi = bool(problem.dirichlet[2 * axis]), bool(problem.dirichlet[2 * axis + 1])
    if problem.periodic[axis]:
        return "fft", None, -4.0 * c * np.sin(np.pi * k / n) ** 2
    if not lo and not hi:
        return "dct", 2, -4.0 * c * np.sin(np.pi * k / (2 * n)) ** 2
    if lo and hi:
        return "dst", 2, -4.0 * c * np.sin(np.pi * (k + 1) / (2 * n)) ** 2
    if hi:
        return "dct", 4, -4.0 * c * np.sin(np.pi * (2 * k + 1) / (4 * n)) ** 2
    return "dst", 4, -4.0 * c * np.sin(np.pi * (2 * k + 1) / (4 * n)) ** 2


def solve_fft(problem: PoissonProblem, rhs: FloatArray) -> tuple[FloatArray, PressureReport]:
    """Exact solve by diagonalising ``L`` with FFT (periodic), DCT/DST-II (Neumann-Neumann,
    Dirichlet-Dirichlet) and DCT/DST-IV (mixed) along each axis.

    Raises
    ------
    CouplerError
        When the coefficients are not uniform (variable density).
    """
    start = time.perf_counter()
    if not problem.uniform:
        raise CouplerError("pressure: the FFT solver needs a uniform density (no free surface, no solid)")
    b, norm_b = _prepare_rhs(problem, rhs)
    transforms = [_axis_transform(problem, axis) for axis in range(3)]
    data: np.ndarray = b.copy()
    for axis, (kind, kind_type, _) in enumerate(transforms):
        if kind == "dct":
            data = scipy.fft.dct(data, type=kind_type, axis=axis, norm="ortho")
        elif kind == "dst":
            data = scipy.fft.dst(data, type=kind_type, axis=axis, norm="ortho")
    for axis, (kind, _, _) in enumerate(transforms):
        if kind == "fft":
            data = scipy.fft.fft(data, axis=axis)
    eig = (
        transforms[0][2][:, None, None] + transforms[1][2][None, :, None] + transforms[2][2][None, None, :]
    )
    zero = np.abs(eig) < 1e-14 * np.max(np.abs(eig))
    eig = np.where(zero, 1.0, eig)
    data = np.where(zero, 0.0, data / eig)
    for axis, (kind, _, _) in enumerate(transforms):
        if kind == "fft":
            data = scipy.fft.ifft(data, axis=axis)
    data = np.real(data) if np.iscomplexobj(data) else data
    for axis, (kind, kind_type, _) in enumerate(transforms):
        if kind == "dct":
            data = scipy.fft.idct(data, type=kind_type, axis=axis, norm="ortho")
        elif kind == "dst":
            data = scipy.fft.idst(data, type=kind_type, axis=axis, norm="ortho")
    phi = np.ascontiguousarray(data)
    r = np.empty_like(phi)
    rel = (
        np.sqrt(pk.residual(phi, b, problem.cx, problem.cy, problem.cz, problem.periodic, problem.dirichlet, r))
        / norm_b
        if norm_b > 0
        else 0.0
    )
    return phi, PressureReport("fft", 1, float(rel), time.perf_counter() - start)


def solve_pressure(
    solver: str,
    problem: PoissonProblem,
    rhs: FloatArray,
    phi: FloatArray | None = None,
    tolerance: float = 1e-8,
    max_iterations: int = 10000,
    omega: float | None = None,
) -> tuple[FloatArray, PressureReport]:
    """Dispatch to one of :data:`PRESSURE_SOLVERS` (one thread below
    :data:`coupler.native.threads.SERIAL_PRESSURE_CELLS` cells)."""
    with limited_threads(threads_for_pressure(int(np.prod(problem.shape)))):
        return _dispatch(solver, problem, rhs, phi, tolerance, max_iterations, omega)


def _dispatch(
    solver: str,
    problem: PoissonProblem,
    rhs: FloatArray,
    phi: FloatArray | None,
    tolerance: float,
    max_iterations: int,
    omega: float | None,
) -> tuple[FloatArray, PressureReport]:
    if solver == "sor":
        return solve_sor(problem, rhs, phi, tolerance, max_iterations, omega)
    if solver == "multigrid":
        return solve_multigrid_cg(problem, rhs, phi, tolerance, max_iterations)
    if solver == "fft":
        return solve_fft(problem, rhs)
    raise CouplerError(f"pressure: unknown solver '{solver}' (valid: {', '.join(PRESSURE_SOLVERS)})")
