"""Case files: TOML in SI units, validated into typed, immutable objects.

One case describes a whole scene for both paths (native and external): the domain and
its grid, the fluids, the free surface, turbulence, the six boundaries, the bed, the
grains, the contact law, time control, coupling and outputs. Every key, its unit, its
default and its allowed values are listed in the README ("Case file reference").

Unknown keys are errors. Every error names the file, the dotted key path, the reason
and, where the text tells it, the line, in one line::

    cases/bad.toml:14: grains.classes[0].diameter: must be > 0 (got -0.05)

``--set KEY=VALUE`` overrides use the same dotted key paths (``grains.classes.0.diameter``
or ``grains.classes[0].diameter``); the value is read as a TOML value (a bare word that
is not valid TOML is taken as a string) and validated like the file.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError, model_validator

from coupler.errors import CaseError

__all__ = [
    "Box",
    "Domain",
    "FluidProperties",
    "Fluids",
    "FluidSpec",
    "Turbulence",
    "Boundary",
    "Boundaries",
    "Bed",
    "GrainClassSpec",
    "ExplicitBody",
    "GrainFeed",
    "GrainsSpec",
    "Contact",
    "TimeControl",
    "Coupling",
    "Output",
    "Case",
    "FACES",
    "FLUID_FIELDS",
    "load_case",
    "loads_case",
    "apply_overrides",
    "parse_override",
    "case_reference",
    "KEY_DOCS",
]

FACES = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")
FLUID_FIELDS = ("alpha_water", "velocity", "pressure", "solid_fraction", "nu_t")

Float = Annotated[float, Strict()]
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Str = Annotated[str, Strict()]
PositiveFloat = Annotated[float, Strict(), Field(gt=0)]
NonNegativeFloat = Annotated[float, Strict(), Field(ge=0)]
Vector3 = tuple[Float, Float, Float]
#: Names that may reach an engine's input (LIGGGHTS comments, OpenFOAM dictionaries, file names):
#: letters, digits and ``_ . + -``, starting with a letter or digit, at most 64 characters.
SAFE_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$"
SafeName = Annotated[str, Strict(), Field(pattern=SAFE_NAME_PATTERN)]
#: Free text (``description``): one line of printable characters; it is never written to an engine input.
FreeText = Annotated[str, Strict(), Field(pattern=r"^[^\x00-\x1f\x7f]*$", max_length=2000)]
#: Default cap on the number of output frames (``output.max_frames``).
MAX_FRAMES = 10_000


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Box(_Model):
    """An axis-aligned box ``lower`` .. ``upper`` (m)."""

    lower: Vector3
    upper: Vector3

    @model_validator(mode="after")
    def _ordered(self) -> Box:
        for axis, (lo, hi) in enumerate(zip(self.lower, self.upper, strict=True)):
            if not hi > lo:
                raise ValueError(f"upper[{axis}] = {hi} must be > lower[{axis}] = {lo}")
        return self

    def contains(self, point: Sequence[float], margin: float = 0.0) -> bool:
        """True if ``point`` lies inside the box shrunk by ``margin`` (m)."""
        return all(lo + margin <= p <= hi - margin for p, lo, hi in zip(point, self.lower, self.upper, strict=True))


class Domain(_Model):
    """The flume box and its uniform grid.

    ``cell_size`` may be one number (cubic cells) or three; it is stored as three.
    The box length along each axis must be an integer number of cells (to 1e-6).
    """

    lower: Vector3 = (0.0, 0.0, 0.0)
    upper: Vector3
    cell_size: tuple[PositiveFloat, PositiveFloat, PositiveFloat]
    gravity: Vector3 = (0.0, 0.0, -9.81)
    slope: Annotated[float, Strict(), Field(ge=0.0, le=0.5)] | None = None

    @property
    def tilted_gravity(self) -> tuple[float, float, float]:
        """Gravity (m/s2) with the bed slope: ``|g| (sin t, 0, -cos t)``, ``tan t = slope``.

        A flume tilted by ``t`` is computed in the bed's frame (x along the bed, z normal to
        it), so the slope enters as a downstream component of gravity.
        """
        if self.slope is None:
            return tuple(self.gravity)  # type: ignore[return-value]
        g = math.sqrt(sum(v * v for v in self.gravity))
        t = math.atan(self.slope)
        return (g * math.sin(t), 0.0, -g * math.cos(t))

    @model_validator(mode="before")
    @classmethod
    def _broadcast_cell_size(cls, data: Any) -> Any:
        if (
            isinstance(data, dict)
            and isinstance(data.get("cell_size"), int | float)
            and not isinstance(data.get("cell_size"), bool)
        ):
            data = dict(data)
            data["cell_size"] = (data["cell_size"],) * 3
        return data

    @model_validator(mode="after")
    def _consistent(self) -> Domain:
        if self.slope is not None:
            g = self.gravity
            if g[0] != 0.0 or g[1] != 0.0 or not g[2] < 0.0:
                raise ValueError("domain.slope tilts a vertical gravity = [0, 0, -g]; give one or the other")
            object.__setattr__(self, "gravity", self.tilted_gravity)
        for axis in range(3):
            length = self.upper[axis] - self.lower[axis]
            if not length > 0:
                raise ValueError(f"upper[{axis}] = {self.upper[axis]} must be > lower[{axis}] = {self.lower[axis]}")
            cells = length / self.cell_size[axis]
            if abs(cells - round(cells)) > 1e-6 * max(1.0, cells) or round(cells) < 1:
                raise ValueError(
                    f"box length {length:g} m along axis {axis} is not a whole number of cells of "
                    f"{self.cell_size[axis]:g} m ({cells:.6g} cells)"
                )
        return self

    @property
    def shape(self) -> tuple[int, int, int]:
        """Number of cells per axis."""
        return tuple(int(round((self.upper[a] - self.lower[a]) / self.cell_size[a])) for a in range(3))  # type: ignore[return-value]

    @property
    def size(self) -> tuple[float, float, float]:
        """Box lengths (m)."""
        return tuple(self.upper[a] - self.lower[a] for a in range(3))  # type: ignore[return-value]

    @property
    def box(self) -> Box:
        return Box(lower=self.lower, upper=self.upper)


class FluidProperties(_Model):
    """A fluid: ``density`` (kg/m3) and kinematic ``viscosity`` (m2/s)."""

    density: PositiveFloat
    viscosity: PositiveFloat

    @property
    def dynamic_viscosity(self) -> float:
        """mu = rho nu (Pa s)."""
        return self.density * self.viscosity


class Fluids(_Model):
    """Water and air (20 degC defaults)."""

    water: FluidProperties = FluidProperties(density=998.2, viscosity=1.004e-6)
    air: FluidProperties = FluidProperties(density=1.204, viscosity=1.516e-5)


class FluidSpec(_Model):
    """The fluid solver of a scene; absent for DEM-only scenes."""

    free_surface: Bool = False
    water_depth: NonNegativeFloat | None = None
    water_region: Box | None = None
    initial_velocity: Vector3 = (0.0, 0.0, 0.0)
    initial_velocity_above: Float | None = None
    driving_acceleration: Vector3 = (0.0, 0.0, 0.0)
    pressure_solver: Literal["auto", "sor", "multigrid", "fft"] = "auto"
    pressure_tolerance: PositiveFloat = 1e-8
    pressure_max_iterations: Annotated[int, Strict(), Field(ge=1)] = 10000
    sor_omega: Annotated[float, Strict(), Field(gt=0, lt=2)] | None = None
    advection: Literal["central", "tvd"] = "tvd"
    surface_tension: NonNegativeFloat = 0.0
    max_velocity: PositiveFloat = 20.0

    @model_validator(mode="after")
    def _water(self) -> FluidSpec:
        if self.free_surface and self.water_depth is None and self.water_region is None:
            raise ValueError("a free surface needs water_depth or water_region")
        return self


class Turbulence(_Model):
    """Sub-grid model: ``none`` or ``smagorinsky`` with constant C_s.

    Default C_s = 0.1 (Deardorff 1970, for channel flows; Lilly's 0.17 is for
    isotropic turbulence).
    """

    model: Literal["none", "smagorinsky"] = "none"
    smagorinsky_constant: Annotated[float, Strict(), Field(gt=0, le=0.5)] = 0.1


class Boundary(_Model):
    """One face of the box.

    ``type``: ``no_slip``, ``free_slip`` (walls), ``periodic`` (paired with the opposite
    face), ``inflow`` (exactly one of ``discharge`` m3/s, ``hydrograph`` [[t_s, Q_m3s], ...],
    ``velocity`` m/s; ``depth`` m of water at the inlet with a free surface), ``outflow``,
    ``atmosphere`` (open top at ambient pressure). A ``no_slip`` wall with ``wall_function = true``
    takes its shear stress from the log law at the first cell (``roughness`` k_s in m, 0: smooth;
    :mod:`coupler.native.wall_model`) instead of resolving the viscous layer.
    """

    type: Literal["no_slip", "free_slip", "periodic", "inflow", "outflow", "atmosphere"] = "no_slip"
    discharge: PositiveFloat | None = None
    hydrograph: tuple[tuple[NonNegativeFloat, NonNegativeFloat], ...] | None = None
    velocity: PositiveFloat | None = None
    depth: PositiveFloat | None = None
    wall_function: Bool = False
    roughness: NonNegativeFloat = 0.0

    @model_validator(mode="after")
    def _inflow(self) -> Boundary:
        if (self.wall_function or self.roughness > 0.0) and self.type != "no_slip":
            raise ValueError(f"wall_function and roughness apply to a no_slip wall only, not {self.type}")
        if self.roughness > 0.0 and not self.wall_function:
            raise ValueError("roughness needs wall_function = true")
        given = [k for k in ("discharge", "hydrograph", "velocity") if getattr(self, k) is not None]
        if self.type == "inflow":
            if len(given) != 1:
                raise ValueError(f"inflow needs exactly one of discharge, hydrograph, velocity (got {given or 'none'})")
            if self.hydrograph is not None:
                times = [t for t, _ in self.hydrograph]
                if len(times) < 2 or any(b <= a for a, b in zip(times, times[1:], strict=False)):
                    raise ValueError("hydrograph needs at least two [time, discharge] rows with increasing time")
        elif given or self.depth is not None:
            raise ValueError(f"discharge, hydrograph, velocity and depth apply to inflow only, not {self.type}")
        return self

    def discharge_at(self, t: float) -> float | None:
        """Discharge (m3/s) at time ``t`` (s), linear in the hydrograph, held beyond its ends."""
        if self.discharge is not None:
            return self.discharge
        if self.hydrograph is None:
            return None
        times = [row[0] for row in self.hydrograph]
        values = [row[1] for row in self.hydrograph]
        if t <= times[0]:
            return values[0]
        for (t0, q0), (t1, q1) in zip(self.hydrograph, self.hydrograph[1:], strict=False):
            if t <= t1:
                return q0 + (q1 - q0) * (t - t0) / (t1 - t0)
        return values[-1]

    @property
    def is_wall(self) -> bool:
        """Grains meet a wall plane here (inflow faces too: grains do not enter)."""
        return self.type in ("no_slip", "free_slip", "inflow")


class Boundaries(_Model):
    """The six faces; each defaults to a no-slip wall."""

    x_min: Boundary = Boundary()
    x_max: Boundary = Boundary()
    y_min: Boundary = Boundary()
    y_max: Boundary = Boundary()
    z_min: Boundary = Boundary()
    z_max: Boundary = Boundary()

    @model_validator(mode="after")
    def _pairs(self) -> Boundaries:
        for axis in "xyz":
            lo, hi = getattr(self, f"{axis}_min"), getattr(self, f"{axis}_max")
            if (lo.type == "periodic") != (hi.type == "periodic"):
                raise ValueError(f"{axis}_min and {axis}_max must both be periodic or neither")
        for face in ("z_min",):
            if getattr(self, face).type == "atmosphere":
                raise ValueError("z_min cannot be atmosphere (the open top is z_max)")
        return self

    def face(self, name: str) -> Boundary:
        return getattr(self, name)

    @property
    def periodic(self) -> tuple[bool, bool, bool]:
        return tuple(getattr(self, f"{a}_min").type == "periodic" for a in "xyz")  # type: ignore[return-value]


class Bed(_Model):
    """The bed: a ``flat`` wall plane at ``elevation`` or a fixed rough layer of ``grains``.

    The fixed layer is immovable spheres of ``grain_diameter`` (m), ``layers`` deep,
    ``hexagonal`` or ``random`` (seeded by ``seed``) on the plane at ``elevation``.
    """

    type: Literal["flat", "grains"] = "flat"
    elevation: Float | None = None
    grain_diameter: PositiveFloat | None = None
    layers: Annotated[int, Strict(), Field(ge=1, le=10)] = 1
    arrangement: Literal["hexagonal", "random"] = "random"
    seed: Annotated[int, Strict(), Field(ge=0)] = 1

    @model_validator(mode="after")
    def _grains(self) -> Bed:
        if self.type == "grains" and self.grain_diameter is None:
            raise ValueError("a bed of type 'grains' needs grain_diameter")
        return self


class GrainClassSpec(_Model):
    """One size class: equivalent-volume ``diameter`` (m), ``fraction`` and ``shape``.

    ``shape``: ``thesis`` (the documented natural-gravel clump, Corey factor about 0.65),
    ``sphere``, ``axes`` (a clump with axis ratios ``axes`` = [a, b, c], a >= b >= c) or
    ``spheres`` (explicit rows [x, y, z, r] in m, scaled to ``diameter``).
    """

    name: SafeName
    diameter: PositiveFloat
    fraction: Annotated[float, Strict(), Field(gt=0)] = 1.0
    shape: Literal["thesis", "sphere", "axes", "spheres"] = "thesis"
    axes: tuple[PositiveFloat, PositiveFloat, PositiveFloat] | None = None
    spheres: tuple[tuple[Float, Float, Float, PositiveFloat], ...] | None = None
    density: PositiveFloat | None = None
    shape_seed: Annotated[int, Strict(), Field(ge=0)] | None = None

    @model_validator(mode="after")
    def _shape(self) -> GrainClassSpec:
        if self.shape == "axes":
            if self.axes is None:
                raise ValueError("shape 'axes' needs axes = [a, b, c]")
            a, b, c = self.axes
            if not a >= b >= c:
                raise ValueError(f"axes must satisfy a >= b >= c (got {list(self.axes)})")
        elif self.axes is not None:
            raise ValueError(f"axes apply to shape 'axes' only, not '{self.shape}'")
        if self.shape == "spheres":
            if not self.spheres:
                raise ValueError("shape 'spheres' needs spheres = [[x, y, z, r], ...]")
        elif self.spheres is not None:
            raise ValueError(f"spheres apply to shape 'spheres' only, not '{self.shape}'")
        return self


class ExplicitBody(_Model):
    """A body placed by hand (``placement = "explicit"``)."""

    class_name: SafeName = Field(alias="class")
    position: Vector3
    velocity: Vector3 = (0.0, 0.0, 0.0)
    quaternion: tuple[Float, Float, Float, Float] = (1.0, 0.0, 0.0, 0.0)
    omega: Vector3 = (0.0, 0.0, 0.0)

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @model_validator(mode="after")
    def _unit(self) -> ExplicitBody:
        norm = math.sqrt(sum(q * q for q in self.quaternion))
        if abs(norm - 1.0) > 1e-6:
            raise ValueError(f"quaternion must be unit (|q| = {norm:.9g})")
        return self


class InitialRun(_Model):
    """Grains taken from a frame of an earlier run (``grains.initial``).

    ``run``: the run folder (or its ``results.h5``), relative to the case file's folder;
    ``frame``: the frame index (negative counts from the end); ``velocity``: ``keep`` the saved
    velocities or start the grains at ``rest``.
    """

    run: Str
    frame: Annotated[int, Strict()] = -1
    velocity: Literal["keep", "rest"] = "keep"


class GrainFeed(_Model):
    """Gravel fed at the inlet (``grains.feed``, native DEM only: :mod:`coupler.feed`).

    ``rate``: the fed mass (kg/s), shared among ``classes`` (default: all) in proportion to their
    ``fraction`` (mass basis); ``start``: when the feed begins (s); ``region``: where grains enter
    (default: the first ``2 D_max`` of the flume above the bed, up to the inflow's water level);
    ``velocity``: their entry velocity (default: the inflow's speed along the flow, at rest in a
    scene without an inflow); ``recirculate``: every grain that leaves the box enters again in
    ``region`` (a recirculating flume; ``rate`` then optional, the fed grains come on top).
    """

    rate: PositiveFloat | None = None
    classes: tuple[SafeName, ...] | None = None
    start: NonNegativeFloat = 0.0
    region: Box | None = None
    velocity: Vector3 | None = None
    recirculate: Bool = False

    @model_validator(mode="after")
    def _rate_or_recirculation(self) -> GrainFeed:
        if self.rate is None and not self.recirculate:
            raise ValueError("rate: required (kg/s) unless recirculate = true")
        return self


class GrainsSpec(_Model):
    """The moving grains."""

    density: PositiveFloat = 2650.0
    count: Annotated[int, Strict(), Field(ge=1)] | None = None
    packing_height: PositiveFloat | None = None
    fraction_basis: Literal["mass", "number"] = "mass"
    seed: Annotated[int, Strict(), Field(ge=0)] = 1
    placement: Literal["random", "lattice", "explicit"] = "random"
    region: Box | None = None
    initial_velocity: Vector3 = (0.0, 0.0, 0.0)
    random_orientation: Bool = True
    classes: tuple[GrainClassSpec, ...]
    bodies: tuple[ExplicitBody, ...] = ()
    initial: InitialRun | None = None
    feed: GrainFeed | None = None

    @model_validator(mode="after")
    def _count(self) -> GrainsSpec:
        if not self.classes:
            raise ValueError("at least one grain class is needed")
        names = [c.name for c in self.classes]
        if len(set(names)) != len(names):
            raise ValueError(f"class names must be unique (got {names})")
        if self.feed is not None and self.feed.classes is not None:
            unknown = [c for c in self.feed.classes if c not in names]
            if unknown or not self.feed.classes:
                raise ValueError(f"feed.classes: {unknown or '[]'} are not among the classes {names}")
        if self.initial is not None:
            if self.bodies or self.count is not None or self.packing_height is not None:
                raise ValueError("grains.initial takes the grains of an earlier run: no bodies, count or "
                                 "packing_height")
            return self
        if self.placement == "explicit":
            if not self.bodies:
                raise ValueError("placement 'explicit' needs [[grains.bodies]]")
            if self.count is not None or self.packing_height is not None:
                raise ValueError("placement 'explicit' takes no count or packing_height")
            for body in self.bodies:
                if body.class_name not in names:
                    raise ValueError(f"body class '{body.class_name}' is not one of {names}")
        else:
            if self.bodies:
                raise ValueError(f"[[grains.bodies]] needs placement = 'explicit' (got '{self.placement}')")
            if (self.count is None) == (self.packing_height is None):
                raise ValueError("give exactly one of count or packing_height")
        return self


class Contact(_Model):
    """DEM contact law (thesis Voigt model = ``hooke``; ``hertz`` = Hertz-Mindlin).

    ``tangential_stiffness`` defaults to kn 2(1-nu)/(2-nu) (Mindlin's ratio of the
    tangential to the normal stiffness).
    """

    model: Literal["hooke", "hertz"] = "hooke"
    normal_stiffness: PositiveFloat = 1.0e6
    tangential_stiffness: PositiveFloat | None = None
    youngs_modulus: PositiveFloat = 5.0e7
    poisson_ratio: Annotated[float, Strict(), Field(ge=0, lt=0.5)] = 0.25
    restitution: Annotated[float, Strict(), Field(gt=0, le=1)] = 0.5
    friction: NonNegativeFloat = 0.5
    wall_friction: NonNegativeFloat | None = None
    rolling_friction: NonNegativeFloat = 0.0
    tangential_cap: Literal["total", "spring"] = "total"

    @property
    def kt(self) -> float:
        """Tangential stiffness (N/m) of the linear model."""
        if self.tangential_stiffness is not None:
            return self.tangential_stiffness
        nu = self.poisson_ratio
        return self.normal_stiffness * 2.0 * (1.0 - nu) / (2.0 - nu)

    @property
    def damping_ratio(self) -> float:
        """zeta = -ln e / sqrt(pi^2 + ln^2 e)."""
        log_e = math.log(self.restitution)
        return -log_e / math.sqrt(math.pi**2 + log_e**2)

    @property
    def mu_wall(self) -> float:
        return self.friction if self.wall_friction is None else self.wall_friction


class TimeControl(_Model):
    """Time control. ``end`` (s); fluid step ``dt`` fixed or adaptive at ``cfl``;
    DEM step ``dem_dt`` or ``dem_dt_fraction`` of the contact duration t_c (<= 1/20)."""

    end: PositiveFloat
    dt: PositiveFloat | None = None
    cfl: Annotated[float, Strict(), Field(gt=0, le=1.0)] = 0.5
    max_dt: PositiveFloat | None = None
    dem_dt: PositiveFloat | None = None
    dem_dt_fraction: Annotated[float, Strict(), Field(gt=0, le=0.05)] = 0.05
    dem_substeps: Annotated[int, Strict(), Field(ge=1)] | None = None


#: ``coupling.backend`` as a shorthand for both engines: backend -> (fluid, dem).
BACKEND_ENGINES: dict[str, tuple[str, str]] = {"native": ("native", "native"), "external": ("openfoam", "liggghts")}


class Coupling(_Model):
    """Engines and exchange.

    ``fluid`` (``native`` | ``openfoam``) and ``dem`` (``native`` | ``liggghts``) pick one engine
    each; ``backend`` is the shorthand for both (``native`` = native + native, ``external`` =
    OpenFOAM + LIGGGHTS) and fills whichever of the two is not given.
    """

    backend: Literal["native", "external"] = "native"
    fluid: Literal["native", "openfoam"] | None = None
    dem: Literal["native", "liggghts"] | None = None
    transport: Literal["unix", "tcp", "file"] = "unix"
    ranks: Annotated[int, Strict(), Field(ge=1)] = 1
    dem_ranks: Annotated[int, Strict(), Field(ge=1)] = 1
    timeout: PositiveFloat | None = None
    reset: Literal["auto", "limit", "blend"] = "auto"
    force_model: Literal["exchange", "stress"] = "exchange"

    @property
    def fluid_engine(self) -> str:
        """The fluid engine: ``coupling.fluid``, else from ``coupling.backend``."""
        return self.fluid if self.fluid is not None else BACKEND_ENGINES[self.backend][0]

    @property
    def dem_engine(self) -> str:
        """The DEM engine: ``coupling.dem``, else from ``coupling.backend``."""
        return self.dem if self.dem is not None else BACKEND_ENGINES[self.backend][1]


#: Default checkpoint interval, in output intervals (a killed run loses at most this many frames).
CHECKPOINT_FRAMES = 10


class Output(_Model):
    """Outputs: frames every ``interval`` s of simulated time (None: 100 frames per run)."""

    interval: PositiveFloat | None = None
    fields: tuple[Literal["alpha_water", "velocity", "pressure", "solid_fraction", "nu_t"], ...] = (
        "alpha_water",
        "velocity",
        "pressure",
        "solid_fraction",
    )
    vtk: Bool = True
    contacts: Bool = True
    max_frames: Annotated[int, Strict(), Field(ge=1)] = MAX_FRAMES
    checkpoint_interval: PositiveFloat | None = None


class Case(_Model):
    """A whole scene. Build with :func:`load_case` or :func:`loads_case`."""

    name: SafeName
    description: FreeText = ""
    domain: Domain
    fluids: Fluids = Fluids()
    fluid: FluidSpec | None = None
    turbulence: Turbulence = Turbulence()
    boundaries: Boundaries = Boundaries()
    bed: Bed | None = None
    grains: GrainsSpec | None = None
    contact: Contact = Contact()
    time: TimeControl
    coupling: Coupling = Coupling()
    output: Output = Output()
    source_text: str = Field(default="", exclude=True)
    source_path: str = Field(default="<string>", exclude=True)

    @model_validator(mode="after")
    def _scene(self) -> Case:
        if self.fluid is None and self.grains is None:
            raise ValueError("a case needs [fluid], [grains] or both")
        if self.fluid is not None and self.fluid.free_surface:
            if self.boundaries.z_max.type not in ("atmosphere", "no_slip", "free_slip"):
                raise ValueError("boundaries.z_max must be atmosphere or a wall with a free surface")
            for face in FACES:
                b = self.boundaries.face(face)
                if b.type == "inflow" and b.depth is None:
                    raise ValueError(f"boundaries.{face}: an inflow with a free surface needs depth")
        if self.fluid is not None and self.fluid.water_depth is not None:
            height = self.domain.size[2]
            if self.fluid.water_depth > height:
                raise ValueError(f"fluid.water_depth {self.fluid.water_depth} m exceeds the domain height {height} m")
        if self.output.interval is not None and self.output.interval > self.time.end:
            raise ValueError(f"output.interval {self.output.interval} s exceeds time.end {self.time.end} s")
        frames = self.time.end / self.output_interval
        if frames > self.output.max_frames * (1.0 + 1e-9):
            raise ValueError(
                f"output.interval {self.output_interval:g} s over time.end {self.time.end:g} s gives {frames:.4g} "
                f"frames, above output.max_frames = {self.output.max_frames} (raise the interval or max_frames)"
            )
        if self.grains is not None and self.grains.feed is not None:
            if self.coupling.dem_engine != "native":
                raise ValueError(f"grains.feed: the feed runs on the native DEM only (coupling.dem is "
                                 f"'{self.coupling.dem_engine}')")
            if self.grains.feed.start >= self.time.end:
                raise ValueError(f"grains.feed.start: {self.grains.feed.start:g} s is not before time.end "
                                 f"{self.time.end:g} s")
        self._inside_domain()
        return self

    def _inside_domain(self) -> None:
        """Water, the bed and the grain region must lie in the box (to half a cell)."""
        lower, upper = self.domain.lower, self.domain.upper
        regions = []
        if self.fluid is not None and self.fluid.water_region is not None:
            regions.append(("fluid.water_region", self.fluid.water_region))
        if self.grains is not None and self.grains.region is not None and self.grains.initial is None:
            regions.append(("grains.region", self.grains.region))
        if self.grains is not None and self.grains.feed is not None and self.grains.feed.region is not None:
            regions.append(("grains.feed.region", self.grains.feed.region))
        for key, box in regions:
            for a in range(3):
                slack = 0.5 * self.domain.cell_size[a]
                if box.lower[a] < lower[a] - slack or box.upper[a] > upper[a] + slack:
                    raise ValueError(
                        f"{key}: {'xyz'[a]} range {box.lower[a]:g}..{box.upper[a]:g} m is outside the domain "
                        f"{lower[a]:g}..{upper[a]:g} m"
                    )
        if self.bed is not None:
            base = self.bed.elevation if self.bed.elevation is not None else lower[2]
            top = base + (self.bed.grain_diameter or 0.0) * (self.bed.layers if self.bed.type == "grains" else 0)
            if not lower[2] <= base < upper[2] or top >= upper[2]:
                raise ValueError(
                    f"bed.elevation: the bed {base:g}..{top:g} m is not inside the domain height "
                    f"{lower[2]:g}..{upper[2]:g} m"
                )

    @property
    def output_interval(self) -> float:
        """Output interval (s): the given one or end/100."""
        return self.output.interval if self.output.interval is not None else self.time.end / 100.0

    @property
    def checkpoint_interval(self) -> float:
        """Checkpoint interval (s): the given one or :data:`CHECKPOINT_FRAMES` output intervals."""
        given = self.output.checkpoint_interval
        return given if given is not None else CHECKPOINT_FRAMES * self.output_interval

    @property
    def has_fluid(self) -> bool:
        return self.fluid is not None

    @property
    def has_grains(self) -> bool:
        return self.grains is not None

    def with_overrides(self, overrides: Iterable[str]) -> Case:
        """A new case with ``KEY=VALUE`` overrides applied to the source text's data."""
        return loads_case(self.source_text, source=self.source_path, overrides=overrides)


# --------------------------------------------------------------------------- loading

_KEY_RE = re.compile(r"^\s*([A-Za-z0-9_\-\.\"' ]+?)\s*=")
_TABLE_RE = re.compile(r"^\s*\[\s*([A-Za-z0-9_\-\.\"' ]+?)\s*\]")
_ARRAY_TABLE_RE = re.compile(r"^\s*\[\[\s*([A-Za-z0-9_\-\.\"' ]+?)\s*\]\]")


def _split_key(key: str) -> list[str]:
    return [part.strip().strip("\"'") for part in key.split(".")]


def _line_index(text: str) -> dict[tuple, int]:
    """Map key paths (with array-of-table indices) to 1-based line numbers."""
    index: dict[tuple, int] = {}
    counters: dict[tuple, int] = {}
    table: tuple = ()
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.split("#", 1)[0]
        if m := _ARRAY_TABLE_RE.match(stripped):
            base = tuple(_split_key(m.group(1)))
            n = counters.get(base, -1) + 1
            counters[base] = n
            table = (*base, n)
            index.setdefault(table, lineno)
            index.setdefault(base, lineno)
        elif m := _TABLE_RE.match(stripped):
            table = tuple(_split_key(m.group(1)))
            index.setdefault(table, lineno)
        elif m := _KEY_RE.match(stripped):
            index.setdefault((*table, *_split_key(m.group(1))), lineno)
    return index


def _find_line(text: str, loc: Sequence[Any]) -> int | None:
    index = _line_index(text)
    loc = tuple(loc)
    for n in range(len(loc), 0, -1):
        if loc[:n] in index:
            return index[loc[:n]]
    return None


def _format_loc(loc: Sequence[Any]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


_TYPE_WORDS = {
    "float_type": "a number",
    "int_type": "an integer",
    "bool_type": "true or false",
    "string_type": "a string",
}


def _reason(error: dict[str, Any], allowed: Sequence[str] | None) -> str:
    kind = error["type"]
    got = error.get("input")
    if kind == "extra_forbidden":
        tail = f" (allowed here: {', '.join(allowed)})" if allowed else ""
        return f"unknown key{tail}"
    if kind == "missing":
        return "required key is missing"
    if kind in _TYPE_WORDS:
        return f"must be {_TYPE_WORDS[kind]} (got {got!r})"
    if kind == "greater_than":
        return f"must be > {error['ctx']['gt']} (got {got!r})"
    if kind == "greater_than_equal":
        return f"must be >= {error['ctx']['ge']} (got {got!r})"
    if kind == "less_than":
        return f"must be < {error['ctx']['lt']} (got {got!r})"
    if kind == "less_than_equal":
        return f"must be <= {error['ctx']['le']} (got {got!r})"
    if kind == "literal_error":
        return f"must be one of {error['ctx']['expected']} (got {got!r})"
    if kind in ("tuple_type", "list_type"):
        return f"must be a list (got {got!r})"
    if kind == "too_short" or kind == "too_long":
        return f"wrong number of items: {error['msg'].lower()}"
    if kind == "model_type" or kind == "dict_type":
        return f"must be a table (got {got!r})"
    if kind == "string_pattern_mismatch":
        if error["ctx"].get("pattern") == SAFE_NAME_PATTERN:
            return f"must be 1-64 letters, digits or _ . + - starting with a letter or digit (got {got!r})"
        return f"must be one line of printable text (got {got!r})"
    if kind == "string_too_long":
        return f"must be at most {error['ctx']['max_length']} characters (got {len(got)})"
    message = str(error["msg"])
    return message.removeprefix("Value error, ")


def _model_at(loc: Sequence[Any]) -> type[BaseModel] | None:
    """The pydantic model class that owns the last key of ``loc``."""
    model: Any = Case
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return None
        field = model.model_fields.get(part)
        if field is None:
            return None
        model = _inner_model(field.annotation)
    return model if isinstance(model, type) and issubclass(model, BaseModel) else None


def _inner_model(annotation: Any) -> Any:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        found = _inner_model(arg)
        if found is not None:
            return found
    return None


_KEY_IN_MESSAGE = re.compile(r"^(?:Value error, )?([a-z_]+(?:\.[a-z_]+)+):? (.*)$", re.DOTALL)


def _case_error(source: str, text: str, error: dict[str, Any], overridden: Sequence[Sequence[Any]] = ()) -> CaseError:
    loc = [p for p in error["loc"] if p not in ("function-after",)]
    if not loc and error["type"] == "value_error" and (m := _KEY_IN_MESSAGE.match(str(error["msg"]))):
        # A whole-case check names its key first ("output.interval ..."): report it at that key.
        loc = m.group(1).split(".")
        error = {**error, "msg": m.group(2)}
    from_set = any(tuple(loc[: len(path)]) == tuple(path) for path in overridden)
    line = None if from_set else (_find_line(text, loc) if text else None)
    allowed = None
    if error["type"] == "extra_forbidden":
        owner = _model_at(loc)
        if owner is not None:
            allowed = [
                f.alias or name for name, f in owner.model_fields.items() if name not in ("source_text", "source_path")
            ]
    where = f"{source}:{line}" if line else source
    if from_set:
        where += " (--set)"
    return CaseError(f"{where}: {_format_loc(loc)}: {_reason(error, allowed)}")


def parse_override(item: str) -> tuple[list[str | int], Any]:
    """Split ``KEY=VALUE`` into a key path and a TOML-typed value."""
    if "=" not in item:
        raise CaseError(f"--set {item}: expected KEY=VALUE")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key:
        raise CaseError(f"--set {item}: empty key")
    path: list[str | int] = []
    for part in re.split(r"\.", re.sub(r"\[(\d+)\]", r".\1", key)):
        if not part:
            raise CaseError(f"--set {item}: malformed key path '{key}'")
        path.append(int(part) if part.isdigit() else part)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def apply_overrides(data: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply ``KEY=VALUE`` overrides to parsed TOML data (returns a new structure)."""
    import copy

    data = copy.deepcopy(data)
    for item in overrides:
        path, value = parse_override(item)
        node: Any = data
        for depth, part in enumerate(path[:-1]):
            nxt = path[depth + 1]
            if isinstance(part, int):
                if not isinstance(node, list) or part >= len(node):
                    raise CaseError(f"--set {item}: {_format_loc(path[: depth + 1])}: no such list item")
                node = node[part]
                continue
            if not isinstance(node, dict):
                raise CaseError(f"--set {item}: {_format_loc(path[:depth])}: is not a table")
            if part not in node:
                node[part] = [] if isinstance(nxt, int) else {}
            node = node[part]
        last = path[-1]
        if isinstance(last, int):
            if not isinstance(node, list) or last >= len(node):
                raise CaseError(f"--set {item}: {_format_loc(path)}: no such list item")
            node[last] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise CaseError(f"--set {item}: {_format_loc(path[:-1])}: is not a table")
    return data


def loads_case(
    text: str, source: str = "<string>", overrides: Iterable[str] = (), check_resources: bool = True
) -> Case:
    """Validate a case from TOML text.

    Parameters
    ----------
    text : str
        The TOML text.
    source : str
        File name used in error messages.
    overrides : iterable of str
        ``KEY=VALUE`` items applied after parsing (dotted key paths).
    check_resources : bool
        Refuse a case whose memory estimate exceeds this machine (:func:`coupler.checks.check_memory`).

    Raises
    ------
    CaseError
        One line: ``source[:line]: key.path: reason``.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{source}: TOML syntax: {exc}") from None
    overrides = list(overrides)
    if overrides:
        data = apply_overrides(data, overrides)
    overridden = [parse_override(item)[0] for item in overrides]
    for loc, value, reason in _bad_numbers(data):
        # Before the models: NaN and inf pass ``gt``/``lt`` bounds and TOML accepts them.
        raise _case_error(source, text, {"loc": loc, "type": "value_error", "msg": reason, "input": value}, overridden)
    try:
        case = Case.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        # Report the first error; its key path and reason are what the user must fix.
        raise _case_error(source, text, errors[0], overridden) from None
    resolved = text if not overrides else _dump_toml(data)
    case = case.model_copy(update={"source_text": resolved, "source_path": source})
    if check_resources:
        from coupler.checks import check_memory

        check_memory(case)
    return case


#: Integers must fit the native kernels' int64.
_INT64 = (-(2**63), 2**63 - 1)


def _bad_numbers(data: Any, loc: tuple = ()) -> Iterable[tuple[tuple, Any, str]]:
    """(key path, value, reason) of every non-finite float and every integer beyond int64."""
    if isinstance(data, dict):
        for key, value in data.items():
            yield from _bad_numbers(value, (*loc, key))
    elif isinstance(data, list | tuple):
        for i, value in enumerate(data):
            yield from _bad_numbers(value, (*loc, i))
    elif isinstance(data, float) and not math.isfinite(data):
        yield loc, data, f"must be a finite number (got {data!r})"
    elif isinstance(data, int) and not isinstance(data, bool) and not _INT64[0] <= data <= _INT64[1]:
        yield loc, data, f"integer {data} is beyond the 64-bit range"


def load_case(path: str | Path, overrides: Iterable[str] = (), check_resources: bool = True) -> Case:
    """Load and validate a case file (see :func:`loads_case`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CaseError(f"{path}: no such case file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(f"{path}: cannot read: {exc}") from None
    return loads_case(text, source=str(path), overrides=overrides, check_resources=check_resources)


# --------------------------------------------------------------------------- TOML writing


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"', "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _toml_string(value: str) -> str:
    """A TOML basic string: quotes, backslashes and every control character escaped."""
    out = []
    for ch in value:
        if ch in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(key: str) -> str:
    """A bare key when TOML allows one, else a quoted key."""
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_string(key)


def _dump_toml(data: dict[str, Any], prefix: str = "") -> str:
    """Write parsed TOML data back (tables, arrays of tables, inline values)."""
    lines: list[str] = []
    tables: list[tuple[str, Any]] = []
    for key, value in data.items():
        if isinstance(value, dict) or isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            tables.append((key, value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    out = "\n".join(lines)
    for key, value in tables:
        name = f"{prefix}{_toml_key(key)}"
        if isinstance(value, dict):
            out += f"\n\n[{name}]\n" + _dump_toml(value, prefix=f"{name}.")
        else:
            for item in value:
                out += f"\n\n[[{name}]]\n" + _dump_toml(item, prefix=f"{name}.")
    return out.strip() + "\n"


# --------------------------------------------------------------------------- reference

#: One line per key (unit first): the README's case-file reference is generated from these.
KEY_DOCS: dict[str, str] = {
    "name": "case name (run logs, reports, engine inputs): 1-64 letters, digits or _ . + -",
    "description": "free text, one line of printable characters; never written to an engine input",
    "domain": "table, required: the flume box and its uniform grid",
    "fluids": "table: fluid properties",
    "fluids.water": "table: water",
    "fluids.air": "table: air (used with a free surface)",
    "turbulence": "table: sub-grid turbulence",
    "boundaries": "table: one entry per face, each defaults to a no-slip wall",
    "contact": "table: DEM contact law",
    "time": "table, required: time control",
    "coupling": "table: backend and exchange",
    "output": "table: what is written and how often",
    "domain.lower": "m; lower corner of the box",
    "domain.upper": "m; upper corner of the box",
    "domain.cell_size": "m; one number (cubic cells) or [dx, dy, dz]; each box length must be a whole number of cells",
    "domain.slope": "bed slope S = tan(t) (0 to 0.5): gravity tilted to |g| (sin t, 0, -cos t), x along the bed; "
    "absent = gravity as given",
    "domain.gravity": "m/s2",
    "fluids.water.density": "kg/m3 (998.2 when [fluids.water] is absent)",
    "fluids.water.viscosity": "m2/s, kinematic (1.004e-6 when [fluids.water] is absent)",
    "fluids.air.density": "kg/m3 (1.204 when [fluids.air] is absent)",
    "fluids.air.viscosity": "m2/s, kinematic (1.516e-5 when [fluids.air] is absent)",
    "fluid": "table; absent = a DEM-only scene (`[fluid]` with no keys = single-phase defaults)",
    "fluid.free_surface": "water/air volume-of-fluid on or off",
    "fluid.water_depth": "m above domain.lower z; initial water level",
    "fluid.water_region": "{lower, upper} m; initial water box (union with water_depth)",
    "fluid.initial_velocity": "m/s, initial velocity of the water",
    "fluid.initial_velocity_above": "m, the initial velocity only above this elevation (the water below, in a "
    "bed's pores, starts at rest: no start-up pressure impulse on a settled bed)",
    "fluid.driving_acceleration": "m/s2, uniform body force per unit mass (drives periodic channels: g sin(slope))",
    "fluid.pressure_solver": "pressure Poisson solver; auto = FFT for uniform density, else multigrid",
    "fluid.pressure_tolerance": "relative residual of the pressure solve",
    "fluid.pressure_max_iterations": "iteration cap of the pressure solve",
    "fluid.sor_omega": "SOR relaxation factor in (0, 2); absent = the optimal factor of the grid",
    "fluid.advection": "momentum advection: central (2nd order) or tvd (bounded, high Re)",
    "fluid.surface_tension": "N/m; 0 = off (negligible at flume scale)",
    "fluid.max_velocity": "m/s; a speed above it stops the run as a blow-up (outputs kept)",
    "turbulence.model": "sub-grid model",
    "turbulence.smagorinsky_constant": "C_s (Deardorff 1970 for channel flow)",
    "boundaries.<face>": "face = x_min, x_max, y_min, y_max, z_min, z_max; an inline table {type = ..., ...}",
    "boundaries.<face>.type": "walls: no_slip, free_slip; periodic: both faces of an axis; inflow; outflow; atmosphere",
    "boundaries.<face>.discharge": "m3/s through the face (inflow)",
    "boundaries.<face>.hydrograph": "[[t s, Q m3/s], ...] linear in time, held beyond its ends (inflow)",
    "boundaries.<face>.velocity": "m/s into the domain (inflow)",
    "boundaries.<face>.depth": "m, water depth at the inlet (inflow with a free surface)",
    "boundaries.<face>.wall_function": "no_slip wall: shear stress from the log law at the first cell instead of the "
    "unresolved viscous layer (coarse grids; OpenFOAM: nutUSpaldingWallFunction / nutURoughWallFunction)",
    "boundaries.<face>.roughness": "m, equivalent sand roughness k_s of a wall_function wall (0: smooth)",
    "bed": "table; absent = no bed (the z_min boundary is the floor)",
    "bed.type": "flat = a wall plane at elevation; grains = a fixed rough layer of spheres",
    "bed.elevation": "m; z of the bed base (default domain.lower z)",
    "bed.grain_diameter": "m; diameter of the fixed spheres (type grains)",
    "bed.layers": "layers of fixed spheres",
    "bed.arrangement": "hexagonal close packing or random (jittered, seeded)",
    "bed.seed": "random seed of the fixed layer",
    "grains": "table; absent = a fluid-only scene",
    "grains.density": "kg/m3 (classes may override)",
    "grains.count": "number of grains (or packing_height)",
    "grains.packing_height": "m; grains for a bed this thick at porosity 0.4 (or count)",
    "grains.fraction_basis": "class fractions by mass or by number",
    "grains.seed": "random seed of classes, positions and orientations",
    "grains.placement": "random (non-overlapping, largest first), lattice, or explicit ([[grains.bodies]])",
    "grains.region": "{lower, upper} m; where grains are placed (default: the domain above the bed)",
    "grains.initial_velocity": "m/s",
    "grains.random_orientation": "uniformly random initial orientations",
    "grains.classes": "array of tables [[grains.classes]], one per size class",
    "grains.classes.name": "class name (unique; 1-64 letters, digits or _ . + -)",
    "grains.classes.diameter": "m; equivalent-volume diameter",
    "grains.classes.fraction": "relative fraction (normalised over the classes)",
    "grains.classes.shape": "thesis (natural gravel, a:b:c = 1:0.75:0.55), sphere, axes, spheres",
    "grains.classes.axes": "[a, b, c] axis ratios, a >= b >= c (shape axes)",
    "grains.classes.spheres": "[[x, y, z, r], ...] m, scaled to diameter (shape spheres)",
    "grains.classes.density": "kg/m3 (default grains.density)",
    "grains.classes.shape_seed": "seed of the clump generator (default 1000 + class index)",
    "grains.bodies": "array of tables [[grains.bodies]] for placement explicit",
    "grains.bodies.class": "class name",
    "grains.bodies.position": "m; centre of mass",
    "grains.bodies.velocity": "m/s",
    "grains.bodies.quaternion": "unit quaternion, scalar first, body-to-world",
    "grains.bodies.omega": "rad/s, world frame",
    "grains.feed": "gravel fed at the inlet (native DEM): { rate = kg/s, classes = [names], start = s, region = "
    "{lower, upper}, velocity = [m/s], recirculate = false }",
    "grains.feed.rate": "kg/s of grains entering, shared among the fed classes by their mass fractions (required "
    "unless recirculate)",
    "grains.feed.recirculate": "every grain that leaves the box enters again in the feed region (a recirculating "
    "flume: the grains in the box are conserved)",
    "grains.feed.classes": "names of the fed classes (default: all)",
    "grains.feed.start": "s; time the feed begins",
    "grains.feed.region": "{lower, upper} m; where fed grains enter (default: the first 2 D_max of the box above the "
    "bed, up to the inflow's water level)",
    "grains.feed.velocity": "m/s; entry velocity (default: the inflow speed along x, else at rest)",
    "grains.initial": "start from the grains of an earlier run: { run = RUN_DIR, frame = -1, velocity = keep | rest }",
    "grains.initial.run": "the run folder (or its results.h5), relative to the case file",
    "grains.initial.frame": "frame index of that run (negative: from the end)",
    "grains.initial.velocity": "keep the run's velocities or start at rest",
    "contact.model": "hooke = the thesis's linear Voigt model; hertz = Hertz-Mindlin",
    "contact.normal_stiffness": "N/m (hooke)",
    "contact.tangential_stiffness": "N/m (hooke); default kn 2(1-nu)/(2-nu)",
    "contact.youngs_modulus": "Pa (hertz)",
    "contact.poisson_ratio": "(hertz; and the default kt/kn of hooke)",
    "contact.restitution": "normal coefficient of restitution; damping zeta = -ln e / sqrt(pi^2 + ln^2 e)",
    "contact.friction": "Coulomb friction coefficient between grains",
    "contact.wall_friction": "grain-wall friction (default contact.friction)",
    "contact.rolling_friction": "rolling resistance mu_r, constant directional torque mu_r F_n R* (LIGGGHTS cdt); "
    "0 = the thesis model",
    "contact.tangential_cap": "Coulomb cap on spring + dashpot (total) or on the spring only with the dashpot "
    "dropped while sliding (spring, as LIGGGHTS 3.8)",
    "time.end": "s",
    "time.dt": "s; fixed fluid step (refused above the CFL/viscous limit); absent = adaptive",
    "time.cfl": "target Courant number of the adaptive step",
    "time.max_dt": "s; cap of the adaptive step",
    "time.dem_dt": "s; fixed DEM step (refused above t_c/20); absent = dem_dt_fraction t_c",
    "time.dem_dt_fraction": "DEM step as a fraction of the contact duration t_c (<= 1/20)",
    "time.dem_substeps": "DEM sub-steps per fluid step (absent = from the DEM limit)",
    "coupling.backend": "shorthand for both engines: native (native fluid + native DEM) or external "
    "(OpenFOAM + LIGGGHTS); coupling.fluid / coupling.dem override one of them",
    "coupling.fluid": "fluid engine: native or openfoam (absent = from coupling.backend)",
    "coupling.dem": "DEM engine: native or liggghts (absent = from coupling.backend)",
    "coupling.transport": "OpenFOAM exchange: unix (Unix socket), tcp (127.0.0.1 only) or file",
    "coupling.ranks": "MPI ranks of OpenFOAM",
    "coupling.dem_ranks": "MPI ranks of LIGGGHTS",
    "coupling.timeout": "s; longest wait on an external engine before it is reported silent (absent = sized "
    "from the measured step time)",
    "coupling.reset": "native solid reset: auto (limit for grains of >= 5 cells per diameter, blend for coarser "
    "grains and the fixed bed), limit (u = u_s wherever alpha > 0, the dt -> 0 limit of Eq. (A.3.70)) or blend "
    "(Eq. (A.3.70) as written, mass-weighted once per step)",
    "coupling.force_model": "native fluid force on a grain: exchange (momentum the reset takes from the fluid) or "
    "stress (Eq. (A.3.43) integral of -grad P + div(2 mu S) over alpha)",
    "output.interval": "s of simulated time between frames (default time.end/100)",
    "output.fields": "fluid snapshot fields: alpha_water, velocity, pressure, solid_fraction, nu_t",
    "output.vtk": "write a VTK series (vtk/*.pvd) besides results.h5",
    "output.contacts": "store contact pairs and forces per frame",
    "output.max_frames": "most frames a run may write (time.end / output.interval); raise it for longer series",
    "output.checkpoint_interval": "s of simulated time between checkpoints (taken at the first frame at or after "
    "it; absent = 10 output intervals); coupler run --resume continues from the last one",
}

_TABLE_MODELS: dict[str, type[BaseModel]] = {}


def _fields_of(model: type[BaseModel], prefix: str) -> list[tuple[str, Any]]:
    rows = []
    for name, info in model.model_fields.items():
        if name in ("source_text", "source_path"):
            continue
        key = info.alias or name
        path = f"{prefix}{key}"
        inner = _inner_model(info.annotation)
        if model is Boundaries:
            path = f"{prefix}<face>"
            if rows:
                continue
        rows.append((path, info))
        if inner is not None and inner not in (Box,):
            rows.extend(_fields_of(inner, path + "."))
    return rows


def _describe_type(info: Any) -> str:
    text = str(info.annotation)
    literal = re.findall(r"Literal\[([^\]]*)\]", text)
    if literal:
        return "one of " + literal[0].replace("'", "")
    for word, name in (("tuple[", "list"), ("bool", "bool"), ("int", "int"), ("float", "number"), ("str", "string")):
        if word in text:
            return name
    if "Box" in text:
        return "table {lower, upper}"
    return "table"


def _describe_default(info: Any) -> str:
    if info.is_required():
        return "required"
    default = info.default
    if isinstance(default, BaseModel):
        return "(table defaults)"
    if default is None:
        return "absent"
    if isinstance(default, tuple):
        return "[" + ", ".join(str(v) for v in default) + "]"
    if isinstance(default, bool):
        return "true" if default else "false"
    if isinstance(default, str):
        return f'"{default}"'
    return f"{default:g}" if isinstance(default, float) else str(default)


def case_reference() -> str:
    """The case-file reference as a Markdown table (every key, unit, default, allowed values)."""
    lines = ["| key | type / allowed | default | meaning (unit) |", "|---|---|---|---|"]
    for path, info in _fields_of(Case, ""):
        doc = KEY_DOCS.get(path)
        if doc is None:
            raise KeyError(f"case key {path} has no entry in KEY_DOCS")
        lines.append(f"| `{path}` | {_describe_type(info)} | {_describe_default(info)} | {doc} |")
    return "\n".join(lines) + "\n"
