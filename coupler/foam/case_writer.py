"""Write a :class:`coupler.case.Case` as an OpenFOAM (v1912) case folder.

The scene picks the solver: ``interFoam`` (water and air, VOF) when ``fluid.free_surface``
is set, ``pimpleFoam`` (one incompressible fluid, the case's water) otherwise. The writer
produces ``system/`` (blockMeshDict, controlDict, fvSchemes, fvSolution, decomposeParDict
from ``foam_templates/``), ``constant/`` (transportProperties, g, turbulenceProperties) and
``0/`` (U, p_rgh or p, alpha.water written directly from the initial water region, nut
with LES). The boundary conditions come from the case's faces:

============  ==========================================  ==========================  ==============
case face     U                                           p_rgh (interFoam) / p       alpha.water
============  ==========================================  ==========================  ==============
no_slip       noSlip                                      fixedFluxPressure / zeroG.  zeroGradient
free_slip     slip                                        fixedFluxPressure / zeroG.  zeroGradient
inflow Q      variableHeightFlowRateInletVelocity /       fixedFluxPressure / zeroG.  fixedValue
              flowRateInletVelocity (hydrograph: table)                               (wet fraction)
inflow U      fixedValue (U n, wet part of the inlet)     fixedFluxPressure / zeroG.  fixedValue
outflow       inletOutlet (0 back-flow)                   zeroGradient (fixedValue 0  zeroGradient
                                                          without an atmosphere) / 0
atmosphere    pressureInletOutletVelocity                 totalPressure p0 = 0        inletOutlet (air)
periodic      cyclic                                      cyclic                      cyclic
============  ==========================================  ==========================  ==============
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.case import Case
from coupler.checks import check_fixed_dt, speed_scale
from coupler.errors import CaseError
from coupler.foam.dictionary import Dimensions, FoamFile, Quoted, read_foam_file, write_foam_file
from coupler.foam.fields import DIMENSIONLESS, FoamField, write_field
from coupler.foam.mesh import FACES, BoxGrid, block_mesh_dict, patch_type
from coupler.foam.runner import set_decomposition

__all__ = [
    "TEMPLATES",
    "FoamCase",
    "bed_cells",
    "check_foam_case",
    "seal_open_faces_below_bed",
    "box_overlap_fraction",
    "initial_water_fraction",
    "inlet_wet_fraction",
    "select_solver",
    "smagorinsky_ck",
    "write_coupling",
    "write_foam_case",
]

#: Folder of the dictionaries that the writer fills (repository root / foam_templates).
TEMPLATES = Path(__file__).resolve().parents[2] / "foam_templates"

#: Dissipation constant of OpenFOAM's Smagorinsky model (v1912 default).
SMAGORINSKY_CE = 1.048

_DIM_VELOCITY = Dimensions((0, 1, -1, 0, 0, 0, 0))
_DIM_PRESSURE = Dimensions((1, -1, -2, 0, 0, 0, 0))
_DIM_KINEMATIC_PRESSURE = Dimensions((0, 2, -2, 0, 0, 0, 0))
_DIM_VISCOSITY = Dimensions((0, 2, -1, 0, 0, 0, 0))


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class FoamCase:
    """An OpenFOAM case folder written from a coupler case.

    Attributes
    ----------
    path
        The case folder.
    solver
        ``interFoam`` or ``pimpleFoam``.
    grid
        The box grid (OpenFOAM cell order).
    fields
        Names of the fields written in ``0/``.
    pressure
        ``p_rgh`` (interFoam, Pa) or ``p`` (pimpleFoam, kinematic m2/s2).
    ranks
        MPI ranks the case is decomposed for (1 = serial).
    patches
        Case face -> OpenFOAM patch type.
    bed_cells
        Cells of the box grid (OpenFOAM order) that the fixed bed fills, removed from the mesh
        (None without a bed).
    mesh_steps
        OpenFOAM programs (name, arguments) that build the mesh, in order.
    """

    path: Path
    solver: str
    grid: BoxGrid
    fields: tuple[str, ...]
    pressure: str
    ranks: int
    patches: dict[str, str]
    bed_cells: npt.NDArray[np.int64] | None = None
    mesh_steps: tuple[tuple[str, tuple[str, ...]], ...] = (("blockMesh", ()),)

    @property
    def fluid_cells(self) -> npt.NDArray[np.int64]:
        """Cells of the box grid (OpenFOAM order) that the OpenFOAM mesh keeps, ascending."""
        if self.bed_cells is None:
            return np.arange(self.grid.n_cells, dtype=np.int64)
        keep = np.ones(self.grid.n_cells, dtype=bool)
        keep[self.bed_cells] = False
        return np.flatnonzero(keep).astype(np.int64)

    @property
    def free_surface(self) -> bool:
        return self.solver == "interFoam"


def select_solver(case: Case) -> str:
    """``interFoam`` for a free-surface scene, ``pimpleFoam`` otherwise.

    Raises
    ------
    CaseError
        If the case has no fluid.
    """
    if case.fluid is None:
        raise CaseError(f"{case.source_path}: fluid: OpenFOAM needs a [fluid] table (this is a DEM-only case)")
    return "interFoam" if case.fluid.free_surface else "pimpleFoam"


def smagorinsky_ck(cs: float, ce: float = SMAGORINSKY_CE) -> float:
    """OpenFOAM's ``Ck`` that gives the Smagorinsky constant ``cs``.

    OpenFOAM's Smagorinsky model computes nu_t = Ck Delta sqrt(k) with k from the local
    equilibrium Ce k^(3/2) / Delta = 2 nu_t |S|^2 (Fureby et al. 1997), which equals
    nu_t = (Cs Delta)^2 sqrt(2 S:S) (Deardorff 1970) when Cs^2 = Ck sqrt(Ck / Ce), i.e.
    Ck = (Cs^2 sqrt(Ce))^(2/3).

    Parameters
    ----------
    cs
        Smagorinsky constant (dimensionless, e.g. 0.1).
    ce
        OpenFOAM's dissipation constant (default 1.048).
    """
    return float((cs * cs * math.sqrt(ce)) ** (2.0 / 3.0))


def box_overlap_fraction(
    lower: npt.NDArray[np.float64], upper: npt.NDArray[np.float64],
    box_lower: npt.ArrayLike, box_upper: npt.ArrayLike,
) -> npt.NDArray[np.float64]:
    """Fraction of each axis-aligned cell [lower, upper] covered by one box (exact).

    Parameters
    ----------
    lower, upper
        Cell corners, arrays of shape (n, d) (m).
    box_lower, box_upper
        The box's corners (d,) (m); -inf / +inf for unbounded sides.
    """
    lo = np.maximum(lower, np.asarray(box_lower, dtype=np.float64))
    hi = np.minimum(upper, np.asarray(box_upper, dtype=np.float64))
    covered = np.clip(hi - lo, 0.0, None) / (upper - lower)
    return np.prod(covered, axis=1)


def _water_boxes(case: Case) -> list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]:
    fluid = case.fluid
    boxes = []
    if fluid is None:
        return boxes
    if fluid.water_depth is not None:
        top = case.domain.lower[2] + fluid.water_depth
        boxes.append((np.array([-np.inf, -np.inf, -np.inf]), np.array([np.inf, np.inf, top])))
    if fluid.water_region is not None:
        boxes.append((np.asarray(fluid.water_region.lower, float), np.asarray(fluid.water_region.upper, float)))
    return boxes


def initial_water_fraction(case: Case, grid: BoxGrid) -> npt.NDArray[np.float64]:
    """alpha.water of each cell (OpenFOAM order): volume fraction of the initial water.

    The initial water is the union of the layer below ``fluid.water_depth`` (above the
    domain's lower z) and the box ``fluid.water_region``; both are axis-aligned, so the
    union's overlap with each cell is exact: |A u B| = |A| + |B| - |A n B|.
    """
    centres = grid.cell_centres()
    half = 0.5 * grid.spacing
    lo, hi = centres - half, centres + half
    boxes = _water_boxes(case)
    alpha = np.zeros(grid.n_cells)
    if not boxes:
        return alpha
    for blo, bhi in boxes:
        alpha += box_overlap_fraction(lo, hi, blo, bhi)
    if len(boxes) == 2:
        (alo, ahi), (blo, bhi) = boxes
        alpha -= box_overlap_fraction(lo, hi, np.maximum(alo, blo), np.minimum(ahi, bhi))
    return np.clip(alpha, 0.0, 1.0)


def inlet_wet_fraction(case: Case, grid: BoxGrid, face: str, depth: float | None) -> npt.NDArray[np.float64]:
    """Wet fraction of each face of an inflow patch: the part below ``depth`` above the floor.

    ``depth`` None (no free surface) gives 1 everywhere.
    """
    n = grid.face_count(face)
    if depth is None:
        return np.ones(n)
    z = grid.face_centres(face)[:, 2]
    if face[0] == "z":
        raise CaseError(f"{case.source_path}: boundaries.{face}: an inflow with a depth must be a side face")
    dz = grid.spacing[2]
    top = case.domain.lower[2] + depth
    return np.clip((top - (z - 0.5 * dz)) / dz, 0.0, 1.0)


def _flow_rate_function(face: str, case: Case) -> tuple[Any, ...]:
    """Function1 of the discharge (m3/s): ``constant Q`` or ``table ((t Q) ...)``."""
    b = case.boundaries.face(face)
    if b.discharge is not None:
        return ("constant", float(b.discharge))
    assert b.hydrograph is not None
    return ("table", [[float(t), float(q)] for t, q in b.hydrograph])


def _boundary_conditions(
    case: Case, grid: BoxGrid, solver: str, bed: npt.NDArray[np.int64]
) -> dict[str, dict[str, dict[str, Any]]]:
    """Field name -> patch -> boundary dictionary (no inflow into the cells of the fixed bed)."""
    in_bed = np.zeros(grid.n_cells, dtype=bool)
    in_bed[bed] = True
    interfoam = solver == "interFoam"
    pname = "p_rgh" if interfoam else "p"
    types = {f: case.boundaries.face(f).type for f in FACES}
    has_atmosphere = "atmosphere" in types.values()
    les = case.turbulence.model == "smagorinsky"
    out: dict[str, dict[str, dict[str, Any]]] = {"U": {}, pname: {}}
    if interfoam:
        out["alpha.water"] = {}
    if les:
        out["nut"] = {}
    zero_vec = (0.0, 0.0, 0.0)
    wall_p = {"type": "fixedFluxPressure", "value": 0.0} if interfoam else {"type": "zeroGradient"}
    for face, kind in types.items():
        U: dict[str, Any]
        p: dict[str, Any]
        alpha: dict[str, Any] = {"type": "zeroGradient"}
        nut: dict[str, Any] = {"type": "zeroGradient"}
        if kind == "periodic":
            U = p = alpha = nut = {"type": "cyclic"}
        elif kind == "no_slip":
            U, p = {"type": "noSlip"}, dict(wall_p)
            b = case.boundaries.face(face)
            if b.wall_function and b.roughness > 0.0:
                nut = {"type": "nutURoughWallFunction", "roughnessHeight": b.roughness, "roughnessConstant": 0.5,
                       "roughnessFactor": 1.0, "value": 0.0}
            elif b.wall_function:
                nut = {"type": "nutUSpaldingWallFunction", "value": 0.0}
        elif kind == "free_slip":
            U, p = {"type": "slip"}, dict(wall_p)
        elif kind == "inflow":
            b = case.boundaries.face(face)
            wet = inlet_wet_fraction(case, grid, face, b.depth if interfoam else None)
            open_face = ~in_bed[grid.face_cells(face)]
            p = dict(wall_p)
            if interfoam:
                alpha = {"type": "fixedValue", "value": wet}
            if b.velocity is not None:
                inflow = (wet * open_face)[:, None] * (b.velocity * grid.inward_normal(face))
                U = {"type": "fixedValue", "value": inflow}
            elif interfoam:
                U = {"type": "variableHeightFlowRateInletVelocity", "flowRate": _flow_rate_function(face, case),
                     "alpha": "alpha.water", "value": zero_vec}
            else:
                U = {"type": "flowRateInletVelocity", "volumetricFlowRate": _flow_rate_function(face, case),
                     "value": zero_vec}
        elif kind == "outflow":
            U = {"type": "inletOutlet", "inletValue": zero_vec, "value": zero_vec}
            if interfoam and has_atmosphere:
                p = {"type": "zeroGradient"}
            else:
                p = {"type": "fixedValue", "value": 0.0}
        elif kind == "atmosphere":
            U = {"type": "pressureInletOutletVelocity", "value": zero_vec}
            p = {"type": "totalPressure", "p0": 0.0, "value": 0.0}
            if interfoam:
                alpha = {"type": "inletOutlet", "inletValue": 0.0, "value": 0.0}
        else:  # pragma: no cover - the case model admits no other type
            raise CaseError(f"{case.source_path}: boundaries.{face}.type: {kind!r} has no OpenFOAM mapping")
        out["U"][face] = U
        out[pname][face] = p
        if interfoam:
            out["alpha.water"][face] = alpha
        if les:
            out["nut"][face] = nut
    return out


def _check_supported(case: Case, solver: str) -> None:
    src = case.source_path
    fluid = case.fluid
    assert fluid is not None
    periodic = any(case.boundaries.periodic)
    drive = np.asarray(fluid.driving_acceleration, dtype=float)
    if solver == "interFoam" and periodic and np.any(drive != 0.0):
        raise CaseError(
            f"{src}: fluid.driving_acceleration: stock interFoam has no density-weighted body force and a "
            "tilted gravity is not periodic in p_rgh; use inflow/outflow faces or the native backend")
    if fluid.surface_tension > 0 and solver != "interFoam":
        raise CaseError(f"{src}: fluid.surface_tension: needs a free surface (interFoam)")
    for face in FACES:
        if case.boundaries.face(face).wall_function and case.turbulence.model != "smagorinsky":
            raise CaseError(f"{src}: boundaries.{face}.wall_function: OpenFOAM's wall functions act through nut: "
                            "needs turbulence.model = 'smagorinsky' on the openfoam fluid")


def check_foam_case(case: Case) -> None:
    """The refusals of :func:`write_foam_case` that depend on the case alone, for the preflight.

    Run before the run folder exists (:func:`coupler.preflight.preflight`), so that a scene stock
    OpenFOAM cannot run leaves nothing behind: no fluid, a periodic interFoam scene with a driving
    acceleration, surface tension without a free surface, a fixed bed above a floor that is no wall.

    Raises
    ------
    CaseError
        The first refusal, naming the key.
    """
    _check_supported(case, select_solver(case))
    floor = case.boundaries.z_min.type
    if case.bed is not None and floor not in ("no_slip", "free_slip") and len(
            bed_cells(case, BoxGrid.from_domain(case.domain))):
        raise CaseError(f"{case.source_path}: boundaries.z_min: a fixed bed needs a wall floor, not {floor}")


def bed_cells(case: Case, grid: BoxGrid, samples: int = 3) -> npt.NDArray[np.int64]:
    """Cells (OpenFOAM order) that the fixed bed fills at least half.

    A flat bed fills the cells below ``bed.elevation``; a grain bed the cells of which at
    least half of ``samples**3`` sub-cell points lie inside the union of the fixed spheres
    (:func:`coupler.placement.fixed_bed_spheres`). Without a bed: no cells.
    """
    bed = case.bed
    if bed is None:
        return np.zeros(0, dtype=np.int64)
    centres = grid.cell_centres()
    if bed.type == "flat":
        z0 = case.domain.lower[2] if bed.elevation is None else bed.elevation
        return np.flatnonzero(centres[:, 2] < z0).astype(np.int64)
    from scipy.spatial import cKDTree

    from coupler.placement import fixed_bed_spheres

    sphere_c, sphere_r = fixed_bed_spheres(case)
    if len(sphere_r) == 0:
        return np.zeros(0, dtype=np.int64)
    r_max = float(np.max(sphere_r))
    top = float(np.max(sphere_c[:, 2] + sphere_r))
    near = np.flatnonzero(centres[:, 2] - 0.5 * grid.spacing[2] < top)
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    ox, oy, oz = np.meshgrid(offsets, offsets, offsets, indexing="ij")
    sub = np.stack([ox.ravel(), oy.ravel(), oz.ravel()], axis=1) * grid.spacing
    points = (centres[near, None, :] + sub[None, :, :]).reshape(-1, 3)
    tree = cKDTree(sphere_c)
    k = min(8, len(sphere_r))  # overlapping neighbours of a point: a few at most
    dist, idx = tree.query(points, k=k, distance_upper_bound=r_max)
    dist, idx = dist.reshape(len(points), k), idx.reshape(len(points), k)
    found = idx < len(sphere_r)
    radius = np.where(found, sphere_r[np.minimum(idx, len(sphere_r) - 1)], 0.0)
    inside = np.any(found & (dist < radius), axis=1)
    fraction = inside.reshape(len(near), -1).mean(axis=1)
    return _with_enclosed_pockets(grid, near[fraction >= 0.5].astype(np.int64))


def _with_enclosed_pockets(grid: BoxGrid, bed: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """The bed cells plus fluid cells that the bed cuts off from the main flow.

    A pocket of fluid enclosed by bed spheres is a separate region with its own undetermined
    pressure level; the largest face-connected region of fluid cells is kept, the rest is bed.
    """
    from scipy import ndimage

    solid = np.zeros(grid.n_cells, dtype=bool)
    solid[bed] = True
    labels, count = ndimage.label(~grid.from_foam_order(solid))
    if count <= 1:
        return bed
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    keep = int(np.argmax(sizes))
    fluid = grid.to_foam_order(labels == keep)
    return np.flatnonzero(~fluid).astype(np.int64)


def seal_open_faces_below_bed(case: Case, grid: BoxGrid, bed: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Add to the bed the cells next to inflow and outflow faces that lie below the top of the bed.

    Without it the water leaves through the pores of the fixed bed at the outlet as a jet and
    the inlet pushes water into pores that lead nowhere (measured on cases/open_channel.toml at
    0.02 m: 3.2 m/s in a 1.4 m/s channel; 2.2 m/s with the outlet sealed; 1.7 m/s with both, in the
    air at the surface, 1.54 m/s in the water);
    sealed, the flow enters and leaves over the bed, as over the sills of a flume.
    """
    if len(bed) == 0:
        return bed
    top = float(np.max(grid.cell_centres()[bed, 2])) + 0.5 * float(grid.spacing[2])
    extra = []
    centres = grid.cell_centres()
    for face in FACES:
        if case.boundaries.face(face).type in ("inflow", "outflow") and face[0] != "z":
            cells = grid.face_cells(face)
            extra.append(cells[centres[cells, 2] < top])
    if not extra:
        return bed
    return _with_enclosed_pockets(grid, np.union1d(bed, np.concatenate(extra)).astype(np.int64))


def _first_time_step(case: Case, grid: BoxGrid) -> float:
    """A first dt (s) inside the CFL limit for the fastest speed of the scene (:func:`coupler.checks.speed_scale`)."""
    scale, _ = speed_scale(case)
    dt = case.time.cfl * float(np.min(grid.spacing)) / scale
    if case.time.max_dt is not None:
        dt = min(dt, case.time.max_dt)
    return min(dt, case.output_interval)


def _template(name: str) -> FoamFile:
    path = TEMPLATES / name
    if not path.is_file():
        raise CaseError(f"{path}: OpenFOAM template missing from the installation")
    return read_foam_file(path)


def write_foam_case(
    case: Case,
    dest: str | Path,
    *,
    write_format: str = "binary",
    ranks: int | None = None,
    overwrite: bool = False,
    cut_bed: bool = True,
) -> FoamCase:
    """Write the OpenFOAM case of a coupler case into ``dest``.

    Parameters
    ----------
    case
        The validated case; it needs a ``[fluid]`` table.
    dest
        Case folder to create.
    write_format
        ``binary`` (default, bit-exact) or ``ascii`` for the fields and OpenFOAM's output.
    ranks
        MPI ranks to decompose for (default ``coupling.ranks``).
    overwrite
        Replace an existing folder.
    cut_bed
        Cut the fixed bed out of the mesh as a staircase (the fluid-only path). A coupled run
        passes False: the mesh stays the whole box and the bed reaches OpenFOAM as solid at
        rest through the plugin (``alpha.solid``, ``Us = 0``), as on the native path.

    Returns
    -------
    FoamCase
        What was written (solver, grid, fields, patches).

    Raises
    ------
    CaseError
        If the scene is not supported by stock OpenFOAM (message names the key and why).
    """
    solver = select_solver(case)
    _check_supported(case, solver)
    if write_format not in ("binary", "ascii"):
        raise CaseError(f"write_format must be binary or ascii, not {write_format!r}")
    ranks = case.coupling.ranks if ranks is None else ranks
    if ranks < 1:
        raise CaseError(f"coupling.ranks: must be >= 1, got {ranks}")
    path = Path(dest)
    if path.exists():
        if not overwrite:
            raise CaseError(f"{path}: OpenFOAM case folder exists (pass overwrite=True to replace it)")
        shutil.rmtree(path)
    (path / "0").mkdir(parents=True)
    fluid = case.fluid
    assert fluid is not None
    grid = BoxGrid.from_domain(case.domain)
    binary = write_format == "binary"
    interfoam = solver == "interFoam"
    water, air = case.fluids.water, case.fluids.air
    les = case.turbulence.model == "smagorinsky"

    # ---- system/
    write_foam_file(path / "system" / "blockMeshDict", block_mesh_dict(case))
    control = _template("controlDict")
    body = control.body
    assert isinstance(body, dict)
    fixed_dt = case.time.dt is not None
    if fixed_dt:
        check_fixed_dt(case)  # the rule of every fluid engine (also checked before the run folder exists)
    body["application"] = solver
    body["endTime"] = float(case.time.end)
    body["deltaT"] = float(case.time.dt) if fixed_dt else _first_time_step(case, grid)
    body["writeControl"] = "runTime" if fixed_dt else "adjustable"
    body["writeInterval"] = float(case.output_interval)
    body["writeFormat"] = write_format
    body["adjustTimeStep"] = "no" if fixed_dt else "yes"
    body["maxCo"] = float(case.time.cfl)
    body["maxAlphaCo"] = float(case.time.cfl)
    body["maxDeltaT"] = float(case.time.max_dt if case.time.max_dt is not None else case.output_interval)
    write_foam_file(path / "system" / "controlDict", control)

    schemes = _template(f"{solver}/fvSchemes")
    div = schemes.body["divSchemes"]  # type: ignore[index]
    key = "div(rhoPhi,U)" if interfoam else "div(phi,U)"
    div[key] = ("Gauss", "linearUpwind", "grad(U)") if fluid.advection == "tvd" else ("Gauss", "linear")
    if les:
        div["div(phi,k)"] = ("Gauss", "limitedLinear", 1)
    write_foam_file(path / "system" / "fvSchemes", schemes)

    solution = _template(f"{solver}/fvSolution")
    pname = "p_rgh" if interfoam else "p"
    solution.body["solvers"][pname]["tolerance"] = float(fluid.pressure_tolerance)  # type: ignore[index]
    solution.body["solvers"][pname]["maxIter"] = int(fluid.pressure_max_iterations)  # type: ignore[index]
    write_foam_file(path / "system" / "fvSolution", solution)

    write_foam_file(path / "system" / "decomposeParDict", _template("decomposeParDict"))
    if ranks > 1:
        set_decomposition(path, ranks)

    drive = np.asarray(fluid.driving_acceleration, dtype=float)
    gravity = np.asarray(case.domain.gravity, dtype=float)
    options: dict[str, Any] = {}
    if np.any(drive != 0.0):
        if interfoam:
            # a body force per unit mass adds to gravity exactly (rho a); _check_supported refused periodic faces
            gravity = gravity + drive
        else:
            options["drivingAcceleration"] = {
                "type": "vectorSemiImplicitSource", "active": "yes", "selectionMode": "all",
                "volumeMode": "specific",
                "injectionRateSuSp": {"U": [[float(v) for v in drive], 0.0]},
            }
    bed = seal_open_faces_below_bed(case, grid, bed_cells(case, grid)) if cut_bed else np.zeros(0, np.int64)
    mesh_steps: list[tuple[str, tuple[str, ...]]] = [("blockMesh", ())]
    if len(bed):
        # the fixed bed leaves the mesh: topoSet marks the fluid cells (all but the bed), subsetMesh
        # keeps them (in ascending order) and turns the exposed faces into the floor wall z_min
        if case.boundaries.z_min.type not in ("no_slip", "free_slip"):
            raise CaseError(f"{case.source_path}: boundaries.z_min: a fixed bed needs a wall floor, "
                            f"not {case.boundaries.z_min.type}")
        topo = {"actions": [
            {"name": "fluid", "type": "cellSet", "action": "new", "source": "labelToCell",
             "sourceInfo": {"value": [int(c) for c in bed]}},
            {"name": "fluid", "type": "cellSet", "action": "invert"},
        ]}
        write_foam_file(path / "system" / "topoSetDict", FoamFile(_header("topoSetDict", "system"), topo))
        mesh_steps += [("topoSet", ()), ("subsetMesh", ("fluid", "-patch", "z_min", "-overwrite"))]
    if options:
        # constant/fvOptions: v1912 reads it before (and then instead of) system/fvOptions, so the coupled
        # run adds its plugin option to this same file
        write_foam_file(path / "constant" / "fvOptions", FoamFile(_header("fvOptions", "constant"), options))

    # ---- constant/
    g_file = FoamFile({"version": "2.0", "format": "ascii", "class": "uniformDimensionedVectorField",
                       "location": Quoted("constant"), "object": "g"},
                      {"dimensions": Dimensions((0, 1, -2, 0, 0, 0, 0)), "value": [float(v) for v in gravity]})
    write_foam_file(path / "constant" / "g", g_file)
    if interfoam:
        transport: dict[str, Any] = {
            "phases": ["water", "air"],
            "water": {"transportModel": "Newtonian", "nu": float(water.viscosity), "rho": float(water.density)},
            "air": {"transportModel": "Newtonian", "nu": float(air.viscosity), "rho": float(air.density)},
            "sigma": float(fluid.surface_tension),
        }
    else:
        transport = {"transportModel": "Newtonian", "nu": (_DIM_VISCOSITY, float(water.viscosity)),
                     "rho": float(water.density)}
    write_foam_file(path / "constant" / "transportProperties",
                    FoamFile(_header("transportProperties", "constant"), transport))
    if les:
        turbulence: dict[str, Any] = {"simulationType": "LES", "LES": {
            "LESModel": "Smagorinsky", "turbulence": "on", "printCoeffs": "on", "delta": "cubeRootVol",
            "cubeRootVolCoeffs": {"deltaCoeff": 1},
            "SmagorinskyCoeffs": {"Ck": smagorinsky_ck(case.turbulence.smagorinsky_constant),
                                  "Ce": SMAGORINSKY_CE},
        }}
    else:
        turbulence = {"simulationType": "laminar"}
    write_foam_file(path / "constant" / "turbulenceProperties",
                    FoamFile(_header("turbulenceProperties", "constant"), turbulence))

    # ---- 0/
    bcs = _boundary_conditions(case, grid, solver, bed)
    velocity = np.array(np.broadcast_to(np.asarray(fluid.initial_velocity, dtype=float), (grid.n_cells, 3)))
    velocity[bed] = 0.0
    if fluid.initial_velocity_above is not None:
        velocity[grid.cell_centres()[:, 2] <= fluid.initial_velocity_above] = 0.0
    fields: list[FoamField] = [
        FoamField("U", "volVectorField", _DIM_VELOCITY, np.ascontiguousarray(velocity), bcs["U"]),
        FoamField(pname, "volScalarField", _DIM_PRESSURE if interfoam else _DIM_KINEMATIC_PRESSURE, 0.0,
                  bcs[pname]),
    ]
    if interfoam:
        fields.append(FoamField("alpha.water", "volScalarField", DIMENSIONLESS,
                                initial_water_fraction(case, grid), bcs["alpha.water"]))
    if les:
        fields.append(FoamField("nut", "volScalarField", _DIM_VISCOSITY, 0.0, bcs["nut"]))
    for f in fields:
        write_field(path / "0" / f.name, f, binary=binary)
    return FoamCase(path=path, solver=solver, grid=grid, fields=tuple(f.name for f in fields), pressure=pname,
                    ranks=ranks, patches={face: patch_type(case.boundaries.face(face).type) for face in FACES},
                    bed_cells=bed if len(bed) else None, mesh_steps=tuple(mesh_steps))


def _header(obj: str, location: str) -> dict[str, Any]:
    return {"version": "2.0", "format": "ascii", "class": "dictionary", "location": Quoted(location),
            "object": obj}


#: Largest time OpenFOAM may reach in an orchestrated run (s): the orchestrator ends it with STOP.
ORCHESTRATED_END_TIME = 1.0e9


def write_coupling(
    foam_case: FoamCase,
    case: Case,
    *,
    plugin: str | Path,
    function_object: dict[str, Any],
    reset: str | None = "blend",
    rho_solid: float | None = None,
    orchestrated: bool = True,
) -> None:
    """Wire the coupler plugin into a written case: the orchestrator drives every step.

    Adds to ``system/controlDict`` the plugin library (``libs``), the exchange function object
    (``functions { coupler {...} }``), and the stepping of an orchestrated run:
    ``adjustTimeStep no`` (the step comes in every SOLID message and OpenFOAM applies it with
    ``Time::setDeltaT``), ``writeControl timeStep`` with no periodic writes (the orchestrator
    asks for checkpoints), ``endTime`` far away (the orchestrator stops OpenFOAM). With a
    ``reset``, merges the ``couplerSolidReset`` fvOption into ``constant/fvOptions`` beside any
    driving-force option and writes ``0/alpha.solid``, ``0/Us``, ``0/rho.solid`` and
    ``0/limit.solid`` (zero; ``cyclic`` on periodic faces, ``zeroGradient`` elsewhere).

    Parameters
    ----------
    foam_case
        The case of :func:`write_foam_case`.
    case
        Its coupler case.
    plugin
        Absolute path of ``libcouplerFoam.so``.
    function_object
        The ``couplerExchange`` entry (:meth:`coupler.foam.exchange.FoamExchange.function_object`).
    reset
        ``blend`` (Eq. (A.3.70)), ``limit`` (U = Us where alpha > 0), ``field`` (per cell, from
        ``limit.solid``) or None for a fluid-only run (no fvOption, no solid fields). The fvOption
        forces the momentum matrix (``forcing matrix``: the row of a limit cell set to ``Us``,
        a blended row relaxed towards it), so that the pressure equation sees the solid, as the
        native fluid's projection of its reset prediction does.
    rho_solid
        Density of a solid cell without its own ``rho.solid`` (kg/m3; default ``grains.density``
        or 2650).
    orchestrated
        False (a fluid-only run on OpenFOAM's own clock): the case keeps its own stepping
        (``adjustTimeStep`` with ``maxCo = time.cfl``, or the fixed ``time.dt``) and its time
        folders every ``output.interval``; the orchestrator asks for a state once per output
        interval (``until`` in the SOLID meta) and ends the solver with STOP.
    """
    path = foam_case.path
    control_path = path / "system" / "controlDict"
    control = read_foam_file(control_path)
    body = control.body
    assert isinstance(body, dict)
    body["libs"] = [Quoted(str(Path(plugin).resolve()))]
    body["functions"] = {"coupler": function_object}
    if orchestrated:
        body["adjustTimeStep"] = "no"
        body["writeControl"] = "timeStep"
        body["writeInterval"] = 1_000_000_000
    body["endTime"] = ORCHESTRATED_END_TIME
    body["timePrecision"] = 12
    body["writeFormat"] = "binary"
    write_foam_file(control_path, control)
    control_path.chmod(0o600)  # it holds the exchange token
    if reset is None:
        return
    if reset not in ("blend", "limit", "field"):
        raise CaseError(f"coupling.reset: {reset!r} unknown for OpenFOAM; valid: blend, limit, field")
    water = case.fluids.water
    if rho_solid is None:
        rho_solid = float(case.grains.density) if case.grains is not None else 2650.0
    options_path = path / "constant" / "fvOptions"
    options: dict[str, Any] = {}
    if options_path.is_file():
        existing = read_foam_file(options_path).body
        assert isinstance(existing, dict)
        options.update(existing)
    options["solidReset"] = {"type": "couplerSolidReset", "rhoSolid": float(rho_solid),
                             "rhoFluid": float(water.density), "reset": reset, "forcing": "matrix",
                             "correctPhi": "false", "resetMomentum": "last"}
    write_foam_file(options_path, FoamFile(_header("fvOptions", "constant"), options))
    periodic = {face: case.boundaries.face(face).type == "periodic" for face in FACES}
    n = foam_case.grid.n_cells if foam_case.bed_cells is None else len(foam_case.fluid_cells)

    def boundary() -> dict[str, dict[str, Any]]:
        return {face: {"type": "cyclic" if periodic[face] else "zeroGradient"} for face in FACES}

    for name, cls, dims, value in (
        ("alpha.solid", "volScalarField", DIMENSIONLESS, 0.0),
        ("Us", "volVectorField", _DIM_VELOCITY, np.zeros((n, 3))),
        ("rho.solid", "volScalarField", Dimensions((1, -3, 0, 0, 0, 0, 0)), 0.0),
        ("limit.solid", "volScalarField", DIMENSIONLESS, 0.0),
    ):
        write_field(path / "0" / name, FoamField(name, cls, dims, value, boundary()), binary=True)
