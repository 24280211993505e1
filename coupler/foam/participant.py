"""OpenFOAM as a fluid participant: the case writer, the plugin and the exchange behind one interface.

:class:`FoamParticipant` writes the OpenFOAM case of a :class:`coupler.case.Case` (interFoam
with a free surface, pimpleFoam otherwise), wires the coupler plugin into it, starts the solver
(serial, or ``mpirun`` on ``coupling.ranks`` ranks) and drives it one step per
:meth:`~FoamParticipant.advance` through :class:`coupler.foam.exchange.FoamExchange`.

One advance, ``advance(dt)``:

1. the solid last written (``solid_fraction``, ``solid_velocity``, ``solid_density``,
   ``solid_limit``) goes to OpenFOAM in one SOLID message, only the covered cells, with the step
   ``dt`` in its meta; the plugin applies it with ``Time::setDeltaT`` before the step (as the
   preCICE OpenFOAM adapter does), so OpenFOAM takes exactly one step of ``dt``;
2. OpenFOAM steps and sends its state: ``U`` of every cell, ``rho`` (interFoam), and in the
   covered cells the force density (Eq. (A.3.43)) and the momentum the solid took out
   (``reset_force``). The ``couplerSolidReset`` fvOption forces the momentum matrix before the
   predictor and before ``H()`` feeds the pressure equation (``constrain(UEqn)``): the row of a
   limit cell becomes ``U = Us``, a blended row is relaxed towards ``Us`` so that ``H/A`` is
   Eq. (A.3.70) applied to it. The pressure thus sees the solid, as the native fluid's
   projection of its reset prediction does (direct forcing, Uhlmann 2005); after every
   corrector the limit cells are reset to ``Us`` again. On pimpleFoam the limit row is incremental
   (``HbyA = Us + grad(p^n)/A``), as the native projection of a reset prediction that carries
   ``-grad P^n``, so no pressure-driven flux leaks through the grain
   (``foam_plugin/couplerSolidReset.H``, ``incremental``).

A fluid-only participant (``coupled=False``) runs on OpenFOAM's own clock
(:attr:`own_clock`): ``advance(dt)`` sends ``until time + dt`` and OpenFOAM takes its own steps
there without exchanging -- ``adjustTimeStep`` with ``maxCo = maxAlphaCo = time.cfl``, or the
fixed ``time.dt`` -- the last one shortened to land on it, then sends its state once. The loop
asks for one advance per output interval, so a fluid-only run costs one round trip per frame
instead of one per step. OpenFOAM keeps writing its own time folders every ``output.interval``
(``phi`` included; reconstructed at the end on several ranks), there is no reset fvOption and
the fixed bed is cut out of the mesh (a staircase of whole cells). While OpenFOAM steps, a
solver log that keeps growing counts as alive (:meth:`FoamExchange.watch_log`), so a stopped or
hung solver is reported after ``coupling.timeout`` of silence whatever the interval. A speed
above ``fluid.max_velocity`` at an output time ends the run (a blow-up; frames kept).

The cell fields the loop reads at output times only (``pressure``, ``alpha_water``, ``nu_t``)
are pulled on demand (a FIELDS message, one round trip), so the per-step message stays small.
:meth:`get_state` asks OpenFOAM to write its time folder now (a WRITE message) and
:meth:`set_state` restarts the solver from it (``startFrom startTime``), decomposed cases
included.

What the stress form contains (``force_density``, N/m3)
--------------------------------------------------------
interFoam: ``-grad p + div(2 mu_eff S)`` with interFoam's static pressure ``p = p_rgh + rho g.h``,
so the hydrostatic part, hence the buoyancy, is in ``-grad p``. pimpleFoam solves a kinematic
``p`` without gravity: the plugin forms ``-rho_f grad p + div(2 mu_eff S) - rho_f g`` (the last
term is the hydrostatic gradient ``-grad(rho_f g.x)`` the solver leaves out; a driving
acceleration's pressure gradient is not in it). ``pressure`` is accordingly interFoam's ``p`` and
pimpleFoam's ``rho_f p + rho_f g.x`` (Pa, both zero-referenced as interFoam's ``p``).

The exchange force (``reset_force``, N)
---------------------------------------
The residual of the unconstrained momentum row at ``U = Us``: per limit cell
``rho_f V (H* - A Us) + rho_f V A (U_c - Us)`` (``H*``, ``A`` of the row before it was replaced;
``U_c`` the last corrector's velocity, so the second term is ``-rho_f V grad p``; with the
incremental row the first term takes ``-rho_f V grad p^n`` and the second ``rho_f V (grad p^n -
grad p^{n+1})``, the same sum), about
``rho_f V (u* - Us) / dt`` with ``u*`` the velocity the free row would have given, the native
reset's momentum; per blended cell the relaxation's own force ``rho_f V k (U_c - Us)``
(``foam_plugin/couplerSolidReset.H``; ``rho_f`` is in the matrix on interFoam).
On both solvers the one-fluid in a solid cell carries its own weight
balanced by the hydrostatic pressure (interFoam) or carries neither (pimpleFoam), so the body's
fluid force is ``sum(reset_force) - g sum(alpha rho_f V)`` on both (the orchestrator's
``coupling.force_model = "exchange"``).
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.case import Case
from coupler.coupling.participant import FluidParticipant, Lattice
from coupler.errors import CaseError, CouplerError, ExternalCodeError
from coupler.foam.case_writer import FoamCase, write_coupling, write_foam_case
from coupler.foam.dictionary import read_foam_file, write_foam_file
from coupler.foam.exchange import FoamExchange, FoamGeometry, FoamState
from coupler.foam.run import prepare_mesh
from coupler.foam.runner import end_with_parent, foam_environment, mpirun_prefix, run_foam_program

__all__ = ["DEFAULT_TIMEOUT", "LATTICE_TOLERANCE", "FoamParticipant", "box_lattice"]

FloatArray = npt.NDArray[np.float64]

#: Exchange timeout without ``coupling.timeout`` (s): longest silence of either end.
DEFAULT_TIMEOUT = 60.0
#: Largest distance of a cell centre from its lattice point, in cell sizes.
LATTICE_TOLERANCE = 1e-9

_SCALAR_WRITES = ("solid_fraction", "solid_density", "solid_limit")


def box_lattice(case: Case) -> Lattice:
    """The lattice of the case's box cells (centres; ``order`` left to the participant)."""
    lower = np.asarray(case.domain.lower, dtype=np.float64)
    shape = tuple(int(n) for n in case.domain.shape)
    spacing = (np.asarray(case.domain.upper, dtype=np.float64) - lower) / np.asarray(shape)
    return Lattice(origin=lower + 0.5 * spacing, spacing=spacing, shape=shape,  # type: ignore[arg-type]
                   periodic=tuple(bool(p) for p in case.boundaries.periodic))  # type: ignore[arg-type]


def _lattice_order(lattice: Lattice, geometry: FoamGeometry, where: str) -> npt.NDArray[np.int64]:
    """Flat C-order lattice index of each OpenFOAM cell; refuses cells off the lattice."""
    centres = geometry.centres
    rel = (centres - lattice.origin) / lattice.spacing
    index = np.rint(rel).astype(np.int64)
    off = float(np.max(np.abs(rel - index))) if len(rel) else 0.0
    shape = np.asarray(lattice.shape)
    if off > LATTICE_TOLERANCE or np.any(index < 0) or np.any(index >= shape):
        raise ExternalCodeError(f"{where}: OpenFOAM's mesh is not the case's box lattice (a cell centre lies "
                                f"{off:.3g} cells off it, or outside {tuple(shape)})")
    volumes = geometry.volumes
    if np.max(np.abs(volumes / lattice.cell_volume - 1.0)) > 1e-9:
        raise ExternalCodeError(f"{where}: OpenFOAM's cell volumes differ from the lattice's "
                                f"{lattice.cell_volume:.6g} m3 (not a uniform box mesh)")
    flat = np.ravel_multi_index(tuple(index.T), lattice.shape)
    if np.unique(flat).size != flat.size:
        raise ExternalCodeError(f"{where}: two OpenFOAM cells share one lattice location (not a box mesh)")
    return flat.astype(np.int64)


class FoamParticipant(FluidParticipant):
    """OpenFOAM v1912 (interFoam or pimpleFoam with the coupler plugin) as a fluid participant.

    Parameters
    ----------
    work_dir : path
        Folder of the run: the OpenFOAM case goes to ``work_dir/foam`` (logs ``log.<program>``).
    coupled : bool
        True: the reset fvOption and the solid fields are wired in, the bed stays in the mesh
        (the orchestrator sends it as solid at rest). False: a fluid-only run (bed cut out).
    plugin : path, optional
        ``libcouplerFoam.so`` (default: built or found by :func:`coupler.foam.setup.ensure_plugin`).
    timeout : float, optional
        Exchange timeout (s): longest wait for OpenFOAM, and OpenFOAM's for this end (default
        ``coupling.timeout``, else :data:`DEFAULT_TIMEOUT`).
    """

    engine = "openfoam"

    def __init__(self, work_dir: str | os.PathLike[str], *, coupled: bool = True,
                 plugin: str | os.PathLike[str] | None = None, timeout: float | None = None) -> None:
        self.work_dir = Path(work_dir).resolve()
        self.coupled = bool(coupled)
        self.own_clock = not self.coupled
        self.max_speed = 0.0
        self._plugin = Path(plugin) if plugin is not None else None
        self._timeout = timeout
        self.time = 0.0
        self.case: Case | None = None
        self.foam_case: FoamCase | None = None
        self.geometry: FoamGeometry | None = None
        self.state: FoamState | None = None
        self.log_path: Path | None = None
        self._exchange: FoamExchange | None = None
        self._process: subprocess.Popen[bytes] | None = None
        self._lattice: Lattice | None = None
        self._order: npt.NDArray[np.int64] | None = None
        self._inverse: npt.NDArray[np.int64] | None = None
        self._solid: dict[str, FloatArray] = {}
        self._cell_fields: dict[str, FloatArray] | None = None
        self._cell_fields_time = math.nan
        self._exchange_dir: Path | None = None
        self._own_exchange_dir = False
        self._finalized = False

    # -- set-up ------------------------------------------------------------------------------

    @property
    def timeout(self) -> float:
        """The exchange timeout (s)."""
        if self._timeout is not None:
            return float(self._timeout)
        if self.case is not None and self.case.coupling.timeout is not None:
            return float(self.case.coupling.timeout)
        return DEFAULT_TIMEOUT

    @property
    def ranks(self) -> int:
        assert self.case is not None
        return int(self.case.coupling.ranks)

    def initialize(self, case: Case) -> None:
        """Write the OpenFOAM case, build the mesh, start the solver and connect (time 0).

        Raises
        ------
        CaseError
            For a case OpenFOAM cannot run (one line naming the key).
        ExternalCodeError
            If an OpenFOAM program fails or the solver does not connect within the timeout.
        """
        if case.fluid is None:
            raise CaseError(f"{case.source_path}: fluid: the OpenFOAM participant needs a [fluid] table")
        if self.coupled and case.coupling.reset not in ("auto", "limit", "blend"):  # pragma: no cover
            raise CaseError(f"{case.source_path}: coupling.reset: {case.coupling.reset!r} unknown")
        self.case = case
        if self._plugin is None:
            from coupler.foam.setup import ensure_plugin

            self._plugin = ensure_plugin()
        if not self._plugin.is_file():
            raise CouplerError(f"{self._plugin}: the coupler OpenFOAM plugin is missing (run `coupler setup`)")
        self.work_dir.mkdir(parents=True, exist_ok=True)
        self.foam_case = write_foam_case(case, self.work_dir / "foam", write_format="binary", ranks=self.ranks,
                                         overwrite=True, cut_bed=not self.coupled)
        self._open_exchange()
        prepare_mesh(self.foam_case, timeout=max(self.timeout, 120.0))
        if self.ranks > 1:
            run_foam_program("decomposePar", self.foam_case.path, ["-force"], timeout=max(self.timeout, 120.0))
        self._start_solver()
        lattice = box_lattice(case)
        assert self.geometry is not None
        self._order = _lattice_order(lattice, self.geometry, str(self.foam_case.path))
        if self.coupled and self._order.size != lattice.size:
            raise ExternalCodeError(f"{self.foam_case.path}: OpenFOAM has {self._order.size} cells, the box "
                                    f"lattice {lattice.size}: a coupled run needs the whole box")
        self._lattice = Lattice(origin=lattice.origin, spacing=lattice.spacing, shape=lattice.shape,
                                periodic=lattice.periodic, component=None, order=self._order)
        n = self._order.size
        if n == lattice.size:
            self._inverse = np.empty_like(self._order)
            self._inverse[self._order] = np.arange(n)
        self._solid = {"solid_fraction": np.zeros(n), "solid_velocity": np.zeros((n, 3))}
        self.time = float(self.geometry.start_time)

    def _fields(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(per-step fields, fields on request) for the solver and the coupling."""
        assert self.foam_case is not None and self.case is not None
        interfoam = self.foam_case.free_surface
        step = ["U"] + (["rho"] if interfoam else [])
        if self.coupled:
            step += ["forceDensity", "resetForce"]
        on_request = ["U", "p"] + (["alpha.water"] if interfoam else [])
        if self.case.turbulence.model == "smagorinsky":
            on_request.append("nut")
        return tuple(step), tuple(on_request)

    def _open_exchange(self) -> None:
        """A new exchange end (new token) and its function object in ``controlDict``."""
        assert self.case is not None and self.foam_case is not None and self._plugin is not None
        if self._exchange_dir is None:
            folder = self.work_dir / "exchange"
            if len(str(folder / "coupler.sock")) > 100:  # AF_UNIX path limit: a short private folder
                folder = Path(tempfile.mkdtemp(prefix="coupler-foam-"))
                self._own_exchange_dir = True
            self._exchange_dir = folder
        step, on_request = self._fields()
        self._exchange = FoamExchange(self.case.coupling.transport, self._exchange_dir, n_ranks=self.ranks,
                                      timeout=self.timeout, fields=step, output_fields=on_request)
        entry = self._exchange.function_object(self._plugin)
        water = self.case.fluids.water
        entry["rhoFluid"] = float(water.density)
        entry["nuFluid"] = float(water.viscosity)
        entry["gravity"] = [float(g) for g in self.case.domain.gravity]
        reset = None
        if self.coupled:
            reset = {"auto": "field", "limit": "limit", "blend": "blend"}[self.case.coupling.reset]
        write_coupling(self.foam_case, self.case, plugin=self._plugin, function_object=entry, reset=reset,
                       orchestrated=not self.own_clock)

    def _start_solver(self) -> None:
        """Start the solver in its own process group, attach the exchange, accept every rank."""
        assert self.foam_case is not None and self._exchange is not None
        case_dir = self.foam_case.path
        env = dict(foam_environment(), PWD=str(case_dir))
        exe = shutil.which(self.foam_case.solver, path=env.get("PATH"))
        if exe is None:
            raise CouplerError(f"{self.foam_case.solver}: OpenFOAM solver not found; run 'coupler setup'")
        cmd = [exe, "-case", str(case_dir)]
        if self.ranks > 1:
            # the exchange's tcp transport listens in this namespace: no network namespace of its own then
            isolate = self.case is None or self.case.coupling.transport != "tcp"
            cmd = [*mpirun_prefix(self.ranks, env, isolate=isolate), *cmd, "-parallel"]
        self.log_path = case_dir / f"log.{self.foam_case.solver}"
        with open(self.log_path, "ab") as log:
            self._process = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=case_dir,
                                             start_new_session=True, preexec_fn=end_with_parent())
        self._exchange.attach(self._process, self.log_path)
        try:
            self.geometry = self._exchange.accept()
        except BaseException:
            self._kill()
            raise

    # -- lattice -------------------------------------------------------------------------------

    def lattices(self) -> dict[str, Lattice]:
        """``{"cell": lattice}``: the box cell centres, ``order`` = each OpenFOAM cell's lattice index."""
        return {"cell": self.cell_lattice()}

    def cell_lattice(self) -> Lattice:
        if self._lattice is None:
            raise CouplerError("openfoam: initialize() must come first (no mesh yet)")
        return self._lattice

    def _to_engine(self, values: npt.ArrayLike, vector: bool, name: str) -> FloatArray:
        lattice = self.cell_lattice()
        assert self._order is not None
        arr = np.asarray(values, dtype=np.float64)
        want = lattice.shape + ((3,) if vector else ())
        if arr.shape != want:
            raise CouplerError(f"openfoam: {name}['cell'] has shape {arr.shape}, expected {want}")
        if not np.all(np.isfinite(arr)):
            raise CouplerError(f"openfoam: {name}['cell'] holds a value that is not finite")
        flat = arr.reshape((lattice.size, 3) if vector else (lattice.size,))
        return np.take(flat, self._order, axis=0)  # 5x faster than flat[order] for (N, 3) rows

    def _to_lattice(self, values: FloatArray, fill: float = 0.0) -> FloatArray:
        lattice = self.cell_lattice()
        assert self._order is not None
        tail = values.shape[1:]
        if self._inverse is not None:  # the whole box: a permutation
            return np.take(values, self._inverse, axis=0).reshape(lattice.shape + tail)
        out = np.full((lattice.size, *tail), fill, dtype=np.float64)
        out[self._order] = values
        return out.reshape(lattice.shape + tail)

    # -- exchange ------------------------------------------------------------------------------

    def write(self, name: str, values: Any) -> None:
        """Set ``solid_fraction``, ``solid_velocity``, ``solid_density`` or ``solid_limit`` (``{"cell": array}``).

        The arrays are in lattice (i, j, k) order; they reach OpenFOAM with the next :meth:`advance`.
        """
        self.check_name(name, writing=True)
        if not isinstance(values, dict) or set(values) != {"cell"}:
            raise CouplerError(f"openfoam: {name}: expected {{'cell': array}}, got "
                               f"{sorted(values) if isinstance(values, dict) else type(values).__name__}")
        flat = self._to_engine(values["cell"], name == "solid_velocity", name)
        if name == "solid_fraction" and not (np.all(flat >= 0.0) and np.all(flat <= 1.0)):
            raise CouplerError("openfoam: solid_fraction must lie in [0, 1]")
        if name == "solid_density" and np.any(flat < 0.0):
            raise CouplerError("openfoam: solid_density must be >= 0 kg/m3")
        self._solid[name] = flat

    def advance(self, dt: float) -> float:
        """One OpenFOAM step of exactly ``dt`` (s) with the solid last written; returns the new time (s).

        Raises
        ------
        ExternalCodeError
            If OpenFOAM fails (one line with its message and the log), dies, or stays silent for
            the timeout; the solver is then killed.
        """
        if self._exchange is None or self.geometry is None:
            raise CouplerError("openfoam: initialize() must come first")
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise CouplerError(f"openfoam: advance: dt must be a finite number > 0 s, got {dt}")
        solid = self._solid
        alpha = solid["solid_fraction"]
        density = solid.get("solid_density") if self.coupled else None
        limit = solid.get("solid_limit") if self.coupled and self.case is not None and \
            self.case.coupling.reset == "auto" else None
        if density is not None and np.any(density[alpha > 0] <= 0.0):
            raise CouplerError("openfoam: solid_density must be > 0 kg/m3 wherever solid_fraction > 0")
        if self.own_clock:
            return self._advance_own_clock(dt)
        try:
            self._exchange.send_solid(alpha if self.coupled else np.zeros_like(alpha),
                                      solid["solid_velocity"], solid_density=density, solid_limit=limit,
                                      delta_t=dt)
            state = self._exchange.receive()
        except ExternalCodeError:
            self._kill()
            raise
        if state is None:
            self._kill()
            raise ExternalCodeError(f"OpenFOAM ended at its end time before t = {self.time + dt:g} s "
                                    f"(log {self.log_path})")
        expected = self.time + dt
        if abs(state.time - expected) > 1e-12 * max(1.0, abs(expected)):
            raise ExternalCodeError(f"OpenFOAM reached t = {state.time!r} s, coupler asked for {expected!r} s "
                                    f"(deltaT not applied: is adjustTimeStep on?)")
        self.state = state
        self.time = state.time
        return self.time

    def _advance_own_clock(self, dt: float) -> float:
        """OpenFOAM's own steps to ``time + dt`` (fluid-only), one exchange at the end; the new time (s)."""
        assert self._exchange is not None and self.case is not None
        target = self.time + dt
        fixed = self.case.time.dt
        n = self.geometry.n_cells if self.geometry is not None else 0
        self._exchange.watch_log(True)
        try:
            self._exchange.send_solid(np.zeros(n), np.zeros((n, 3)), delta_t=None if fixed is None else float(fixed),
                                      until=target)
            state = self._exchange.receive()
        except ExternalCodeError:
            self._kill()
            raise
        finally:
            self._exchange.watch_log(False)
        if state is None:
            self._kill()
            raise ExternalCodeError(f"OpenFOAM ended at its end time before t = {target:g} s (log {self.log_path})")
        if abs(state.time - target) > 1e-9 * dt:
            raise ExternalCodeError(f"OpenFOAM reached t = {state.time!r} s, coupler asked it to step to {target!r} s")
        self.state = state
        self.time = state.time
        u = state.fields["U"]
        speed = float(np.sqrt(np.max(np.einsum("ij,ij->i", u, u)))) if len(u) else 0.0
        self.max_speed = max(self.max_speed, speed)
        if speed > self.case.fluid.max_velocity:  # NaN passes here: the loop's finite check reports it
            raise CouplerError(f"{self.case.source_path}: fluid.max_velocity: OpenFOAM reached {speed:.3g} m/s at "
                               f"t = {self.time:.4g} s, above the bound {self.case.fluid.max_velocity:g} m/s (blow-up; "
                               f"lower time.cfl or time.dt, or refine)")
        return self.time

    def read(self, name: str) -> Any:
        """A quantity of :data:`~coupler.coupling.participant.FLUID_READ` on the lattice.

        ``reset_force``, ``force_density``, ``fluid_density``: ``{"cell": array}``; the cell fields
        ``cell_velocity`` (lattice + (3,)), ``pressure`` (Pa), ``alpha_water``, ``nu_t``: arrays
        of the lattice shape. Cells cut out of the mesh (a fluid-only run's bed) read 0.
        """
        self.check_name(name)
        assert self.case is not None and self.foam_case is not None
        n = self.geometry.n_cells if self.geometry is not None else 0
        state = self.state
        if name in ("reset_force", "force_density"):
            key = "resetForce" if name == "reset_force" else "forceDensity"
            values = state.fields[key] if state is not None and key in state.fields else np.zeros((n, 3))
            return {"cell": self._to_lattice(values)}
        if name == "fluid_density":
            if self.foam_case.free_surface:
                rho = state.fields["rho"] if state is not None and "rho" in state.fields else self._pull()["rho"]
            else:
                rho = np.full(n, float(self.case.fluids.water.density))
            return {"cell": self._to_lattice(rho)}
        if name == "cell_velocity":
            u = state.fields["U"] if state is not None and "U" in state.fields else self._pull()["U"]
            return self._to_lattice(u)
        fields = self._pull()
        if name == "pressure":
            return self._to_lattice(fields["pressure"])
        if name == "alpha_water":
            return self._to_lattice(fields.get("alpha.water", np.ones(n)))
        return self._to_lattice(fields.get("nut", np.zeros(n)))  # nu_t

    def _pull(self) -> dict[str, FloatArray]:
        """The on-request fields at the current time (one FIELDS round trip per time)."""
        if self._cell_fields is not None and self._cell_fields_time == self.time:
            return self._cell_fields
        assert self._exchange is not None and self.case is not None and self.foam_case is not None
        try:
            fields = self._exchange.request_fields()
        except ExternalCodeError:
            self._kill()
            raise
        water = self.case.fluids.water
        if self.foam_case.free_surface:
            alpha = np.clip(fields["alpha.water"], 0.0, 1.0)  # MULES' bounded undershoots (1e-8) read 0
            fields["alpha.water"] = alpha
            fields["rho"] = alpha * water.density + (1.0 - alpha) * self.case.fluids.air.density
            fields["pressure"] = fields["p"]
        else:
            assert self.geometry is not None
            gx = self.geometry.centres @ np.asarray(self.case.domain.gravity, dtype=np.float64)
            fields["pressure"] = water.density * (fields["p"] + gx)
        self._cell_fields, self._cell_fields_time = fields, self.time
        return fields

    def stable_dt(self) -> float:
        """``time.cfl`` times the advective, viscous and gravity limits, as the native fluid's rule (s).

        Notes
        -----
        advective ``1 / max(|u|/dx + |v|/dy + |w|/dz)`` over the cell velocities of the last step
        (the initial velocity before the first); viscous ``1 / (2 nu_max sum 1/h^2)`` with
        ``nu_max`` the largest phase viscosity plus the largest ``nu_t``; gravity
        ``sqrt(h_min / |g|)``; capillary ``sqrt((rho_w + rho_a) h^3 / (4 pi sigma))`` with surface
        tension (:meth:`coupler.native.fluid.FluidModel.stable_dt`).
        """
        case = self.case
        if case is None or case.fluid is None:
            return math.inf
        spacing = (np.asarray(case.domain.upper, float) - np.asarray(case.domain.lower, float)) / \
            np.asarray(case.domain.shape)
        active = [a for a in range(3) if case.domain.shape[a] > 1]
        if self.state is not None:
            u = self.state.fields["U"]
            rate = float(np.max(np.abs(u) @ (1.0 / spacing))) if len(u) else 0.0
        else:
            rate = float(np.abs(np.asarray(case.fluid.initial_velocity, float)) @ (1.0 / spacing))
        limits = []
        if rate > 0.0:
            limits.append(1.0 / rate)
        nu = float(case.fluids.water.viscosity)
        if case.fluid.free_surface:
            nu = max(nu, float(case.fluids.air.viscosity))
        nu += self.state.nut_max if self.state is not None else 0.0
        limits.append(1.0 / (2.0 * nu * sum(1.0 / spacing[a] ** 2 for a in active)))
        g = float(np.linalg.norm(case.domain.gravity))
        h_min = min(float(spacing[a]) for a in active)
        if g > 0.0:
            limits.append(math.sqrt(h_min / g))
        if case.fluid.surface_tension > 0.0:
            rho_sum = case.fluids.water.density + case.fluids.air.density
            limits.append(math.sqrt(rho_sum * h_min**3 / (4.0 * math.pi * case.fluid.surface_tension)))
        return float(case.time.cfl) * min(limits)

    def diagnostics(self) -> dict[str, Any]:
        """Solver, ranks, cells and OpenFOAM's own timings of the last step (s)."""
        out: dict[str, Any] = {}
        if self.foam_case is not None:
            out.update(solver=self.foam_case.solver, ranks=self.ranks,
                       cells=self.geometry.n_cells if self.geometry is not None else 0)
        if self.state is not None:
            out.update(step_seconds=self.state.step_seconds, exchange_seconds=self.state.exchange_seconds,
                       exchange_wait_seconds=self.state.wait_seconds, exchange_send_seconds=self.state.send_seconds,
                       solver_steps=int(self.state.time_index))
        if self.own_clock:
            out["max_speed"] = self.max_speed
        return out

    # -- checkpoints ---------------------------------------------------------------------------

    def get_state(self) -> dict[str, Any]:
        """Ask OpenFOAM to write its time folder now; returns ``time``, ``time_folder``, its files and the solid.

        The solid last written (the input of the next step) and the bytes of the time folder's
        files (``files``: relative path -> bytes, all ranks') are copied into the state, so that
        :meth:`set_state` continues exactly from here, also in a new process whose
        :meth:`initialize` rewrote the case folder (a resumed run).
        """
        if self._exchange is None:
            raise CouplerError("openfoam: initialize() must come first")
        try:
            written_time, name = self._exchange.request_write()
        except ExternalCodeError:
            self._kill()
            raise
        state: dict[str, Any] = {"time": written_time, "time_folder": name, "files": self._time_folder_files(name)}
        for key, value in self._solid.items():
            state[key] = value.copy()
        return state

    def _time_folder_files(self, name: str) -> dict[str, bytes]:
        """The files of time folder ``name`` (``processor*/name`` in parallel), relative path -> bytes.

        They travel in the state so that a fresh participant (a resumed run: ``initialize``
        rewrites the case folder) can restart from them.
        """
        assert self.foam_case is not None
        root = self.foam_case.path
        folders = sorted(root.glob(f"processor*/{name}")) if self.ranks > 1 else [root / name]
        files: dict[str, bytes] = {}
        for folder in folders:
            for path in sorted(folder.rglob("*")):
                if path.is_file():
                    files[str(path.relative_to(root))] = path.read_bytes()
        return files

    def set_state(self, state: dict[str, Any]) -> None:
        """Restart the solver from the time folder of a :meth:`get_state` (serial or decomposed).

        The state's ``files`` are written back first where they are missing or differ (the case
        folder of a new :meth:`initialize`: its decomposition is the same ``simple`` split).

        Raises
        ------
        CouplerError
            If the state's time folder is missing.
        """
        if self.foam_case is None or self.case is None:
            raise CouplerError("openfoam: initialize() must come first")
        try:
            name, written_time = str(state["time_folder"]), float(state["time"])
        except (KeyError, TypeError, ValueError):
            raise CouplerError("openfoam: set_state: the state needs 'time' and 'time_folder' (from get_state)") \
                from None
        root = self.foam_case.path
        for rel, data in dict(state.get("files") or {}).items():
            target = (root / rel).resolve()
            if root.resolve() not in target.parents:
                raise CouplerError(f"openfoam: set_state: file {rel!r} lies outside the case folder")
            target.parent.mkdir(parents=True, exist_ok=True)
            if not target.is_file() or target.read_bytes() != data:
                target.write_bytes(data)
        folder = root / "processor0" / name if self.ranks > 1 else root / name
        if not (folder / "U").is_file():
            raise CouplerError(f"{folder}: set_state: no written time folder (U missing)")
        self._stop_solver()
        self._open_exchange()
        control_path = root / "system" / "controlDict"
        control = read_foam_file(control_path)
        body = control.body
        assert isinstance(body, dict)
        body["startFrom"] = "startTime"
        body["startTime"] = name
        write_foam_file(control_path, control)
        if self.foam_case.free_surface:
            self._skip_initial_flux_projection()
        self._start_solver()
        assert self.geometry is not None
        if abs(self.geometry.start_time - written_time) > 1e-12 * max(1.0, abs(written_time)):
            raise ExternalCodeError(f"{folder}: OpenFOAM restarted at t = {self.geometry.start_time!r} s, "
                                    f"the checkpoint is at {written_time!r} s")
        self.time = written_time
        self.state = None
        self._cell_fields = None
        for key in ("solid_fraction", "solid_velocity", "solid_density", "solid_limit"):
            if key in state:
                self._solid[key] = np.array(state[key], dtype=np.float64)
        # the velocity of the restart, for stable_dt and cell_velocity before the next advance
        u = self._pull()["U"]
        self.state = FoamState(time=self.time, delta_t=0.0, time_index=0, fields={"U": u}, step_seconds=0.0,
                               exchange_seconds=0.0)

    def _skip_initial_flux_projection(self) -> None:
        """Make interFoam's start-up ``CorrectPhi`` a no-op for a restart.

        interFoam projects the face flux at every start (a ``pcorr`` solve). From a checkpoint
        the flux read back is the projection's own (binary, exact); the start-up projection
        would move it by the continuity error it still carries, the pressure tolerance's order
        (measured: 1e-7 m/s in a 0.05 m/s flow after one step). Exact ``pcorr`` / ``pcorrFinal``
        entries (they take precedence over the template's ``"pcorr.*"``) with a tolerance no
        residual reaches stop the solve before its first iteration: pcorr = 0, phi unchanged.
        """
        assert self.foam_case is not None
        path = self.foam_case.path / "system" / "fvSolution"
        solution = read_foam_file(path)
        solvers = solution.body["solvers"]  # type: ignore[index]
        for key in ("pcorr", "pcorrFinal"):
            solvers[key] = {"solver": "PCG", "preconditioner": "DIC", "tolerance": 1.0e30, "relTol": 0.0,
                            "maxIter": 1}
        write_foam_file(path, solution)

    # -- shutdown ------------------------------------------------------------------------------

    def _kill(self) -> None:
        """End the solver's whole process group (mpirun and its ranks) at once."""
        proc = self._process
        if proc is None:
            return
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=10.0)
        # a rank that left the group (none expected) is killed by pid, if that pid is still the solver
        if self.geometry is not None and self.foam_case is not None:
            for pid in self.geometry.pids:
                try:
                    cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
                except OSError:
                    continue
                if self.foam_case.solver.encode() in cmdline and str(self.foam_case.path).encode() in cmdline:
                    with contextlib.suppress(ProcessLookupError, PermissionError):
                        os.kill(pid, signal.SIGKILL)

    def _stop_solver(self) -> None:
        """Ask OpenFOAM to write and end (STOP), wait at most the timeout, then kill; close the exchange."""
        proc, exchange = self._process, self._exchange
        try:
            if proc is not None and proc.poll() is None and exchange is not None and self.geometry is not None:
                with contextlib.suppress(CouplerError, OSError):
                    exchange.stop()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=self.timeout)
        finally:
            self._kill()
            if exchange is not None:
                exchange.close()
            self._process = None
            self._exchange = None

    def finalize(self) -> None:
        """Stop OpenFOAM (it writes its last time), wait at most the timeout, close (idempotent)."""
        if self._finalized:
            return
        self._finalized = True
        try:
            self._stop_solver()
            if self.own_clock and self.ranks > 1 and self.foam_case is not None:
                self._reconstruct()
        finally:
            if self._own_exchange_dir and self._exchange_dir is not None:
                shutil.rmtree(self._exchange_dir, ignore_errors=True)

    def _reconstruct(self) -> None:
        """``reconstructPar``: OpenFOAM's time folders of a fluid-only run on several ranks, in the case folder.

        A failure here (a solver killed mid-write) is logged, not raised: the frames are in ``results.h5``.
        """
        import logging

        assert self.foam_case is not None
        if not any(self.foam_case.path.glob("processor0/[0-9]*")):
            return
        try:
            run_foam_program("reconstructPar", self.foam_case.path, [], timeout=max(self.timeout, 120.0))
        except CouplerError as exc:
            logging.getLogger(__name__).warning("reconstructPar failed (the frames are in results.h5): %s", exc)

    def __del__(self) -> None:  # never leave an orphan solver behind
        with contextlib.suppress(Exception):
            if self._process is not None and self._process.poll() is None:
                os.killpg(self._process.pid, signal.SIGKILL)
