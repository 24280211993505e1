"""LIGGGHTS input from a case: the same grains, walls, contacts and initial bodies as native.

The script is ``liggghts_templates/in.clumps`` filled with pieces built here:

* one ``fix particletemplate/multisphere`` per grain class with exactly the class's
  body-frame spheres (``Grain.spheres_body``: centre of mass at the origin, principal
  axes along x, y, z) and our exact union mass and diagonal inertia (keywords ``mass``,
  ``inertia_tensor``, ``use_density``), so LIGGGHTS's body has our mass, inertia and
  centre of mass instead of its own Monte Carlo estimate. ``mass_properties =
  "monte_carlo"`` leaves them to LIGGGHTS (used to compare the two);
* one ``fix insert/pack`` per body, ``orientation constant q`` (LIGGGHTS rotates the
  template's principal axes by q, scalar first, body to world: our convention), in a
  region two ulps wide at the body's centre of mass (``volume_limit`` lowered so the
  region is accepted), so a body starts where :func:`coupler.placement.initial_bodies`
  puts it; the driver then overwrites the centre, velocity and angular momentum
  exactly after the insertion step (LIGGGHTS inserts in the middle of a step, after
  the first half kick);
* a one-sphere grain (``shape = "sphere"``) gets a second sphere of 1e-3 of its radius
  at its centre (templates need two spheres); it never touches anything;
* walls: a ``fix wall/gran ... primitive`` plane on every wall face and on a flat bed;
  a fixed rough bed is one immovable multisphere body (``fflag``/``tflag off``) made
  of the bed spheres, with a mass 1e12 times the heaviest grain so that
  ``m_eff = m_i m_bed / (m_i + m_bed)`` is the grain's mass to 1e-12 (as for a wall);
* contacts: ``hooke`` maps to ``model hooke/stiffness`` with the case's ``k_n``,
  ``k_t`` and absolute dashpots ``c = 2 zeta sqrt(k m_eff)`` per pair of atom types
  (one type per class, one for walls and bed: every body of a class has the same mass,
  so ``m_eff`` is fixed per type pair and the restitution is exact for every pair,
  as in the native Voigt law); ``hertz`` maps to ``model hertz`` with Young's modulus,
  Poisson's ratio, restitution and friction (LIGGGHTS's Hertz-Mindlin, which the
  native kernel reproduces).
"""

from __future__ import annotations

import math
import os
import string
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from coupler.case import FACES, Case
from coupler.contact_law import ContactLaw, dem_step, impact_speed
from coupler.errors import CaseError, CouplerError
from coupler.grains import Grain
from coupler.placement import InitialBodies, fixed_bed_spheres, initial_bodies

__all__ = [
    "COUPLING_FIXES",
    "TEMPLATE_DIR",
    "LiggghtsInput",
    "PRIME_SEEDS",
    "contact_time",
    "dem_time_step",
    "effective_masses",
    "write_input",
]

FloatArray = npt.NDArray[np.float64]

#: Folder of the LIGGGHTS input templates (the repository's ``liggghts_templates/``);
#: the environment variable ``COUPLER_LIGGGHTS_TEMPLATES`` names another folder.
TEMPLATE_DIR = Path(__file__).resolve().parents[2] / "liggghts_templates"

#: LIGGGHTS wants seeds that are primes above 10000.
PRIME_SEEDS = (15485863, 32452843, 49979687, 67867967, 86028121, 104395301, 122949823, 141650939)

#: Radius (fraction of the sphere's) of the inner sphere that makes a one-sphere grain a
#: two-sphere template (LIGGGHTS's multisphere templates need at least two spheres).
INNER_SPHERE_FRACTION = 1.0e-3

#: Computes of the contact list: columns 1-6 positions, 7-9 atom ids (i, j, periodic flag),
#: 10-12 force on i, 13-15 contact point; sum / mean of the id column = number of rows.
CONTACT_COMPUTES = (
    "compute         contacts all pair/gran/local pos id force contactPoint\n"
    "compute         contacts_sum all reduce sum c_contacts[7]\n"
    "compute         contacts_mean all reduce ave c_contacts[7]"
)

#: The coupling fixes: the per-body data interface (``data_liggghts_to_of`` / ``data_of_to_liggghts``,
#: no work per step with ``couple_every 0``) and the fluid load on every sphere (``dragforce``,
#: ``hdtorque``, added to each atom's force every step: about 12 % of a free-fall step of the
#: benchmark pour). The interface's calls abort LIGGGHTS 3.8 without the second fix (measured), so
#: the two come together.
COUPLING_FIXES = (
    "fix             cfd all couple/cfd couple_every 0 mpi",
    "fix             cfdforce all couple/cfd/force",
)

#: Mass of a fixed bed body in multiples of the heaviest grain.
BED_MASS_FACTOR = 1.0e12


@dataclass(frozen=True)
class LiggghtsInput:
    """A written LIGGGHTS input and what the driver needs to run it.

    Attributes
    ----------
    script : Path
        The input script (run it with ``lammps_file``).
    text : str
        Its text.
    dt : float
        DEM time step (s).
    bodies : InitialBodies
        The initial grains (order = insertion order = LIGGGHTS body tags 1..N).
    n_fixed_bodies : int
        1 if a fixed rough bed body is inserted (after the grains, last tag), else 0.
    wall_planes : tuple of (int, float)
        The primitive wall planes in the order of their fixes ``wall0``, ``wall1``, ...:
        axis (0, 1, 2 for x, y, z) and position (m). With ``contacts`` each fix stores its
        per-sphere force (``store_force yes``, fix property/atom ``force_wall<k>``).
    """

    script: Path
    text: str
    dt: float
    bodies: InitialBodies
    n_fixed_bodies: int
    wall_planes: tuple[tuple[int, float], ...] = ()


def _g(x: float) -> str:
    return f"{float(x):.17g}"


def effective_masses(masses: npt.ArrayLike) -> FloatArray:
    """Effective masses (kg) of every pair of atom types: classes then one wall type.

    Parameters
    ----------
    masses : (C,) array
        Body mass of each class (kg).

    Returns
    -------
    (C + 1, C + 1) array
        m_i m_j / (m_i + m_j) for two classes, m_i against the wall type (infinite
        mass); the wall-wall entry (never used) is the largest class mass.
    """
    m = np.asarray(masses, dtype=np.float64)
    c = len(m)
    out = np.empty((c + 1, c + 1))
    out[:c, :c] = m[:, None] * m[None, :] / (m[:, None] + m[None, :])
    out[:c, c] = m
    out[c, :c] = m
    out[c, c] = m.max()
    return out


def contact_time(case: Case, templates: list[Grain], velocity: npt.ArrayLike | None = None) -> float:
    """Shortest contact duration t_c (s) among the scene's pairs, by the rule of both engines.

    Notes
    -----
    :meth:`coupler.contact_law.ContactLaw.shortest_contact_duration` at the lightest
    template mass and smallest sphere, with :func:`coupler.contact_law.impact_speed` of the
    initial body velocities ``velocity`` (m/s, (N, 3); default: those of the case), so that
    the native DEM and this writer pick the same step and refuse the same ``time.dem_dt``.
    """
    if velocity is None:
        velocity = initial_bodies(case).velocity if case.grains is not None else np.zeros((0, 3))
    law = ContactLaw.from_case(case.contact)
    speed = impact_speed(velocity, case.domain.gravity, case.domain.size)
    return law.shortest_contact_duration([g.mass for g in templates],
                                         np.concatenate([np.asarray(g.radii, dtype=np.float64) for g in templates]),
                                         speed)


def dem_time_step(case: Case, templates: list[Grain], velocity: npt.ArrayLike | None = None) -> float:
    """DEM step (s): ``time.dem_dt`` (refused above t_c/20 with both numbers) or ``time.dem_dt_fraction``
    of :func:`contact_time`, by :func:`coupler.contact_law.dem_step` (the native DEM's rule)."""
    return dem_step(contact_time(case, templates, velocity), case.time.dem_dt, case.time.dem_dt_fraction,
                    case.source_path)


def _materials(case: Case, templates: list[Grain]) -> tuple[str, str, str, str]:
    """Property fixes, normal model, pair options and a comment line."""
    contact = case.contact
    n_types = len(templates) + 1
    masses = np.array([g.mass for g in templates])
    m_eff = effective_masses(masses)
    friction = np.full((n_types, n_types), contact.friction)
    friction[-1, :] = contact.mu_wall
    friction[:, -1] = contact.mu_wall

    def matrix(name: str, values: FloatArray) -> str:
        flat = " ".join(_g(v) for v in values.ravel())
        return f"fix             m_{name} all property/global {name} peratomtypepair {n_types} {flat}"

    lines = [matrix("coefficientFriction", friction)]
    rolling = ""
    if contact.rolling_friction > 0.0:
        # Constant directional torque mu_r F_n R*, the native DEM's rolling resistance.
        lines.append(matrix("coefficientRollingFriction", np.full((n_types, n_types), contact.rolling_friction)))
        rolling = " rolling_friction cdt"
    if contact.model == "hooke":
        zeta = ContactLaw.from_case(contact).zeta
        kn, kt = contact.normal_stiffness, contact.kt
        lines.append(matrix("kn", np.full((n_types, n_types), kn)))
        lines.append(matrix("kt", np.full((n_types, n_types), kt)))
        lines.append(matrix("gamman_abs", 2.0 * zeta * np.sqrt(kn * m_eff)))
        lines.append(matrix("gammat_abs", 2.0 * zeta * np.sqrt(kt * m_eff)))
        comment = (
            f"Voigt (hooke/stiffness): kn = {kn:g} N/m, kt = {kt:g} N/m, zeta = {zeta:.6g} "
            f"(e = {contact.restitution:g}), c = 2 zeta sqrt(k m_eff) per type pair"
        )
        return "\n".join(lines), "hooke/stiffness", f"{rolling} absolute_damping on tangential_damping on", comment
    youngs = " ".join([_g(contact.youngs_modulus)] * n_types)
    poisson = " ".join([_g(contact.poisson_ratio)] * n_types)
    lines.append(f"fix             m_youngsModulus all property/global youngsModulus peratomtype {youngs}")
    lines.append(f"fix             m_poissonsRatio all property/global poissonsRatio peratomtype {poisson}")
    lines.append(matrix("coefficientRestitution", np.full((n_types, n_types), contact.restitution)))
    comment = (
        f"Hertz-Mindlin: E = {contact.youngs_modulus:g} Pa, nu = {contact.poisson_ratio:g}, "
        f"e = {contact.restitution:g}"
    )
    return "\n".join(lines), "hertz", rolling, comment


def wall_planes(case: Case) -> list[tuple[str, float]]:
    """The primitive wall planes of a case: every wall face, then a flat bed, as (``xplane``..., position)."""
    lo, hi = case.domain.lower, case.domain.upper
    planes: list[tuple[str, float]] = []
    for face in FACES:
        boundary = case.boundaries.face(face)
        if not boundary.is_wall:
            continue
        axis = "xyz".index(face[0])
        planes.append((f"{face[0]}plane", lo[axis] if face.endswith("min") else hi[axis]))
    if case.bed is not None and case.bed.type == "flat":
        z_bed = lo[2] if case.bed.elevation is None else case.bed.elevation
        if all(not (p == "zplane" and abs(v - z_bed) < 1e-12) for p, v in planes):
            planes.append(("zplane", z_bed))
    return planes


def _walls(case: Case, wall_type: int, normal_model: str, pair_options: str, store_force: bool = False) -> str:
    planes = wall_planes(case)
    # Sub-model keywords (rolling friction) go before `primitive`, settings after it.
    rolling = " rolling_friction cdt" if case.contact.rolling_friction > 0.0 else ""
    settings = pair_options.replace(rolling, "", 1) if rolling else pair_options
    lines = []
    for k, (plane, value) in enumerate(planes):
        lines.append(
            f"fix             wall{k} all wall/gran model {normal_model} tangential history{rolling} "
            f"primitive type {wall_type} {plane} {_g(value)}{' store_force yes' if store_force else ''}{settings}"
        )
    return "\n".join(lines)


def _boundary(case: Case) -> str:
    out = []
    for axis in "xyz":
        lo = case.boundaries.face(f"{axis}_min")
        hi = case.boundaries.face(f"{axis}_max")
        if lo.type == "periodic":
            out.append("p")
        else:
            out.append(("f" if lo.is_wall else "m") + ("f" if hi.is_wall else "m"))
    return " ".join(out)


def _write_spheres(path: Path, centres: FloatArray, radii: FloatArray) -> None:
    with path.open("w") as handle:
        for c, r in zip(centres, radii, strict=True):
            handle.write(f"{_g(c[0])} {_g(c[1])} {_g(c[2])} {_g(r)}\n")


def _template_line(
    name: str,
    seed: int,
    atom_type: int,
    ms_type: int,
    density: float,
    spheres_file: Path,
    n_spheres: int,
    mass: float | None,
    inertia: FloatArray | None,
    fixed: bool = False,
) -> str:
    line = (
        f"fix             {name} all particletemplate/multisphere {seed} atom_type {atom_type} "
        f"density constant {_g(density)} nspheres {n_spheres} ntry 1000000 spheres file {spheres_file.name} "
        f"scale 1.0 type {ms_type}"
    )
    if mass is not None and inertia is not None:
        i = inertia
        line += (
            f" mass {_g(mass)} inertia_tensor {_g(i[0, 0])} {_g(i[0, 1])} {_g(i[0, 2])} {_g(i[1, 1])} "
            f"{_g(i[1, 2])} {_g(i[2, 2])} use_density"
        )
    if fixed:
        line += " fflag off off off tflag off off off"
    return line


def _insertion(
    k: int, distribution: str, position: FloatArray, quaternion: FloatArray, velocity: FloatArray, omega: FloatArray
) -> str:
    p = np.asarray(position, dtype=np.float64)
    hi = np.nextafter(np.nextafter(p, np.inf), np.inf)
    q = np.asarray(quaternion, dtype=np.float64)
    q = q / np.linalg.norm(q)
    seed = PRIME_SEEDS[2 + k % (len(PRIME_SEEDS) - 2)]
    return (
        f"region          at{k} block {_g(p[0])} {_g(hi[0])} {_g(p[1])} {_g(hi[1])} {_g(p[2])} {_g(hi[2])} "
        f"units box volume_limit 1e-300\n"
        f"fix             ins{k} all insert/pack seed {seed} distributiontemplate {distribution} "
        f"insert_every once overlapcheck no orientation constant {_g(q[0])} {_g(q[1])} {_g(q[2])} {_g(q[3])} "
        f"vel constant {_g(velocity[0])} {_g(velocity[1])} {_g(velocity[2])} "
        f"omega constant {_g(omega[0])} {_g(omega[1])} {_g(omega[2])} "
        f"all_in no region at{k} particles_in_region 1 ntry_mc 1001"
    )


def _coupling_fixes(case: Case, data_interface: bool) -> tuple[str, ...]:
    """The coupling fixes of the input: with a fluid or the data interface, else none."""
    return COUPLING_FIXES if case.fluid is not None or data_interface else ()


def write_input(
    case: Case,
    work_dir: str | Path,
    bodies: InitialBodies | None = None,
    mass_properties: str = "exact",
    thermo_every: int = 1000,
    dt: float | None = None,
    contacts: bool = False,
    data_interface: bool = True,
) -> LiggghtsInput:
    """Write the LIGGGHTS input of a DEM scene into ``work_dir``.

    Parameters
    ----------
    case : Case
        The scene; its ``grains`` are required.
    work_dir : str or Path
        Folder for the script (``in.clumps``) and the sphere files (created).
    bodies : InitialBodies, optional
        Initial grains; default :func:`coupler.placement.initial_bodies` of the case.
    mass_properties : {"exact", "monte_carlo"}
        ``exact``: our union mass and inertia; ``monte_carlo``: LIGGGHTS computes them.
    thermo_every : int
        Thermo output interval (steps) in the log.
    dt : float, optional
        DEM step (s); default :func:`dem_time_step`. A given step may only be shorter.
    contacts : bool
        Define the computes that list sphere-sphere contacts (``compute pair/gran/local``
        with positions, ids, force and contact point, and two reductions whose ratio
        is the number of contacts), and let every wall fix store its force on each
        sphere (``store_force yes``) for the sphere-wall contacts.
    data_interface : bool
        Only for a DEM-only case (no ``fluid``, which always has them): define the coupling
        fixes (:data:`COUPLING_FIXES`) so that the driver can read and write every body through
        the coupling interface: needed on several MPI ranks and for the scalar and per-atom
        reads of a ``coupler run`` (masses, spheres, wall forces). Off, the input has no
        coupling fix: one rank places and reads the bodies' motion through the views of
        :meth:`coupler.liggghts.library.LiggghtsLibrary.body_view` (the DEM benchmark).

    Returns
    -------
    LiggghtsInput

    Raises
    ------
    CaseError
        A case without grains, or a time step that does not resolve the contact.
    """
    if mass_properties not in ("exact", "monte_carlo"):
        raise CouplerError(f"mass_properties must be 'exact' or 'monte_carlo' (got '{mass_properties}')")
    if case.grains is None:
        raise CaseError(f"{case.source_path}: grains: the LIGGGHTS path needs [grains]")
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    if bodies is None:
        bodies = initial_bodies(case)
    templates = bodies.templates
    n_classes = len(templates)
    wall_type = n_classes + 1
    limit = dem_time_step(case, templates, bodies.velocity)
    if dt is None:
        dt = limit
    elif dt > limit * (1.0 + 1e-12):
        raise CouplerError(f"LIGGGHTS time step {dt:g} s exceeds the case's DEM step {limit:g} s")
    materials, normal_model, pair_options, comment = _materials(case, templates)

    template_lines = []
    distributions = []
    for k, grain in enumerate(templates):
        body = grain.spheres_body
        centres, radii = body.centres, body.radii
        if len(radii) == 1:
            # particletemplate/multisphere needs two spheres: add one deep inside the first,
            # which never touches anything (it would need an overlap of 0.999 r)
            centres = np.vstack([centres, centres])
            radii = np.array([radii[0], INNER_SPHERE_FRACTION * radii[0]])
        sphere_file = work / f"class{k + 1}.spheres"
        _write_spheres(sphere_file, centres, radii)
        exact = mass_properties == "exact"
        template_lines.append(
            _template_line(
                f"tmpl{k + 1}",
                PRIME_SEEDS[0],
                k + 1,
                k + 1,
                grain.density,
                sphere_file,
                len(radii),
                grain.mass if exact else None,
                np.diag(grain.principal_moments) if exact else None,
            )
        )
        template_lines.append(
            f"fix             dist{k + 1} all particledistribution/discrete {PRIME_SEEDS[1]} 1 tmpl{k + 1} 1.0"
        )
        distributions.append(f"dist{k + 1}")

    insertion_lines = [
        _insertion(i, distributions[int(c)], bodies.position[i], bodies.quaternion[i], bodies.velocity[i],
                   bodies.omega[i])
        for i, c in enumerate(bodies.class_index)
    ]

    n_fixed = 0
    bed_centres, bed_radii = fixed_bed_spheres(case)
    if len(bed_radii):
        n_fixed = 1
        centre = bed_centres.mean(axis=0)
        bed_file = work / "bed.spheres"
        _write_spheres(bed_file, bed_centres - centre, bed_radii)
        heaviest = max(g.mass for g in templates)
        bed_mass = BED_MASS_FACTOR * heaviest
        extent = float(np.ptp(bed_centres, axis=0).max() + 2 * bed_radii.max())
        bed_inertia = np.eye(3) * bed_mass * extent**2
        density = bed_mass / float(np.sum(4.0 / 3.0 * math.pi * bed_radii**3))
        template_lines.append(
            _template_line(
                f"tmpl{n_classes + 1}", PRIME_SEEDS[0], wall_type, n_classes + 1, density, bed_file,
                len(bed_radii), bed_mass, bed_inertia, fixed=True,
            )
        )
        template_lines.append(
            f"fix             dist{n_classes + 1} all particledistribution/discrete {PRIME_SEEDS[1]} 1 "
            f"tmpl{n_classes + 1} 1.0"
        )
        insertion_lines.append(
            _insertion(len(bodies.class_index), f"dist{n_classes + 1}", centre, np.array([1.0, 0, 0, 0]),
                       np.zeros(3), np.zeros(3))
        )

    g = np.asarray(case.domain.gravity, dtype=np.float64)
    g_norm = float(np.linalg.norm(g))
    gravity = ""
    if g_norm > 0.0:
        u = g / g_norm
        gravity = f"fix             gravity all gravity {_g(g_norm)} vector {_g(u[0])} {_g(u[1])} {_g(u[2])}"
    lo, hi = case.domain.lower, case.domain.upper
    box = " ".join(f"{_g(lo[a])} {_g(hi[a])}" for a in range(3))
    smallest = min(float(t.radii.min()) for t in templates)
    # No case string reaches the input (names, descriptions, paths: LIGGGHTS would execute a
    # `shell` line or expand `$` in them); the sphere files are named relative to work_dir,
    # where the worker runs. Everything below is a number or a keyword written here.
    values = {
        "boundary": _boundary(case),
        # one rank: one process box; N ranks (coupling.dem_ranks): LIGGGHTS's own grid of the box
        "processors": "1 1 1" if case.coupling.dem_ranks == 1 else "* * *",
        "box": box,
        "n_types": str(wall_type),
        "skin": _g(0.5 * smallest),
        "contact_comment": comment,
        "materials": materials,
        "normal_model": normal_model,
        "pair_options": pair_options,
        "dt": _g(dt),
        "gravity": gravity,
        "walls": _walls(case, wall_type, normal_model, pair_options, store_force=contacts),
        "templates": "\n".join(template_lines),
        "insertions": "\n".join(insertion_lines),
        "thermo": str(int(thermo_every)),
        "contacts": CONTACT_COMPUTES if contacts else "",
        "coupling": "\n".join(_coupling_fixes(case, data_interface)),
    }
    template_path = Path(os.environ.get("COUPLER_LIGGGHTS_TEMPLATES", TEMPLATE_DIR)) / "in.clumps"
    try:
        template = string.Template(template_path.read_text())
    except OSError as exc:
        raise CouplerError(f"{template_path}: cannot read the LIGGGHTS input template ({exc.strerror})") from None
    try:
        text = template.substitute(values)
    except (KeyError, ValueError) as exc:
        raise CouplerError(f"{template_path}: placeholder {exc} is not one the writer fills "
                           f"(valid: {', '.join(sorted(values))})") from None
    script = work / "in.clumps"
    script.write_text(text)
    planes = tuple(("xyz".index(plane[0]), float(value)) for plane, value in wall_planes(case))
    return LiggghtsInput(script=script, text=text, dt=dt, bodies=bodies, n_fixed_bodies=n_fixed, wall_planes=planes)
