"""The one interface every engine of a run implements, and the table of exchanged quantities.

Every engine of a run (the native fluid, the native DEM, OpenFOAM, LIGGGHTS) is a
:class:`Participant`: ``initialize(case)``, ``advance(dt)``, ``read(name)`` /
``write(name, values)`` of the named quantities below, ``stable_dt()``, ``get_state()`` /
``set_state(state)`` (checkpoints) and ``finalize()``. It is the interface of preCICE's solver
dummy (``python-bindings/examples/solverdummy``) without the mesh registration: a fluid
participant describes its own locations by :meth:`FluidParticipant.lattices`. The simulation
loop (:mod:`coupler.simulation`) and the coupling (:mod:`coupler.coupling.solid_map`) meet the
engines only through this interface; they never reach into a model's attributes.

Exchanged quantities
--------------------
SI units, world frame. *Per body*: ``(N, ...)`` in the case's body order (that of
:func:`coupler.placement.initial_bodies`). *Per location*: a dict ``{location: array}`` over the
fluid's location sets (:meth:`FluidParticipant.lattices`): the native fluid has the staggered
sets ``"fcc"``, ``"cfc"``, ``"ccf"`` (the x, y, z face velocities, one velocity component each)
and ``"ccc"`` (cell centres); OpenFOAM has ``"cell"`` (cell centres, all three components).
A per-location vector quantity holds, on a staggered set, only the component the set carries
(shape of the lattice), and on a collocated set all three (lattice shape + ``(3,)``).

=======================  =========  ==========  ====================================================
name                     direction  where       meaning
=======================  =========  ==========  ====================================================
``position``             DEM ->     per body    centre of mass (m), unwrapped across periodic faces
``quaternion``           DEM ->     per body    orientation, scalar first, body -> world
``velocity``             DEM ->     per body    centre-of-mass velocity (m/s)
``omega``                DEM ->     per body    angular velocity (rad/s)
``mass``                 DEM ->     per body    (kg), ``(N,)``
``inertia``              DEM ->     per body    principal moments (kg m2), ``(N, 3)``
``contact_force``        DEM ->     per body    sum of the contact forces (N)
``exit_time``            DEM ->     per body    time it left the domain (s), ``inf`` while inside (the
                                                first exit of a body that enters again)
``exit_events``          DEM ->     per exit    ``(bodies (E,) int, times (E,) s, positions (E, 3) m)`` of
                                                every exit so far, in order (a recirculating feed,
                                                ``grains.feed.recirculate``, lets a body leave again)
``active``               DEM ->     per body    in the box now (bool): entered (a fed grain, ``grains.feed``)
                                                and not left
``sphere_position``      DEM ->     per sphere  sphere centres (m), wrapped into the box, ``(S, 3)``
``sphere_radius``        DEM ->     per sphere  (m), ``(S,)``
``sphere_body``          DEM ->     per sphere  owning body, ``(S,)`` int
``contacts``             DEM ->     per contact ``(pairs (C, 2) int, force (C, 3) N, point (C, 3) m)``;
                                                body ``-1`` is a wall or the fixed bed
``fluid_force``          -> DEM     per body    fluid force (N), held over the DEM steps
``fluid_torque``         -> DEM     per body    fluid torque about the centre of mass (N m)
``solid_fraction``       -> fluid   per loc.    alpha of the grains and the fixed bed (-)
``solid_velocity``       -> fluid   per loc.    rigid velocity u_s (m/s), Eq. (A.3.61)
``solid_density``        -> fluid   per loc.    density of the owning solid (kg/m3), Eq. (A.3.70)
``solid_limit``          -> fluid   per loc.    1 where the limit reset (u = u_s) applies, 0: blend
``reset_force``          fluid ->   per loc.    momentum the reset took out, per step: ``rho_f (u^p -
                                                u^r) V / dt`` (N); the exchange force's integrand
``force_density``        fluid ->   per loc.    ``-grad p + div(2 mu_eff S)`` (N/m3), Eq. (A.3.43)
``fluid_density``        fluid ->   per loc.    water/air mixture density rho_f (kg/m3)
``cell_velocity``        fluid ->   cells       cell-centred fluid velocity (m/s), lattice + (3,)
``pressure``             fluid ->   cells       pressure (Pa)
``alpha_water``          fluid ->   cells       water volume fraction (-)
``nu_t``                 fluid ->   cells       LES eddy viscosity (m2/s)
=======================  =========  ==========  ====================================================

The cell fields (``cell_velocity`` ... ``nu_t``, on :meth:`FluidParticipant.cell_lattice`) are
what ``results.h5`` ``/fluid`` stores; a fluid
without a free surface or LES returns ones / zeros for ``alpha_water`` / ``nu_t``.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from coupler.errors import CouplerError

__all__ = [
    "BODY_READ",
    "BODY_WRITE",
    "CELL_FIELDS",
    "FLUID_READ",
    "FLUID_WRITE",
    "QUANTITIES",
    "DemParticipant",
    "FluidParticipant",
    "Lattice",
    "Participant",
    "Quantity",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Quantity:
    """One exchanged quantity: who sends it, where it lives, its unit."""

    name: str
    direction: str  # "dem->", "->dem", "->fluid", "fluid->"
    where: str  # "body", "sphere", "contact", "location", "cell"
    unit: str
    meaning: str


QUANTITIES: dict[str, Quantity] = {
    q.name: q
    for q in (
        Quantity("position", "dem->", "body", "m", "centre of mass, unwrapped"),
        Quantity("quaternion", "dem->", "body", "-", "orientation, scalar first"),
        Quantity("velocity", "dem->", "body", "m/s", "centre-of-mass velocity"),
        Quantity("omega", "dem->", "body", "rad/s", "angular velocity"),
        Quantity("mass", "dem->", "body", "kg", "mass"),
        Quantity("inertia", "dem->", "body", "kg m2", "principal moments"),
        Quantity("contact_force", "dem->", "body", "N", "sum of contact forces"),
        Quantity("exit_time", "dem->", "body", "s", "time the body left, inf inside"),
        Quantity("exit_events", "dem->", "exit", "-, s, m", "(bodies, times, positions) of every exit"),
        Quantity("active", "dem->", "body", "-", "in the box now: entered and not left"),
        Quantity("sphere_position", "dem->", "sphere", "m", "sphere centres, wrapped"),
        Quantity("sphere_radius", "dem->", "sphere", "m", "sphere radii"),
        Quantity("sphere_body", "dem->", "sphere", "-", "owning body"),
        Quantity("contacts", "dem->", "contact", "N, m", "(pairs, force, point)"),
        Quantity("fluid_force", "->dem", "body", "N", "fluid force"),
        Quantity("fluid_torque", "->dem", "body", "N m", "fluid torque about the centre of mass"),
        Quantity("solid_fraction", "->fluid", "location", "-", "alpha of grains and bed"),
        Quantity("solid_velocity", "->fluid", "location", "m/s", "rigid velocity, Eq. (A.3.61)"),
        Quantity("solid_density", "->fluid", "location", "kg/m3", "density of the owning solid"),
        Quantity("solid_limit", "->fluid", "location", "-", "1: limit reset, 0: blend (A.3.70)"),
        Quantity("reset_force", "fluid->", "location", "N", "rho_f (u^p - u^r) V / dt"),
        Quantity("force_density", "fluid->", "location", "N/m3", "-grad p + div(2 mu S), Eq. (A.3.43)"),
        Quantity("fluid_density", "fluid->", "location", "kg/m3", "water/air mixture density"),
        Quantity("cell_velocity", "fluid->", "cell", "m/s", "cell-centred velocity"),
        Quantity("pressure", "fluid->", "cell", "Pa", "pressure"),
        Quantity("alpha_water", "fluid->", "cell", "-", "water fraction"),
        Quantity("nu_t", "fluid->", "cell", "m2/s", "eddy viscosity"),
    )
}

#: What a DEM participant returns from :meth:`Participant.read`.
BODY_READ = (
    "position",
    "quaternion",
    "velocity",
    "omega",
    "mass",
    "inertia",
    "contact_force",
    "exit_time",
    "exit_events",
    "active",
    "sphere_position",
    "sphere_radius",
    "sphere_body",
    "contacts",
)
#: What a DEM participant accepts in :meth:`Participant.write`.
BODY_WRITE = ("fluid_force", "fluid_torque")
#: What a fluid participant accepts (per location).
FLUID_WRITE = ("solid_fraction", "solid_velocity", "solid_density", "solid_limit")
#: What a fluid participant returns (per location, then the cell fields).
FLUID_READ = ("reset_force", "force_density", "fluid_density", "cell_velocity", "pressure", "alpha_water", "nu_t")
#: The cell fields ``results.h5`` ``/fluid`` can store (``output.fields``).
CELL_FIELDS = ("alpha_water", "velocity", "pressure", "solid_fraction", "nu_t")


@dataclass(frozen=True)
class Lattice:
    """A set of fluid locations on a regular box lattice (where a fluid wants its solid).

    Location ``(i, j, k)`` sits at ``origin + (i, j, k) * spacing``. The native solid kernels map
    sphere unions onto such a lattice; an engine whose cells are numbered otherwise (OpenFOAM's
    blockMesh order, or a decomposed mesh) gives ``order``, the flat lattice index of each of
    its cells, so ``values.reshape(-1)[order]`` is the array in the engine's cell order.

    Parameters
    ----------
    origin : (3,) array
        Position of location ``(0, 0, 0)`` (m).
    spacing : (3,) array
        Cell size (m): the control volume of a location is ``prod(spacing)``.
    shape : (3,) tuple of int
        Locations per axis.
    periodic : (3,) tuple of bool
        Periodic axes.
    wrap : (3,) tuple of int or None
        Distinct locations per period along each periodic axis (the period is ``wrap *
        spacing``), 0 on other axes; None: ``shape`` on periodic axes (cell-centred sets). A
        staggered face set along a periodic axis has ``shape = n + 1`` locations of which the
        last repeats the first: its ``wrap`` is ``n``.
    component : int or None
        The velocity component a staggered set carries (0, 1, 2), None for a collocated set.
    order : (M,) int array or None
        Engine cell ``m`` is lattice location ``order[m]`` (flat, C order); None: the lattice order.
    """

    origin: FloatArray
    spacing: FloatArray
    shape: tuple[int, int, int]
    periodic: tuple[bool, bool, bool] = (False, False, False)
    wrap: tuple[int, int, int] | None = None
    component: int | None = None
    order: npt.NDArray[np.int64] | None = field(default=None, compare=False)

    @property
    def wrap_counts(self) -> npt.NDArray[np.int64]:
        """Distinct locations per period (0 on non-periodic axes), as the solid kernels take it."""
        if self.wrap is not None:
            return np.array([self.wrap[a] if self.periodic[a] else 0 for a in range(3)], dtype=np.int64)
        return np.array([self.shape[a] if self.periodic[a] else 0 for a in range(3)], dtype=np.int64)

    @property
    def period(self) -> FloatArray:
        """Period per axis (m), 0 where not periodic (for minimum images)."""
        return self.wrap_counts * np.asarray(self.spacing, dtype=np.float64)

    @property
    def cell_volume(self) -> float:
        """Control volume of one location (m3)."""
        return float(np.prod(self.spacing))

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def axis(self, a: int) -> FloatArray:
        """Coordinates of the locations along axis ``a`` (m)."""
        return self.origin[a] + np.arange(self.shape[a]) * self.spacing[a]


class Participant(abc.ABC):
    """An engine of a run.

    Subclasses list what they exchange in :attr:`readable` and :attr:`writable`; a name outside
    them is refused with the valid ones (:meth:`check_name`).
    """

    #: Short engine name, as it appears in ``results.h5``'s ``backend`` attribute.
    engine: ClassVar[str] = ""
    readable: ClassVar[tuple[str, ...]] = ()
    writable: ClassVar[tuple[str, ...]] = ()

    time: float = 0.0

    @abc.abstractmethod
    def initialize(self, case: Any) -> None:
        """Build the engine for ``case`` (start it, for an external code) at ``time = 0``."""

    @abc.abstractmethod
    def advance(self, dt: float) -> float:
        """Advance by ``dt`` (s) with the quantities last written held; returns the new time (s)."""

    @abc.abstractmethod
    def read(self, name: str) -> Any:
        """A quantity of :attr:`readable` (a copy or a read-only view, never engine storage)."""

    @abc.abstractmethod
    def write(self, name: str, values: Any) -> None:
        """Set a quantity of :attr:`writable`; it acts from the next :meth:`advance` on."""

    def stable_dt(self) -> float:
        """The largest step the engine's own physics allows now (s); ``inf`` for none."""
        return math.inf

    @abc.abstractmethod
    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue exactly from now (arrays and numbers only)."""

    @abc.abstractmethod
    def set_state(self, state: dict[str, Any]) -> None:
        """Return to a state of :meth:`get_state`."""

    def finalize(self) -> None:  # noqa: B027 - engines without resources keep the default
        """Release the engine (idempotent)."""

    def diagnostics(self) -> dict[str, Any]:
        """Engine numbers for the run summary (solver iterations, energies, ...); may be empty."""
        return {}

    def check_name(self, name: str, writing: bool = False) -> None:
        valid = self.writable if writing else self.readable
        if name not in valid:
            verb = "write" if writing else "read"
            who = self.engine or type(self).__name__
            raise CouplerError(f"{who}: cannot {verb} '{name}' (valid: {', '.join(valid)})")

    def __enter__(self) -> Participant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finalize()


class DemParticipant(Participant):
    """A DEM engine: reads :data:`BODY_READ`, writes :data:`BODY_WRITE`."""

    readable = BODY_READ
    writable = BODY_WRITE

    #: Number of bodies.
    n_bodies: int = 0

    def substep_dt(self) -> float:
        """The DEM step (s): every :meth:`advance` is a whole number of them."""
        return self.stable_dt()

    def set_substep_dt(self, dt: float) -> None:
        """Shorten the DEM step to ``dt`` (s) (a whole number of steps per output interval)."""
        raise CouplerError(f"{self.engine}: the DEM step cannot be changed after initialize")


class FluidParticipant(Participant):
    """A fluid engine: writes :data:`FLUID_WRITE` per location, reads :data:`FLUID_READ`."""

    readable = FLUID_READ
    writable = FLUID_WRITE
    #: True when, in a fluid-only run, ``advance(dt)`` takes the engine's own steps (its own
    #: Courant rule, or the fixed ``time.dt``) to ``time + dt``: the loop then asks for one
    #: advance per output interval instead of one per step (OpenFOAM fluid-only).
    own_clock: bool = False

    @abc.abstractmethod
    def lattices(self) -> dict[str, Lattice]:
        """The location sets the fluid wants its solid on (see the module table)."""

    @abc.abstractmethod
    def cell_lattice(self) -> Lattice:
        """The lattice of the cell fields (``cell_velocity``, ``pressure``, ...)."""
