"""LiggghtsParticipant on the real LIGGGHTS 3.8: every quantity of BODY_READ, exits, periodic
unwrapping, re-insertion on set_state, the overlap refusal, and the failures (a LIGGGHTS error,
a killed or stopped worker, a killed orchestrator, a driver script without a main guard).

Every test runs the real ``libliggghts.so.3`` (Debian ``liggghts``); under CI=true a missing
LIGGGHTS fails them.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, require_liggghts

from coupler.case import loads_case
from coupler.coupling.participant import BODY_READ
from coupler.errors import CaseError, CouplerError, ExternalCodeError
from coupler.liggghts.participant import LiggghtsParticipant

pytestmark = pytest.mark.liggghts

G = 9.81

#: Three clumps falling freely, apart, and one sphere (LIGGGHTS gets it as a two-sphere
#: template with an inner sphere that is not ours).
SCENE = f"""
name = "participant"
[domain]
upper = [0.9, 0.3, 1.0]
cell_size = 0.05
gravity = [0.0, 0.0, -{G}]
[grains]
placement = "explicit"
[[grains.classes]]
name = "D50"
diameter = 0.05
[[grains.classes]]
name = "ball"
diameter = 0.03
shape = "sphere"
[[grains.bodies]]
class = "D50"
position = [0.15, 0.15, 0.7]
quaternion = [0.9233805168766387, 0.10259783520851541, 0.3077935056255462, -0.20519567041703082]
velocity = [0.1, 0.0, 0.2]
omega = [1.0, -2.0, 3.0]
[[grains.bodies]]
class = "D50"
position = [0.45, 0.15, 0.5]
quaternion = [0.5, 0.5, 0.5, 0.5]
[[grains.bodies]]
class = "ball"
position = [0.75, 0.15, 0.5]
velocity = [0.0, 0.0, -0.3]
[time]
end = 0.02
dem_dt = 1.0e-5
"""


def _body(position: str, velocity: str, omega: str = "[0.0, 0.0, 0.0]", cls: str = "D50") -> str:
    return (f"[[grains.bodies]]\nclass = \"{cls}\"\nposition = {position}\nvelocity = {velocity}\n"
            f"omega = {omega}\n")


def _scene(bodies: str, extra: str = "", gravity: float = G) -> str:
    head = SCENE.split("[[grains.bodies]]")[0].replace(f"gravity = [0.0, 0.0, -{G}]",
                                                       f"gravity = [0.0, 0.0, -{gravity}]")
    return head + bodies + "[time]\nend = 0.02\ndem_dt = 1.0e-5\n" + extra


@pytest.fixture
def participant(tmp_path):
    require_liggghts()
    dem = LiggghtsParticipant(tmp_path / "dem", timeout=60.0)
    yield dem
    dem.finalize()


def test_every_body_quantity_is_read_and_spheres_match_liggghts_atoms(participant):
    case = loads_case(SCENE)
    dem = participant
    dem.initialize(case)
    assert dem.engine == "liggghts" and dem.n_bodies == 3
    assert dem.substep_dt() == dem.stable_dt() == 1.0e-5
    dem.advance(200 * dem.substep_dt())
    values = {name: dem.read(name) for name in BODY_READ}
    for name in ("position", "velocity", "omega", "inertia", "contact_force"):
        assert values[name].shape == (3, 3), name
    assert values["quaternion"].shape == (3, 4)
    assert values["mass"].shape == (3,) and np.all(np.isinf(values["exit_time"]))
    n_spheres = len(values["sphere_radius"])
    assert values["sphere_position"].shape == (n_spheres, 3)
    assert np.bincount(values["sphere_body"])[2] == 1  # the ball: one sphere (LIGGGHTS has two)
    pairs, force, point = values["contacts"]
    assert pairs.shape == (0, 2) and force.shape == (0, 3) and point.shape == (0, 3)  # all apart
    # free flight: the contact force is the total force minus weight, zero to rounding of m g
    weight = values["mass"] * G
    assert np.abs(values["contact_force"]).max() < 1e-12 * weight.max()
    # the spheres rebuilt from the poses are LIGGGHTS's own atoms, to 1e-9 m
    centres, radii, owner = dem._worker.call("atoms")
    ours = values["sphere_position"]
    worst = 0.0
    for s in range(n_spheres):
        same = np.flatnonzero(owner == values["sphere_body"][s])
        gap = np.linalg.norm(centres[same] - ours[s], axis=1) + np.abs(radii[same] - values["sphere_radius"][s])
        worst = max(worst, float(gap.min()))
    print(f"largest distance of our sphere centres from LIGGGHTS's atoms: {worst:.3g} m")
    assert worst < 1e-9
    # mass and inertia are our templates' (read once at initialize)
    bodies = dem._bodies
    assert np.abs(values["mass"] / bodies.mass - 1.0).max() < 1e-14
    moments = np.array([g.principal_moments for g in bodies.templates])[bodies.class_index]
    assert np.abs(values["inertia"] / moments - 1.0).max() < 1e-12
    # free fall: z = z0 + v0 t - g t^2 / 2, to 1e-12 relative
    t = dem.time
    expected = bodies.position[:, 2] + bodies.velocity[:, 2] * t - 0.5 * G * t * t
    assert np.abs(values["position"][:, 2] / expected - 1.0).max() < 1e-12
    with pytest.raises(CouplerError, match=r"liggghts: cannot read 'pressure' \(valid: position"):
        dem.read("pressure")
    with pytest.raises(CouplerError, match=r"liggghts: cannot write 'position' \(valid: fluid_force"):
        dem.write("position", np.zeros((3, 3)))
    with pytest.raises(CouplerError, match="whole number of DEM steps"):
        dem.advance(1.5e-5)
    with pytest.raises(CouplerError, match="fluid_force of body 1 is not finite"):
        dem.write("fluid_force", np.array([[0.0] * 3, [math.nan] * 3, [0.0] * 3]))


def test_direct_views_are_used_and_give_the_coupling_interfaces_values_bit_for_bit(tmp_path):
    """The worker reads and writes fix multisphere's per-body arrays through direct views in
    serial; a twin run with them off (every value through the coupling interface's copies)
    gives the same bits over coupling steps with changing loads, a set_state and a stop."""
    require_liggghts()
    case = loads_case(SCENE)
    rng = np.random.default_rng(7)
    loads = [(rng.normal(scale=1e-2, size=(3, 3)), rng.normal(scale=1e-5, size=(3, 3))) for _ in range(6)]
    runs = {}
    for direct in (True, False):
        dem = LiggghtsParticipant(tmp_path / f"dem_{direct}", timeout=60.0)
        try:
            dem.initialize(case)
            assert dem._dem.call("direct_access", direct) is direct
            dt = dem.substep_dt()
            seen = []
            for k, (force, torque) in enumerate(loads):
                dem.write("fluid_force", force)
                dem.write("fluid_torque", torque)
                dem.advance((k + 1) * dt)
                seen.append({name: dem.read(name) for name in BODY_READ})
                if k == 2:
                    state = dem.get_state()
                    dem.advance(5 * dt)
                    dem.set_state(state)
                    seen.append({name: dem.read(name) for name in BODY_READ})
            runs[direct] = seen
        finally:
            dem.finalize()
    for step, (fast, copied) in enumerate(zip(runs[True], runs[False], strict=True)):
        for name in BODY_READ:
            assert _same(fast[name], copied[name]), (step, name)


def _same(a: object, b: object) -> bool:
    """Equal bit for bit (arrays, or tuples / dicts of them)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return isinstance(b, tuple | list) and len(a) == len(b) and all(map(_same, a, b))
    return np.array_equal(np.asarray(a), np.asarray(b))


def test_loads_hold_until_written_again(participant):
    """An upward force equal to the weight holds the body; the load stays over later advances."""
    case = loads_case(_scene(_body("[0.45, 0.15, 0.5]", "[0.0, 0.0, 0.0]")))
    dem = participant
    dem.initialize(case)
    weight = dem.read("mass")[:, None] * np.array([0.0, 0.0, G])
    dem.write("fluid_force", weight)
    for _ in range(5):
        dem.advance(40 * dem.substep_dt())
    assert np.abs(dem.read("velocity")).max() < 1e-12
    dem.write("fluid_force", np.zeros((1, 3)))
    dem.advance(100 * dem.substep_dt())
    # now it falls from rest for 1 ms
    assert dem.read("velocity")[0, 2] == pytest.approx(-G * 1e-3, rel=1e-9)


def test_periodic_position_is_unwrapped_and_spheres_wrapped(participant):
    text = _scene(_body("[0.85, 0.15, 0.5]", "[2.0, 0.0, 0.0]"), gravity=0.0)
    text += '[boundaries]\nx_min = { type = "periodic" }\nx_max = { type = "periodic" }\n'
    case = loads_case(text)
    dem = participant
    dem.initialize(case)
    for _ in range(10):
        dem.advance(500 * dem.substep_dt())  # 0.05 s: 0.1 m per call
    t = dem.time
    # 0.85 + 2 t = 1.85 m: one period (0.9 m) crossed, reported unwrapped
    assert dem.read("position")[0, 0] == pytest.approx(0.85 + 2.0 * t, abs=1e-12)
    spheres = dem.read("sphere_position")
    assert np.all((spheres[:, 0] >= 0.0) & (spheres[:, 0] < 0.9))
    assert np.isinf(dem.read("exit_time")[0])


def test_a_body_leaving_through_an_outflow_gets_its_exit_time_and_stays(participant):
    text = _scene(_body("[0.8, 0.15, 0.5]", "[1.0, 0.0, 0.0]") + _body("[0.3, 0.15, 0.5]", "[0.0, 0.0, 0.0]"),
                  gravity=0.0)
    text += '[boundaries]\nx_max = { type = "outflow" }\n'
    case = loads_case(text)
    dem = participant
    dem.initialize(case)
    step = 10 * dem.substep_dt()  # 1e-4 s, 0.1 mm
    while np.isinf(dem.read("exit_time")[0]) and dem.time < 0.2:
        dem.advance(step)
    exit_time = dem.read("exit_time")
    # the centre crosses x = 0.9 at t = 0.1 s; marked at the end of that coupling step
    assert 0.1 <= exit_time[0] < 0.1 + step + 1e-12
    assert np.isinf(exit_time[1])
    frozen = dem.read("position")[0].copy()
    assert frozen[0] > 0.9
    for _ in range(20):
        dem.advance(step)
    assert np.array_equal(dem.read("position")[0], frozen)
    assert np.array_equal(dem.read("velocity")[0], np.zeros(3)) and np.array_equal(dem.read("omega")[0], np.zeros(3))
    assert np.array_equal(dem.read("contact_force")[0], np.zeros(3))
    # the other body is untouched by the parking
    assert np.array_equal(dem.read("position")[1], [0.3, 0.15, 0.5])


def test_set_state_reinserts_turned_bodies_and_replays_the_run(participant):
    case = loads_case(SCENE)
    dem = participant
    dem.initialize(case)
    dem.advance(100 * dem.substep_dt())
    checkpoint = dem.get_state()
    pid = dem.worker_pid
    dem.advance(300 * dem.substep_dt())
    first = {name: dem.read(name) for name in ("position", "quaternion", "velocity", "omega")}
    # the first clump spins: its orientation changed, which LIGGGHTS cannot set, so the bodies
    # are inserted again at the checkpoint in a new LIGGGHTS
    dem.set_state(checkpoint)
    assert dem.worker_pid != pid
    assert dem.time == checkpoint["time"]
    assert np.abs(dem.read("quaternion") - checkpoint["quaternion"]).max() < 1e-13
    assert np.array_equal(dem.read("position"), checkpoint["position"])
    dem.advance(300 * dem.substep_dt())
    again = {name: dem.read(name) for name in ("position", "quaternion", "velocity", "omega")}
    gaps = {name: float(np.abs(again[name] - first[name]).max()) for name in first}
    print("replay after re-insertion, largest differences:", gaps)
    # free flight from the same state: equal to the rounding of the re-inserted quaternion (1e-14),
    # carried over 300 steps of LIGGGHTS's rotation update
    assert gaps["position"] < 1e-12 and gaps["velocity"] < 1e-12
    assert gaps["quaternion"] < 1e-10 and gaps["omega"] < 1e-8


def test_initial_overlap_of_80_percent_is_refused_before_liggghts_starts(tmp_path):
    require_liggghts()
    # two balls of r = 15 mm, centres 18 mm apart: overlap 12 mm = 0.8 r
    text = _scene(_body("[0.40, 0.15, 0.5]", "[0.0, 0.0, 0.0]", cls="ball")
                  + _body("[0.418, 0.15, 0.5]", "[0.0, 0.0, 0.0]", cls="ball"))
    case = loads_case(text, source="overlap.toml")
    from coupler.native.dem.model import DemModel

    with pytest.raises(CaseError) as native:
        DemModel.from_case(case)
    dem = LiggghtsParticipant(tmp_path / "dem")
    with pytest.raises(CaseError) as external:
        dem.initialize(case)
    print(external.value)
    assert str(external.value) == str(native.value)
    assert "overlap at start beyond 0.01 of a radius (deepest 0.8" in str(external.value)
    assert str(external.value).startswith("overlap.toml: grains:")
    assert not (tmp_path / "dem").exists()  # refused before the input was written
    # 0.5 % is accepted, as natively
    ok = _scene(_body("[0.40, 0.15, 0.5]", "[0.0, 0.0, 0.0]", cls="ball")
                + _body("[0.429925, 0.15, 0.5]", "[0.0, 0.0, 0.0]", cls="ball"))
    dem.initialize(loads_case(ok))
    try:
        assert dem.n_bodies == 2
    finally:
        dem.finalize()


def test_liggghts_error_mid_run_is_one_line_with_its_own_message(participant):
    dem = participant
    dem.initialize(loads_case(SCENE))
    with pytest.raises(ExternalCodeError) as info:
        dem._worker.call("command", "fix bad all no_such_style")
    message = str(info.value)
    print(message)
    assert "\n" not in message
    assert message.startswith("LIGGGHTS: ERROR: ") and "no_such_style" in message
    with pytest.raises(ExternalCodeError, match="closed"):
        dem.advance(dem.substep_dt())


def _gone(pid: int, within: float) -> bool:
    """True once ``pid`` no longer runs (gone or a zombie) within ``within`` s."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
        except OSError:
            return True
        if state in ("Z", "X"):
            return True
        time.sleep(0.05)
    return False


def test_a_stopped_worker_is_reported_within_the_timeout(tmp_path):
    require_liggghts()
    dem = LiggghtsParticipant(tmp_path / "dem", timeout=3.0)
    dem.initialize(loads_case(SCENE))
    pid = dem.worker_pid
    try:
        os.kill(pid, signal.SIGSTOP)
        started = time.monotonic()
        with pytest.raises(ExternalCodeError) as info:
            dem.advance(10 * dem.substep_dt())
        waited = time.monotonic() - started
    finally:
        dem.finalize()
    message = str(info.value)
    print(f"{message} (after {waited:.2f} s)")
    assert "\n" not in message
    assert f"LIGGGHTS worker (pid {pid}) is stopped (SIGSTOP) within 3 s" in message
    # the 3 s timeout plus the kill and reap (bound 2 s)
    assert 3.0 <= waited < 5.0
    assert _gone(pid, 5.0)


def test_a_killed_worker_is_reported_at_once(tmp_path):
    require_liggghts()
    dem = LiggghtsParticipant(tmp_path / "dem", timeout=30.0)
    dem.initialize(loads_case(SCENE))
    try:
        os.kill(dem.worker_pid, signal.SIGKILL)
        started = time.monotonic()
        with pytest.raises(ExternalCodeError) as info:
            dem.advance(10 * dem.substep_dt())
        waited = time.monotonic() - started
    finally:
        dem.finalize()
    print(info.value)
    assert "\n" not in str(info.value)
    assert "exit code -9" in str(info.value)
    assert waited < 2.0  # EOF on the socket, not the 30 s timeout


DRIVER = """
import sys
from coupler.case import loads_case
from coupler.liggghts.participant import LiggghtsParticipant

case = loads_case(open(sys.argv[1]).read())
dem = LiggghtsParticipant(sys.argv[2])
dem.initialize(case)
print("PID", dem.worker_pid, flush=True)
dem.advance(100 * dem.substep_dt())
print("Z", repr(float(dem.read("position")[1, 2])), flush=True)
if len(sys.argv) > 3:
    print("BUSY", flush=True)
    dem.advance(10**8 * dem.substep_dt())  # minutes of LIGGGHTS: the worker is busy, not idle
dem.finalize()
"""


def _driver(tmp_path: Path, wait: bool) -> subprocess.Popen:
    (tmp_path / "scene.toml").write_text(SCENE)
    script = tmp_path / "driver.py"  # no `if __name__ == "__main__"` guard
    script.write_text(textwrap.dedent(DRIVER))
    args = [sys.executable, str(script), str(tmp_path / "scene.toml"), str(tmp_path / "dem")]
    args += ["wait"] if wait else []
    env = dict(os.environ, PYTHONPATH=str(REPO))
    # SIGINT at its default in the driver: a run started in the background of a non-interactive
    # shell (nohup ... &) inherits SIGINT ignored, and the SIGINT case would test nothing
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
                            preexec_fn=_default_sigint)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_a_driver_script_without_main_guard_works(tmp_path):
    require_liggghts()
    process = _driver(tmp_path, wait=False)
    out, err = process.communicate(timeout=300)
    print(out, err)
    assert process.returncode == 0, err
    z = float(out.split("Z ")[1].split()[0])
    t = 100 * 1.0e-5
    assert z == pytest.approx(0.5 - 0.5 * G * t * t, rel=1e-12)
    pid = int(out.split("PID ")[1].split()[0])
    assert _gone(pid, 5.0)


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_killing_the_orchestrator_leaves_no_liggghts_worker(tmp_path, how):
    require_liggghts()
    process = _driver(tmp_path, wait=True)
    try:
        assert process.stdout is not None
        pid_line = process.stdout.readline()
        pid = int(pid_line.split()[1])
        process.stdout.readline()  # stepped
        assert process.stdout.readline().strip() == "BUSY"
        time.sleep(0.5)  # inside the long advance: only a parent-death signal ends the worker now
        assert not _gone(pid, 0.2)
        process.send_signal(how)
        process.wait(30)
    finally:
        if process.poll() is None:
            process.kill()
    print(f"{signal.Signals(how).name}: orchestrator exit {process.returncode}, worker {pid}")
    assert _gone(pid, 5.0), f"LIGGGHTS worker {pid} outlived its orchestrator ({signal.Signals(how).name})"
