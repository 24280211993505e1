"""Real LIGGGHTS 3.8 through the worker: initial state, loads, free fall, Monte Carlo templates, errors.

Every test here runs the real ``libliggghts.so.3`` (Debian ``liggghts``); under CI=true
a missing LIGGGHTS fails them.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CASES, REPO, require_liggghts

from coupler.case import load_case, loads_case
from coupler.errors import CouplerError, ExternalCodeError
from coupler.liggghts.participant import LiggghtsParticipant
from coupler.liggghts.run import open_session

pytestmark = pytest.mark.liggghts

G = 9.81
THREE_CLUMPS = f"""
name = "three_clumps"
[domain]
upper = [0.9, 0.3, 1.0]
cell_size = 0.05
gravity = [0.0, 0.0, -{G}]
[grains]
placement = "explicit"
[[grains.classes]]
name = "D50"
diameter = 0.05
[[grains.bodies]]
class = "D50"
position = [0.15, 0.15, 0.7]
quaternion = [0.9233805168766387, 0.10259783520851541, 0.3077935056255462, -0.20519567041703082]
velocity = [0.1, 0.0, 0.2]
[[grains.bodies]]
class = "D50"
position = [0.45, 0.15, 0.5]
quaternion = [0.5, 0.5, 0.5, 0.5]
velocity = [0.0, 0.05, 0.0]
[[grains.bodies]]
class = "D50"
position = [0.75, 0.15, 0.5]
quaternion = [0.7071067811865476, 0.0, 0.7071067811865476, 0.0]
[time]
end = 0.02
dem_dt = 1.0e-5
"""


@pytest.fixture(scope="module")
def three_clumps(tmp_path_factory):
    """Body 0 falls freely; body 1 carries an upward force equal to its weight; body 2 its
    weight and a torque alpha I3 about its third principal axis."""
    require_liggghts()
    case = loads_case(THREE_CLUMPS)
    work = tmp_path_factory.mktemp("three_clumps")
    dem, inp = open_session(case, work)
    try:
        start = dem.call("state")
        mass = start["mass"]
        alpha = 3.0  # rad/s2
        e3 = start["axes"][2, :, 2]
        force = np.zeros((3, 3))
        torque = np.zeros((3, 3))
        force[1:, 2] = mass[1:] * G
        torque[2] = alpha * start["inertia"][2, 2] * e3
        dem.call("set_fluid_loads", force, torque)
        n_steps = 2000
        dem.call("advance", n_steps)
        end = dem.call("state")
    finally:
        dem.close()
    return {"case": case, "inp": inp, "start": start, "end": end, "t": n_steps * 1.0e-5, "alpha": alpha, "e3": e3}


def test_bodies_start_exactly_where_placement_puts_them(three_clumps):
    inp, start = three_clumps["inp"], three_clumps["start"]
    bodies = inp.bodies
    assert np.array_equal(start["position"], bodies.position)
    assert np.array_equal(start["velocity"], bodies.velocity)
    q = bodies.quaternion * np.sign(bodies.quaternion[:, :1])
    assert np.abs(start["quaternion"] - q).max() < 1e-14
    assert np.abs(start["omega"]).max() < 1e-14
    grain = bodies.templates[0]
    assert np.abs(start["mass"] / grain.mass - 1.0).max() < 1e-14
    assert np.abs(start["inertia"] / grain.principal_moments - 1.0).max() < 1e-14


def test_free_fall_matches_z0_minus_g_t2_over_2(three_clumps):
    start, end, t = three_clumps["start"], three_clumps["end"], three_clumps["t"]
    p0, v0 = start["position"][0], start["velocity"][0]
    expected = p0 + v0 * t + np.array([0.0, 0.0, -0.5 * G * t * t])
    relative = np.abs(end["position"][0] - expected) / np.abs(expected)
    print(f"free fall: z = {end['position'][0, 2]:.15f} m, expected {expected[2]:.15f} m, rel. error {relative[2]:.2e}")
    assert relative.max() < 1e-9
    assert abs(end["velocity"][0, 2] - (v0[2] - G * t)) < 1e-9


def test_upward_force_equal_to_weight_holds_the_clump(three_clumps):
    start, end = three_clumps["start"], three_clumps["end"]
    dv = end["velocity"][1] - start["velocity"][1]
    print(f"force = weight: delta v = {dv} m/s over {three_clumps['t']} s")
    assert abs(dv[2]) < 1e-6
    assert np.abs(dv).max() < 1e-6
    assert np.abs(end["omega"][1]).max() < 1e-9


def test_torque_about_principal_axis_gives_omega_alpha_t(three_clumps):
    end, alpha, t, e3 = three_clumps["end"], three_clumps["alpha"], three_clumps["t"], three_clumps["e3"]
    omega = end["omega"][2]
    along = float(omega @ e3)
    print(f"torque alpha I3: omega.e3 = {along:.9f} rad/s, alpha t = {alpha * t:.9f} rad/s")
    assert abs(along / (alpha * t) - 1.0) < 1e-3
    assert np.linalg.norm(omega - along * e3) < 1e-3 * alpha * t
    # the body turned about e3 by alpha t^2 / 2: the axis itself stays put
    assert np.abs(end["axes"][2, :, 2] - e3).max() < 1e-9


def test_template_mass_and_inertia_against_liggghts_monte_carlo(tmp_path):
    require_liggghts()
    names = (40, 50, 70, 90, 120)
    classes = "".join(f'[[grains.classes]]\nname = "D{d}"\ndiameter = {d / 1000}\n' for d in names)
    bodies = "".join(
        f'[[grains.bodies]]\nclass = "D{d}"\nposition = [{0.15 + 0.3 * k}, 0.15, 0.2]\n' for k, d in enumerate(names)
    )
    case = loads_case(
        f'name = "mc"\n[domain]\nupper = [1.5, 0.3, 0.4]\ncell_size = 0.05\ngravity = [0.0, 0.0, 0.0]\n'
        f'[grains]\nplacement = "explicit"\n{classes}{bodies}[time]\nend = 0.01\n'
    )
    dem, inp = open_session(case, tmp_path, mass_properties="monte_carlo")
    try:
        state = dem.call("state")
    finally:
        dem.close()
    print(f"{'class':>6} {'mass ours':>11} {'mass LIGGGHTS':>13} {'I1..I3 ours (kg m2)':>36} {'I1..I3 LIGGGHTS':>36}")
    for k, grain in enumerate(inp.bodies.templates):
        ours_i = grain.principal_moments
        theirs_i = np.sort(state["inertia"][k])
        ours_text = " ".join(f"{v:.4e}" for v in ours_i)
        theirs_text = " ".join(f"{v:.4e}" for v in theirs_i)
        print(f"{'D' + str(names[k]):>6} {grain.mass:11.6f} {state['mass'][k]:13.6f} {ours_text:>36} {theirs_text:>36}")
        assert abs(state["mass"][k] / grain.mass - 1.0) < 0.01
        assert np.abs(theirs_i / ours_i - 1.0).max() < 0.01


def _broken_templates(tmp_path: Path) -> Path:
    folder = tmp_path / "templates"
    folder.mkdir()
    text = (REPO / "liggghts_templates" / "in.clumps").read_text()
    (folder / "in.clumps").write_text(text.replace("fix             ms all multisphere",
                                                   "fix             ms all multisphere_typo"))
    return folder


def test_invalid_input_reported_in_one_line_and_this_process_survives(tmp_path, monkeypatch):
    require_liggghts()
    monkeypatch.setenv("COUPLER_LIGGGHTS_TEMPLATES", str(_broken_templates(tmp_path)))
    case = loads_case(THREE_CLUMPS)
    with pytest.raises(ExternalCodeError) as info:
        open_session(case, tmp_path / "run")
    message = str(info.value)
    print(message)
    assert "\n" not in message
    assert message.startswith("LIGGGHTS: ERROR: Invalid fix style")
    assert (tmp_path / "run" / "log.liggghts").is_file()
    assert os.getpid() > 0


def test_cli_prints_liggghts_error_in_one_line_and_exits_3(tmp_path):
    require_liggghts()
    env = dict(os.environ, COUPLER_LIGGGHTS_TEMPLATES=str(_broken_templates(tmp_path)))
    result = subprocess.run(
        [sys.executable, "-m", "coupler", "run", str(CASES / "collision_pair.toml"), "--out", str(tmp_path / "run"),
         "--set", "coupling.backend=external"],
        capture_output=True, text=True, env=env, cwd=REPO, timeout=120,
    )
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    print(result.stderr)
    assert result.returncode == 3  # an external-code failure (README, Safety)
    assert len(lines) == 1
    assert "ERROR: Invalid fix style" in lines[0] and "multisphere_typo" in lines[0]


def test_participant_interface_read_write_and_checkpoint(tmp_path):
    """initialize / advance / read / write / get_state / set_state / finalize on the real LIGGGHTS."""
    require_liggghts()
    case = loads_case(THREE_CLUMPS.replace('quaternion = [0.5, 0.5, 0.5, 0.5]\n', ''))
    dem = LiggghtsParticipant(tmp_path)
    dem.initialize(case)
    try:
        assert dem.dem_dt == 1.0e-5 and dem.n_bodies == 3
        mass = dem.read("mass")
        with pytest.raises(CouplerError, match="cannot read 'pressure'"):
            dem.read("pressure")
        with pytest.raises(CouplerError, match=r"shape \(2, 3\)"):
            dem.write("fluid_force", np.zeros((2, 3)))
        with pytest.raises(CouplerError, match="whole number of DEM steps"):
            dem.advance(1.5e-5)
        force = np.zeros((3, 3))
        force[:, 2] = 0.5 * mass * G  # half the weight
        dem.write("fluid_force", force)
        checkpoint = dem.get_state()
        dem.advance(0.01)
        first = dem.read("position")
        # half the weight left: z = z0 + v0 t - g t^2 / 4
        p0, v0 = checkpoint["position"], checkpoint["velocity"]
        expected = p0[:, 2] + v0[:, 2] * 0.01 - 0.25 * G * 0.01**2
        assert np.abs(first[:, 2] / expected - 1.0).max() < 1e-9
        # none of the three rotates, so the checkpoint can be restored and replayed exactly
        dem.set_state(checkpoint)
        assert dem.time == 0.0
        dem.advance(0.01)
        assert np.abs(dem.read("position") - first).max() < 1e-15
    finally:
        dem.finalize()


def test_participant_restores_a_turned_body_by_reinserting_it(tmp_path):
    """LIGGGHTS 3.8 cannot set an orientation: a checkpoint of a turned body is re-inserted."""
    require_liggghts()
    spinning = THREE_CLUMPS.replace("[[grains.bodies]]\nclass", "[[grains.bodies]]\nomega = [0.0, 0.0, 2.0]\nclass", 1)
    case = loads_case(spinning)
    dem = LiggghtsParticipant(tmp_path)
    dem.initialize(case)
    try:
        checkpoint = dem.get_state()
        dem.advance(0.001)
        turned = dem.read("quaternion")
        assert np.abs(turned[0] - checkpoint["quaternion"][0]).max() > 1e-4  # 2 mrad about z
        dem.set_state(checkpoint)
        assert np.abs(dem.read("quaternion") - checkpoint["quaternion"]).max() < 1e-13
        dem.advance(0.001)
        assert np.abs(dem.read("quaternion") - turned).max() < 1e-12
    finally:
        dem.finalize()


def test_bed_pour_1000_clumps_start_where_placement_puts_them(tmp_path):
    """All 1000 bodies of cases/bed_pour.toml, one insertion each, in order and exact."""
    require_liggghts()
    case = load_case(CASES / "bed_pour.toml")
    dem, inp = open_session(case, tmp_path, thermo_every=1000)
    try:
        start = dem.call("state")
        dem.call("advance", 5)
        after = dem.call("state")
    finally:
        dem.close()
    bodies = inp.bodies
    assert start["position"].shape == (1000, 3)
    assert np.array_equal(start["position"], bodies.position)
    q = bodies.quaternion * np.sign(bodies.quaternion[:, :1])
    assert np.abs(start["quaternion"] - q).max() < 1e-12
    masses = np.array([g.mass for g in bodies.templates])[bodies.class_index]
    assert np.abs(start["mass"] / masses - 1.0).max() < 1e-14
    # five steps of free fall (the bodies start apart)
    t = 5 * inp.dt
    assert np.abs(after["position"][:, 2] - (bodies.position[:, 2] - 0.5 * G * t * t)).max() < 1e-12


def test_a_removed_body_turns_the_direct_views_off_and_rows_stay_in_tag_order(tmp_path):
    """LIGGGHTS removes a body whose spheres are deleted by moving its last body into the slot:
    the local order is no longer the tag order, so the worker leaves its direct views and reads
    through the coupling interface (tag order, the removed body's row zero)."""
    require_liggghts()
    dem, _ = open_session(loads_case(THREE_CLUMPS), tmp_path)
    try:
        assert dem.call("direct_access")
        dem.call("command", "region coupler_gone sphere 0.15 0.15 0.7 0.04")
        dem.call("command", "delete_atoms region coupler_gone")
        dem.call("advance", 1, steps=1)
        assert not dem.call("direct_access")
        position = dem.call("motion")["position"]
    finally:
        dem.close()
    assert np.all(position[0] == 0.0)
    assert np.allclose(position[1:], [[0.45, 0.15, 0.5], [0.75, 0.15, 0.5]], atol=1e-5)
