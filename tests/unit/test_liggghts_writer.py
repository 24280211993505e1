"""LIGGGHTS input writer and the driver's pure helpers (no LIGGGHTS needed)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from coupler.case import loads_case
from coupler.errors import CaseError, CouplerError
from coupler.liggghts.library import omega_from_angular_momentum, quaternion_from_axes
from coupler.liggghts.session import angular_momentum
from coupler.liggghts.writer import (
    BED_MASS_FACTOR,
    CONTACT_COMPUTES,
    INNER_SPHERE_FRACTION,
    contact_time,
    effective_masses,
    write_input,
)
from coupler.placement import fixed_bed_spheres, initial_bodies, rotation_matrix

CASE = """
name = "writer"
[domain]
upper = [0.6, 0.4, 0.5]
cell_size = 0.05
[grains]
placement = "explicit"
[[grains.classes]]
name = "D50"
diameter = 0.05
[[grains.classes]]
name = "S40"
diameter = 0.04
shape = "sphere"
density = 2000.0
[[grains.bodies]]
class = "D50"
position = [0.15, 0.2, 0.2]
quaternion = [0.5, 0.5, -0.5, 0.5]
velocity = [0.3, 0.0, -0.1]
omega = [0.0, 2.0, 0.0]
[[grains.bodies]]
class = "S40"
position = [0.4, 0.2, 0.2]
[boundaries]
x_min = { type = "periodic" }
x_max = { type = "periodic" }
z_max = { type = "atmosphere" }
[bed]
type = "flat"
elevation = 0.02
[contact]
model = "hooke"
normal_stiffness = 2.0e5
restitution = 0.4
friction = 0.6
wall_friction = 0.3
[time]
end = 0.01
"""


def _numbers(line: str, key: str, count: int) -> list[float]:
    words = line.split()
    k = words.index(key)
    return [float(w) for w in words[k + 1 : k + 1 + count]]


def test_effective_masses_for_class_pairs_and_walls():
    m = effective_masses([1.0, 3.0])
    expected = np.array([[0.5, 0.75, 1.0], [0.75, 1.5, 3.0], [1.0, 3.0, 3.0]])
    assert np.abs(m - expected).max() < 1e-15


def test_hooke_contact_time_formula():
    case = loads_case(CASE)
    templates = initial_bodies(case).templates
    m_eff = min(g.mass for g in templates) / 2.0
    zeta = case.contact.damping_ratio
    expected = math.pi / math.sqrt(2.0e5 / m_eff - (2.0 * zeta * math.sqrt(2.0e5 * m_eff) / (2.0 * m_eff)) ** 2)
    assert abs(contact_time(case, templates) / expected - 1.0) < 1e-12


def test_script_has_templates_insertions_walls_and_hooke_damping(tmp_path):
    case = loads_case(CASE)
    inp = write_input(case, tmp_path)
    text = inp.text
    bodies = inp.bodies
    lines = text.splitlines()
    templates = [line for line in lines if "particletemplate/multisphere" in line]
    assert len(templates) == 2
    for k, (line, grain) in enumerate(zip(templates, bodies.templates, strict=True)):
        assert f"atom_type {k + 1} " in line and line.rstrip().endswith("use_density")
        assert abs(_numbers(line, "mass", 1)[0] / grain.mass - 1.0) < 1e-15
        i = _numbers(line, "inertia_tensor", 6)
        assert np.abs(np.array([i[0], i[3], i[5]]) / grain.principal_moments - 1.0).max() < 1e-15
        assert max(abs(i[1]), abs(i[2]), abs(i[4])) == 0.0
        rows = np.loadtxt(tmp_path / f"class{k + 1}.spheres", ndmin=2)
        body = grain.spheres_body
        if len(body.radii) == 1:
            # the inner sphere of a one-sphere grain
            assert rows.shape == (2, 4)
            assert abs(rows[1, 3] - INNER_SPHERE_FRACTION * body.radii[0]) < 1e-18
            rows = rows[:1]
        assert np.abs(rows[:, :3] - body.centres).max() < 1e-17
        assert np.abs(rows[:, 3] - body.radii).max() < 1e-17

    regions = [line for line in lines if line.startswith("region") and " at" in line]
    inserts = [line for line in lines if "insert/pack" in line]
    assert len(regions) == len(inserts) == bodies.count == 2
    for i, (region, insert) in enumerate(zip(regions, inserts, strict=True)):
        lo_hi = _numbers(region, "block", 6)
        lo, hi = np.array(lo_hi[0::2]), np.array(lo_hi[1::2])
        assert np.array_equal(lo, bodies.position[i])
        assert np.all(hi - lo <= 2 * np.spacing(np.abs(lo)) * 1.0000001)
        q = np.array(insert.split("orientation constant ")[1]
                     .split()[:4], dtype=float)
        assert np.abs(q - bodies.quaternion[i] / np.linalg.norm(bodies.quaternion[i])).max() < 1e-16
        velocity = np.array(insert.split("vel constant ")[1].split()[:3], dtype=float)
        assert np.array_equal(velocity, bodies.velocity[i])
        assert f"distributiontemplate dist{bodies.class_index[i] + 1} " in insert

    # periodic x, open top (shrink-wrapped), walls at y, z_min and the flat bed plane
    assert re.search(r"^boundary\s+p ff fm$", text, re.M)
    walls = [line for line in lines if "wall/gran" in line]
    planes = sorted(" ".join(line.split("primitive type 3 ")[1].split()[:2]) for line in walls)
    assert planes == ["yplane 0", "yplane 0.40000000000000002", "zplane 0", "zplane 0.02"]
    assert all("primitive type 3 " in line for line in walls)

    masses = np.array([g.mass for g in bodies.templates])
    m_eff = effective_masses(masses)
    zeta = case.contact.damping_ratio
    gamman = next(line for line in lines if "gamman_abs" in line)
    values = np.array(gamman.split()[7:], dtype=float).reshape(3, 3)
    assert np.abs(values / (2 * zeta * np.sqrt(2.0e5 * m_eff)) - 1).max() < 1e-15
    friction = next(line for line in lines if "coefficientFriction" in line)
    mu = np.array(friction.split()[7:], dtype=float).reshape(3, 3)
    assert mu[0, 1] == 0.6 and mu[0, 2] == 0.3 and mu[2, 1] == 0.3
    assert "model hooke/stiffness tangential history absolute_damping on tangential_damping on" in text
    assert f"timestep        {inp.dt!r}" in text or f"timestep        {inp.dt:.17g}" in text


def test_hertz_maps_material_properties(tmp_path):
    overrides = ["contact.model=hertz", "contact.youngs_modulus=3e7", "contact.poisson_ratio=0.3"]
    case = loads_case(CASE, overrides=overrides)
    text = write_input(case, tmp_path).text
    assert "pair_style      gran model hertz tangential history" in text
    assert "youngsModulus peratomtype 30000000 30000000 30000000" in text
    assert "poissonsRatio peratomtype 0.29999999999999999 0.29999999999999999 0.29999999999999999" in text
    restitution = next(line for line in text.splitlines() if "coefficientRestitution" in line)
    assert set(restitution.split()[7:]) == {"0.40000000000000002"}


def test_refusals(tmp_path):
    no_grains = loads_case(
        'name = "f"\n[domain]\nupper = [1.0, 1.0, 1.0]\ncell_size = 0.1\n'
        '[fluid]\nwater_depth = 0.5\n[time]\nend = 1.0\n'
    )
    with pytest.raises(CaseError, match="grains: the LIGGGHTS path needs"):
        write_input(no_grains, tmp_path)
    coarse = loads_case(CASE, overrides=["time.dem_dt=0.01"])
    with pytest.raises(CaseError, match=r"time.dem_dt: 0.01 s exceeds the stable DEM step t_c/20"):
        write_input(coarse, tmp_path)
    with pytest.raises(CouplerError, match="mass_properties"):
        write_input(loads_case(CASE), tmp_path, mass_properties="guess")


def test_quaternion_from_axes_inverts_rotation_matrix():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    rot = np.array([rotation_matrix(v) for v in q])
    back = quaternion_from_axes(rot[:, :, 0], rot[:, :, 1], rot[:, :, 2])
    assert np.abs(back - q).max() < 1e-12


def test_omega_from_angular_momentum_inverts_angular_momentum():
    rng = np.random.default_rng(4)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    moments = rng.uniform(1e-6, 1e-4, size=(50, 3))
    omega = rng.normal(size=(50, 3))
    lmom = angular_momentum(q, moments, omega)
    rot = np.array([rotation_matrix(v) for v in q])
    # reference: L = R diag(I) R^T omega, one body at a time
    for k in range(3):
        reference = rot[k] @ np.diag(moments[k]) @ rot[k].T @ omega[k]
        assert np.abs(lmom[k] - reference).max() < 1e-18
    back = omega_from_angular_momentum(lmom, rot[:, :, 0], rot[:, :, 1], rot[:, :, 2], moments)
    assert np.abs(back - omega).max() < 1e-12


def test_rough_bed_is_one_immovable_body_and_contacts_are_optional(tmp_path):
    case = loads_case(CASE, overrides=['bed={type = "grains", grain_diameter = 0.03, layers = 1}'])
    inp = write_input(case, tmp_path, contacts=True)
    centres, radii = fixed_bed_spheres(case)
    assert inp.n_fixed_bodies == 1 and len(radii) > 10
    lines = inp.text.splitlines()
    bed = next(line for line in lines if line.startswith("fix             tmpl3 "))
    assert bed.endswith("fflag off off off tflag off off off")
    assert f"nspheres {len(radii)} " in bed and "atom_type 3 " in bed
    heaviest = max(g.mass for g in inp.bodies.templates)
    assert abs(_numbers(bed, "mass", 1)[0] / (BED_MASS_FACTOR * heaviest) - 1.0) < 1e-15
    rows = np.loadtxt(tmp_path / "bed.spheres")
    assert np.abs(rows[:, :3] + centres.mean(axis=0) - centres).max() < 1e-15
    inserts = [line for line in lines if "insert/pack" in line]
    assert len(inserts) == inp.bodies.count + 1 and "distributiontemplate dist3 " in inserts[-1]
    # no flat-bed plane with a rough bed; the contact computes come with contacts=True only
    assert not any("zplane 0.02" in line for line in lines)
    assert CONTACT_COMPUTES in inp.text
    assert "pair/gran/local" not in write_input(case, tmp_path / "plain").text


def test_a_template_placeholder_the_writer_does_not_fill_is_one_line(tmp_path, monkeypatch):
    """The case name is no longer filled in (no case string reaches the input)."""
    folder = tmp_path / "templates"
    folder.mkdir()
    (folder / "in.clumps").write_text("# case ${case_name}\natom_style granular\n")
    monkeypatch.setenv("COUPLER_LIGGGHTS_TEMPLATES", str(folder))
    with pytest.raises(CouplerError) as info:
        write_input(loads_case(CASE), tmp_path / "w")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{folder / 'in.clumps'}: placeholder 'case_name' is not one the writer fills")


def test_sphere_files_are_named_relative_to_the_work_folder(tmp_path):
    work = tmp_path / "a folder with spaces; shell touch x"
    text = write_input(loads_case(CASE), work).text
    assert str(tmp_path) not in text and "shell" not in text
    assert re.search(r"spheres file class1\.spheres ", text)
    assert (work / "class1.spheres").is_file()


def test_coupling_fixes_only_with_a_fluid(tmp_path):
    """A DEM-only input without the data interface has no couple/cfd line (the fluid load on every
    sphere costs each step); a coupled input has both fixes, whatever ``data_interface``."""
    dem_only = loads_case(CASE)
    coupled = loads_case(CASE + "\n[fluid]\n")
    assert coupled.fluid is not None and dem_only.fluid is None

    def couple_lines(text: str) -> list[str]:
        return [line.split()[3] for line in text.splitlines() if line.startswith("fix") and "couple/cfd" in line]

    assert couple_lines(write_input(dem_only, tmp_path / "lean", data_interface=False).text) == []
    assert couple_lines(write_input(dem_only, tmp_path / "dem").text) == ["couple/cfd", "couple/cfd/force"]
    assert couple_lines(write_input(coupled, tmp_path / "coupled").text) == ["couple/cfd", "couple/cfd/force"]
    assert couple_lines(write_input(coupled, tmp_path / "coupled2", data_interface=False).text) == [
        "couple/cfd", "couple/cfd/force"]
