"""A minimal OpenFOAM box case for the plugin and exchange tests and the exchange benchmark.

A closed box of uniform hexahedra, still water (interFoam with alpha.water = 1 below
``water_level``, air above) or a single fluid (pimpleFoam), with the coupler plugin loaded by
absolute path and the reset fvOption in ``constant/fvOptions``. Written as plain text so the
tests depend on nothing but OpenFOAM and the plugin.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import numpy.typing as npt

from coupler.foam.dictionary import Dimensions
from coupler.foam.fields import FoamField, write_field

__all__ = ["BoxCase", "foam_env", "require_openfoam", "run_foam", "write_box_case"]

HEADER = """FoamFile
{{
    version 2.0;
    format  ascii;
    class   {cls};
    object  {obj};
}}
"""


def require_openfoam() -> None:
    """Skip without OpenFOAM or the plugin, unless CI=true (then fail); builds a stale plugin."""
    from coupler.errors import CouplerError
    from coupler.foam.setup import ensure_plugin
    from tests.conftest import require

    missing = [exe for exe in ("interFoam", "pimpleFoam", "blockMesh") if shutil.which(exe) is None]
    require(not missing, f"OpenFOAM programs {missing} (Debian package openfoam)")
    reason = ""
    try:
        ensure_plugin()
    except CouplerError as exc:
        reason = str(exc)
    require(not reason, f"the coupler OpenFOAM plugin (run `coupler setup`: {reason})")


def foam_env() -> dict[str, str]:
    """Environment for Debian's OpenFOAM solvers (libraries are in /usr/lib)."""
    env = dict(os.environ)
    env.setdefault("WM_PROJECT_DIR", "/usr/share/openfoam")
    env.setdefault("FOAM_ETC", "/usr/share/openfoam/etc")
    env["OMPI_ALLOW_RUN_AS_ROOT"] = "1"
    env["OMPI_ALLOW_RUN_AS_ROOT_CONFIRM"] = "1"
    return env


class BoxCase:
    """Paths and mesh of a written box case."""

    def __init__(self, root: Path, shape: tuple[int, int, int], length: tuple[float, float, float]) -> None:
        self.root = root
        self.shape = shape
        self.length = length
        nx, ny, nz = shape
        dx = np.array(length) / np.array(shape)
        i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
        # blockMesh numbers cells x fastest, then y, then z.
        order = np.stack([i, j, k], axis=-1).transpose(2, 1, 0, 3).reshape(-1, 3)
        self.centres: npt.NDArray[np.float64] = (order + 0.5) * dx
        self.cell_volume = float(np.prod(dx))

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.shape))


def write_box_case(
    root: Path,
    shape: tuple[int, int, int],
    length: tuple[float, float, float],
    plugin: Path,
    *,
    solver: str = "interFoam",
    steps: int = 1,
    dt: float = 1e-3,
    water_level: float | None = None,
    rho_solid: float = 2650.0,
    rho_fluid: float = 998.2,
    correct_phi: bool = False,
    reset: str = "blend",
    forcing: str = "matrix",
    store_before_reset: bool = False,
    function_object: str = "",
    initial_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
    alpha_solid: npt.NDArray[np.float64] | None = None,
    solid_velocity: npt.NDArray[np.float64] | None = None,
    p_max_iter: int = 50,
    cyclic: str = "",
) -> BoxCase:
    """Write the case folder ``root`` and run blockMesh; returns a :class:`BoxCase`.

    ``cyclic``: the axes (``"x"``, ``"xy"``, ...) whose two sides are a cyclic pair (patches
    ``<axis>_min`` and ``<axis>_max``); the other sides are the ``walls`` patch.
    """
    root.mkdir(parents=True, exist_ok=True)
    for sub in ("system", "constant", "0"):
        (root / sub).mkdir(exist_ok=True)
    nx, ny, nz = shape
    lx, ly, lz = length

    def put(rel: str, cls: str, body: str) -> None:
        (root / rel).write_text(HEADER.format(cls=cls, obj=Path(rel).name) + body)

    sides = {"x": ("(0 4 7 3)", "(1 2 6 5)"), "y": ("(0 1 5 4)", "(3 7 6 2)"), "z": ("(0 3 2 1)", "(4 5 6 7)")}
    unknown = set(cyclic) - set(sides)
    if unknown:
        raise ValueError(f"write_box_case: cyclic axes {sorted(unknown)} unknown, valid: x, y, z")
    patches = [f"{a}_{end} {{ type cyclic; neighbourPatch {a}_{other}; faces ( {sides[a][k]} ); }}"
               for a in cyclic for k, (end, other) in enumerate((("min", "max"), ("max", "min")))]
    wall_faces = " ".join(f for a, pair in sides.items() if a not in cyclic for f in pair)
    put("system/blockMeshDict", "dictionary", f"""
convertToMeters 1;
vertices ( (0 0 0) ({lx} 0 0) ({lx} {ly} 0) (0 {ly} 0) (0 0 {lz}) ({lx} 0 {lz}) ({lx} {ly} {lz}) (0 {ly} {lz}) );
blocks ( hex (0 1 2 3 4 5 6 7) ({nx} {ny} {nz}) simpleGrading (1 1 1) );
boundary ( walls {{ type wall; faces ( {wall_faces} ); }}{"".join(" " + patch for patch in patches)} );
""")
    put("system/controlDict", "dictionary", f"""
application {solver};
libs ("{plugin}");
startFrom startTime; startTime 0; stopAt endTime; endTime {steps * dt!r};
deltaT {dt!r}; writeControl timeStep; writeInterval {steps}; purgeWrite 0;
writeFormat binary; writePrecision 17; writeCompression off; timeFormat general; timePrecision 10;
runTimeModifiable false; adjustTimeStep no; maxCo 1; maxAlphaCo 1; maxDeltaT 1;
functions
{{
{function_object}
}}
""")
    interfoam = solver == "interFoam"
    p_name = "p_rgh" if interfoam else "p"
    put("system/fvSchemes", "dictionary", """
ddtSchemes { default Euler; }
gradSchemes { default Gauss linear; }
divSchemes { default none; div(rhoPhi,U) Gauss linearUpwind grad(U); div(phi,U) Gauss linearUpwind grad(U);
  div(phi,alpha) Gauss vanLeer; div(phirb,alpha) Gauss linear; div(((rho*nuEff)*dev2(T(grad(U))))) Gauss linear;
  div((nuEff*dev2(T(grad(U))))) Gauss linear; }
laplacianSchemes { default Gauss linear corrected; }
interpolationSchemes { default linear; }
snGradSchemes { default corrected; }
""")
    alpha_solver = (' "alpha.water.*" { nAlphaCorr 1; nAlphaSubCycles 1; cAlpha 1; MULESCorr no; nLimiterIter 3; }'
                    if interfoam else "")
    put("system/fvSolution", "dictionary", f"""
solvers
{{
{alpha_solver}
    "(pcorr|{p_name}).*" {{ solver GAMG; smoother DIC; tolerance 1e-7; relTol 0.01; maxIter {p_max_iter}; }}
    "U.*" {{ solver smoothSolver; smoother symGaussSeidel; tolerance 1e-10; relTol 0; }}
}}
PIMPLE {{ momentumPredictor no; nOuterCorrectors 1; nCorrectors 2; nNonOrthogonalCorrectors 0;
  pRefCell 0; pRefValue 0; }}
""")
    put("constant/turbulenceProperties", "dictionary", "simulationType laminar;\n")
    if interfoam:
        put("constant/transportProperties", "dictionary", f"""
phases (water air);
water {{ transportModel Newtonian; nu 1.004e-06; rho {rho_fluid!r}; }}
air {{ transportModel Newtonian; nu 1.516e-05; rho 1.204; }}
sigma 0;
""")
        put("constant/g", "uniformDimensionedVectorField", "dimensions [0 1 -2 0 0 0 0];\nvalue (0 0 -9.81);\n")
    else:
        put("constant/transportProperties", "dictionary", "transportModel Newtonian;\nnu 1.004e-06;\n")
    put("constant/fvOptions", "dictionary", f"""
solidReset
{{
    type couplerSolidReset;
    rhoSolid {rho_solid!r};
    rhoFluid {rho_fluid!r};
    reset {reset};
    forcing {forcing};
    correctPhi {"true" if correct_phi else "false"};
    storeBeforeReset {"true" if store_before_reset else "false"};
}}
""")
    case = BoxCase(root, shape, length)
    pairs = {f"{a}_{end}": {"type": "cyclic"} for a in cyclic for end in ("min", "max")}
    walls = {"walls": {"type": "noSlip"}, **pairs}
    n = case.n_cells
    u0 = np.broadcast_to(np.array(initial_velocity, dtype=np.float64), (n, 3)).copy()
    write_field(root / "0/U", FoamField("U", "volVectorField", Dimensions((0, 1, -1, 0, 0, 0, 0)), u0,
                                        {"walls": {"type": "slip"}, **pairs} if np.any(u0) else walls))
    pdims = Dimensions((1, -1, -2, 0, 0, 0, 0)) if interfoam else Dimensions((0, 2, -2, 0, 0, 0, 0))
    write_field(root / f"0/{p_name}", FoamField(p_name, "volScalarField", pdims, 0.0,
                                                {"walls": {"type": "fixedFluxPressure" if interfoam else
                                                           "zeroGradient", "value": 0.0}, **pairs}))
    if interfoam:
        level = length[2] if water_level is None else water_level
        water = (case.centres[:, 2] < level).astype(np.float64)
        write_field(root / "0/alpha.water", FoamField("alpha.water", "volScalarField",
                                                      Dimensions((0, 0, 0, 0, 0, 0, 0)), water,
                                                      {"walls": {"type": "zeroGradient"}, **pairs}))
    if alpha_solid is not None:
        write_field(root / "0/alpha.solid", FoamField("alpha.solid", "volScalarField",
                                                      Dimensions((0, 0, 0, 0, 0, 0, 0)), alpha_solid,
                                                      {"walls": {"type": "zeroGradient"}}))
    if solid_velocity is not None:
        write_field(root / "0/Us", FoamField("Us", "volVectorField", Dimensions((0, 1, -1, 0, 0, 0, 0)),
                                             solid_velocity, {"walls": {"type": "zeroGradient"}, **pairs}))
    result = subprocess.run(["blockMesh", "-case", str(root)], capture_output=True, text=True, env=foam_env(),
                            check=False)
    if result.returncode != 0:
        raise RuntimeError(f"blockMesh failed: {result.stdout[-2000:]}{result.stderr[-2000:]}")
    return case


def run_foam(case: BoxCase, solver: str = "interFoam", timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """Run the solver in the case folder; its log goes to ``log.<solver>``."""
    log = case.root / f"log.{solver}"
    with log.open("w") as handle:
        result = subprocess.run([solver, "-case", str(case.root)], stdout=handle, stderr=subprocess.STDOUT,
                                env=foam_env(), timeout=timeout, check=False, text=True)
    return result
