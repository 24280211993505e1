"""The coupler plugin inside the real OpenFOAM (Debian v1912): reset fvOption and force density.

Cases are small closed boxes written by ``foam_box_case`` and run by the stock interFoam,
which loads ``libcouplerFoam.so`` by absolute path.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from coupler.foam.dictionary import Dimensions
from coupler.foam.exchange import FoamExchange
from coupler.foam.fields import FoamField, read_field, write_field
from coupler.foam.setup import plugin_library_path, plugin_sources_hash, plugin_status
from tests.integration.foam_box_case import BoxCase, foam_env, require_openfoam, run_foam, write_box_case

pytestmark = pytest.mark.openfoam

RHO_SOLID = 2650.0  # kg/m3
RHO_WATER = 998.2  # kg/m3
RHO_AIR = 1.204  # kg/m3, as foam_box_case writes it
G = 9.81  # m/s2


@pytest.fixture(scope="module")
def plugin() -> Path:
    require_openfoam()
    return plugin_library_path()


def _block(case: BoxCase, centre: tuple[float, float, float], half: float) -> np.ndarray:
    return np.all(np.abs(case.centres - np.array(centre)) < half, axis=1)


def _latest(case: BoxCase, name: str) -> np.ndarray:
    times = sorted((p for p in case.root.iterdir() if p.is_dir() and p.name.replace(".", "").isdigit()
                    and p.name != "0"), key=lambda p: float(p.name))
    return read_field(times[-1] / name).internal_values(case.n_cells)


def test_status_reports_built_plugin(plugin: Path) -> None:
    status = plugin_status()
    assert status["plugin_built"] and status["plugin_up_to_date"], status
    assert Path(str(status["plugin"])) == plugin
    assert len(plugin_sources_hash()) == 64


def test_full_solid_block_takes_the_solid_velocity(plugin: Path, tmp_path: Path) -> None:
    """alpha.solid = 1 with Us = (0.1, 0, 0) in still water: U = Us there after one step."""
    shape, length = (10, 10, 10), (0.1, 0.1, 0.1)
    case = BoxCase(tmp_path, shape, length)
    block = _block(case, (0.05, 0.05, 0.04), 0.02)
    alpha = block.astype(float)
    us = np.zeros((case.n_cells, 3))
    us[block] = (0.1, 0.0, 0.0)
    case = write_box_case(tmp_path, shape, length, plugin, alpha_solid=alpha, solid_velocity=us,
                          water_level=0.08, rho_solid=RHO_SOLID, rho_fluid=RHO_WATER)
    assert run_foam(case).returncode == 0, (case.root / "log.interFoam").read_text()[-2000:]
    u = _latest(case, "U")
    assert block.sum() == 64
    assert np.max(np.abs(u[block] - us[block])) <= 1e-10
    # The still water around it was set moving by the block (the reset is felt by the fluid).
    assert np.max(np.abs(u[~block])) > 1e-8


def test_half_solid_is_the_mass_weighted_mean(plugin: Path, tmp_path: Path) -> None:
    """alpha = 0.5: U = (rho_s a Us + rho_f (1 - a) U*) / (rho_s a + rho_f (1 - a)), Eq. (A.3.70),
    applied to the corrected U (``forcing correct``, the reset without the matrix)."""
    shape, length = (10, 10, 10), (0.1, 0.1, 0.1)
    case = BoxCase(tmp_path, shape, length)
    block = _block(case, (0.05, 0.05, 0.04), 0.02)
    alpha = np.where(block, 0.5, 0.0)
    us = np.zeros((case.n_cells, 3))
    us[block] = (0.1, 0.0, 0.0)
    case = write_box_case(tmp_path, shape, length, plugin, alpha_solid=alpha, solid_velocity=us,
                          water_level=0.08, initial_velocity=(0.02, 0.01, 0.0), store_before_reset=True,
                          rho_solid=RHO_SOLID, rho_fluid=RHO_WATER, forcing="correct")
    assert run_foam(case).returncode == 0, (case.root / "log.interFoam").read_text()[-2000:]
    u = _latest(case, "U")
    u_pred = _latest(case, "U.beforeReset")
    # interFoam's mixture density rho = alpha1 rho1 + (1 - alpha1) rho2 of this step.
    water = _latest(case, "alpha.water")[:, None]
    rho_f = water * RHO_WATER + (1 - water) * RHO_AIR
    a = alpha[:, None]
    expected = (RHO_SOLID * a * us + rho_f * (1 - a) * u_pred) / (RHO_SOLID * a + rho_f * (1 - a))
    assert np.max(np.abs(u - expected)) <= 1e-10
    # Non-trivial: the reset moved the block's velocity by more than 1 cm/s.
    assert np.min(np.abs(u[block, 0] - u_pred[block, 0])) > 0.01


def test_limit_reset_takes_the_solid_velocity_in_partly_covered_cells(plugin: Path, tmp_path: Path) -> None:
    """reset limit: U = Us wherever alpha > 0 (the native reset of resolved grains), even at alpha = 0.25."""
    shape, length = (10, 10, 10), (0.1, 0.1, 0.1)
    case = BoxCase(tmp_path, shape, length)
    block = _block(case, (0.05, 0.05, 0.04), 0.02)
    alpha = np.where(block, 0.25, 0.0)
    us = np.zeros((case.n_cells, 3))
    us[block] = (0.1, 0.0, 0.0)
    case = write_box_case(tmp_path, shape, length, plugin, alpha_solid=alpha, solid_velocity=us,
                          water_level=0.08, initial_velocity=(0.02, 0.01, 0.0), store_before_reset=True,
                          rho_solid=RHO_SOLID, rho_fluid=RHO_WATER, reset="limit")
    assert run_foam(case).returncode == 0, (case.root / "log.interFoam").read_text()[-2000:]
    u, u_pred = _latest(case, "U"), _latest(case, "U.beforeReset")
    assert np.max(np.abs(u[block] - us[block])) <= 1e-10
    assert np.min(np.abs(u[block, 0] - u_pred[block, 0])) > 0.01  # the reset moved it


def test_reset_force_is_the_momentum_the_reset_took_out(plugin: Path, tmp_path: Path) -> None:
    """resetForce = rho_f (U* - U) V / dt per cell, U from Eq. (A.3.70) applied to U* (the last
    corrector), with ``forcing correct`` (the reset without the matrix).

    The expected value is formed here from the written fields (U.beforeReset, U, alpha.water), not
    from the plugin's code: the blend in one block (alpha = 0.5) and, with ``reset field``, the
    limit U = Us in another block whose ``limit.solid`` is 1.
    """
    shape, length = (10, 10, 10), (0.1, 0.1, 0.1)
    dt = 1e-3
    case = BoxCase(tmp_path, shape, length)
    blend = _block(case, (0.03, 0.05, 0.04), 0.015)
    limit = _block(case, (0.07, 0.05, 0.04), 0.015)
    alpha = np.where(blend | limit, 0.5, 0.0)
    us = np.zeros((case.n_cells, 3))
    us[blend | limit] = (0.1, 0.0, -0.05)
    case = write_box_case(tmp_path, shape, length, plugin, alpha_solid=alpha, solid_velocity=us, dt=dt,
                          water_level=0.08, initial_velocity=(0.02, 0.01, 0.0), store_before_reset=True,
                          rho_solid=RHO_SOLID, rho_fluid=RHO_WATER, reset="field", forcing="correct")
    write_field(case.root / "0/limit.solid", FoamField("limit.solid", "volScalarField", Dimensions((0,) * 7),
                                                       limit.astype(float), {"walls": {"type": "zeroGradient"}}))
    assert run_foam(case).returncode == 0, (case.root / "log.interFoam").read_text()[-2000:]
    u, u_pred, removed = _latest(case, "U"), _latest(case, "U.beforeReset"), _latest(case, "resetForce")
    water = _latest(case, "alpha.water")[:, None]
    rho_f = water * RHO_WATER + (1 - water) * RHO_AIR
    a = alpha[:, None]
    blended = (RHO_SOLID * a * us + rho_f * (1 - a) * u_pred) / (RHO_SOLID * a + rho_f * (1 - a))
    assert np.max(np.abs(u[blend] - blended[blend])) <= 1e-10  # Eq. (A.3.70) where limit.solid = 0
    assert np.max(np.abs(u[limit] - us[limit])) <= 1e-10  # U = Us where limit.solid = 1
    expected = rho_f * (u_pred - u) * case.cell_volume / dt
    scale = float(np.max(np.abs(expected)))
    # 1e-10 of the largest: both sides are the same doubles up to the division's round-off
    assert np.max(np.abs(removed - expected)) <= 1e-10 * scale
    assert np.all(removed[~(blend | limit)] == 0.0)
    # non-trivial: the limit block loses more momentum than the blend block
    assert scale > 1e-3
    assert np.abs(removed[limit, 0]).sum() > np.abs(removed[blend, 0]).sum()


def test_matrix_forcing_reset_force(plugin: Path, tmp_path: Path) -> None:
    """``forcing matrix`` (the default): a limit block ends at U = Us; a blended block keeps the
    corrector's U (the matrix blended HbyA) and its resetForce is the relaxation's force
    rho_f V k (U - Us), k = A w / (1 - w), with A = 1/dt up to the diffusion and convection
    diagonal (6 nu dt / dx^2 = 6e-5 and about U dt / dx = 2e-3 here, hence the 1 % below).
    """
    shape, length = (10, 10, 10), (0.1, 0.1, 0.1)
    dt = 1e-3
    case = BoxCase(tmp_path, shape, length)
    blend = _block(case, (0.03, 0.05, 0.04), 0.015)
    limit = _block(case, (0.07, 0.05, 0.04), 0.015)
    alpha = np.where(blend | limit, 0.5, 0.0)
    us = np.zeros((case.n_cells, 3))
    us[blend | limit] = (0.1, 0.0, -0.05)
    case = write_box_case(tmp_path, shape, length, plugin, alpha_solid=alpha, solid_velocity=us, dt=dt,
                          water_level=0.08, initial_velocity=(0.02, 0.01, 0.0), store_before_reset=True,
                          rho_solid=RHO_SOLID, rho_fluid=RHO_WATER, reset="field")
    write_field(case.root / "0/limit.solid", FoamField("limit.solid", "volScalarField", Dimensions((0,) * 7),
                                                       limit.astype(float), {"walls": {"type": "zeroGradient"}}))
    assert run_foam(case).returncode == 0, (case.root / "log.interFoam").read_text()[-2000:]
    u, u_pred, removed = _latest(case, "U"), _latest(case, "U.beforeReset"), _latest(case, "resetForce")
    assert np.max(np.abs(u[limit] - us[limit])) <= 1e-10
    np.testing.assert_array_equal(u[blend], u_pred[blend])  # correct(U) leaves blended cells
    water = _latest(case, "alpha.water")[:, None]
    rho_f = water * RHO_WATER + (1 - water) * RHO_AIR
    a = alpha[:, None]
    w = RHO_SOLID * a / (RHO_SOLID * a + rho_f * (1 - a))
    expected = rho_f * case.cell_volume * w / (1 - w) * (u - us) / dt
    scale = float(np.max(np.abs(expected[blend])))
    assert scale > 1e-3
    assert np.max(np.abs(removed[blend] - expected[blend])) <= 0.01 * scale
    assert np.all(removed[~(blend | limit)] == 0.0)
    # the blend moved the block's velocity towards Us, less than the limit did
    assert np.all(np.abs(u[blend, 0] - 0.1) < np.abs(0.02 - 0.1))


def test_unknown_reset_mode_is_a_fatal_error(plugin: Path, tmp_path: Path) -> None:
    case = write_box_case(tmp_path, (4, 4, 4), (0.1, 0.1, 0.1), plugin, water_level=0.08, reset="sharp")
    result = run_foam(case)
    log = (case.root / "log.interFoam").read_text()
    assert result.returncode != 0
    assert "reset 'sharp' unknown (valid: blend limit field)" in log


def test_per_cell_solid_density_sent_by_the_exchange(plugin: Path, tmp_path: Path) -> None:
    """Grains of two densities: the reset weights each cell with the density sent for it
    (``forcing correct``: the weight shows in the corrected U directly)."""
    shape, length = (10, 10, 10), (0.1, 0.1, 0.1)
    light = _block(BoxCase(tmp_path, shape, length), (0.03, 0.05, 0.04), 0.015)
    heavy = _block(BoxCase(tmp_path, shape, length), (0.07, 0.05, 0.04), 0.015)
    with FoamExchange("unix", tmp_path / "run", timeout=60.0) as ex:
        case = write_box_case(tmp_path / "case", shape, length, plugin, water_level=0.08,
                              initial_velocity=(0.02, 0.01, 0.0), store_before_reset=True,
                              rho_solid=RHO_SOLID, rho_fluid=RHO_WATER, forcing="correct",
                              function_object=ex.function_object_text(plugin))
        with (case.root / "log.interFoam").open("w") as log:
            proc = subprocess.Popen(["interFoam", "-case", str(case.root)], stdout=log, stderr=subprocess.STDOUT,
                                    env=foam_env())
        try:
            ex.attach(proc, case.root / "log.interFoam")
            geo = ex.accept()
            alpha = np.where(light | heavy, 0.5, 0.0)
            us = np.zeros((geo.n_cells, 3))
            us[light | heavy] = (0.1, 0.0, 0.0)
            rho_s = np.where(light, 1200.0, 4000.0)
            ex.send_solid(alpha, us, solid_density=rho_s)
            assert ex.receive() is not None
            ex.send_solid(alpha, us, solid_density=rho_s)  # the answer OpenFOAM waits for before it ends
            assert ex.receive() is None  # one step: OpenFOAM ends and writes
            assert proc.wait(timeout=60) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
    u = _latest(case, "U")
    u_pred = _latest(case, "U.beforeReset")
    water = _latest(case, "alpha.water")[:, None]
    rho_f = water * RHO_WATER + (1 - water) * RHO_AIR
    a, rs = alpha[:, None], rho_s[:, None]
    expected = (rs * a * us + rho_f * (1 - a) * u_pred) / (rs * a + rho_f * (1 - a))
    solid = light | heavy
    assert np.max(np.abs(u[solid] - expected[solid])) <= 1e-10
    # rhoSolid (2650) would give a different velocity in both blocks.
    single = (RHO_SOLID * a * us + rho_f * (1 - a) * u_pred) / (RHO_SOLID * a + rho_f * (1 - a))
    assert np.min(np.abs(u[solid, 0] - single[solid, 0])) > 1e-4
    np.testing.assert_array_equal(_latest(case, "rho.solid")[solid], rho_s[solid])


def _sphere_fraction(case: BoxCase, centre: np.ndarray, radius: float, dx: float, sub: int = 8) -> np.ndarray:
    """Volume fraction of a sphere in each cell by sub x sub x sub point sampling."""
    alpha = np.zeros(case.n_cells)
    dist = np.linalg.norm(case.centres - centre, axis=1)
    half_diag = 0.5 * np.sqrt(3.0) * dx
    alpha[dist < radius - half_diag] = 1.0
    cut = np.nonzero(np.abs(dist - radius) <= half_diag)[0]
    offsets = (np.arange(sub) + 0.5) / sub - 0.5
    grid = np.stack(np.meshgrid(offsets, offsets, offsets, indexing="ij"), axis=-1).reshape(-1, 3) * dx
    pts = case.centres[cut, None, :] + grid[None, :, :]
    alpha[cut] = np.mean(np.linalg.norm(pts - centre, axis=2) < radius, axis=1)
    return alpha


def test_buoyancy_of_a_fixed_sphere(plugin: Path, tmp_path: Path) -> None:
    """Sum of alpha f V over a fixed sphere in still water = rho_f g V (Archimedes) within 1 %.

    16 cells per diameter; f is the plugin's force density (Eq. (A.3.43)) received over the
    exchange after one step, the sphere's solid fraction sent by this test.
    """
    diameter = 0.04  # m
    dx = diameter / 16
    shape = (24, 24, 32)
    length = (shape[0] * dx, shape[1] * dx, shape[2] * dx)
    centre = np.array([0.5 * length[0], 0.5 * length[1], 0.035])
    with FoamExchange("unix", tmp_path / "run", timeout=60.0) as ex:
        case = write_box_case(tmp_path / "case", shape, length, plugin, steps=1, water_level=0.07,
                              function_object=ex.function_object_text(plugin), rho_fluid=RHO_WATER)
        alpha = _sphere_fraction(case, centre, 0.5 * diameter, dx)
        log = case.root / "log.interFoam"
        with log.open("w") as handle:
            proc = subprocess.Popen(["interFoam", "-case", str(case.root)], stdout=handle,
                                    stderr=subprocess.STDOUT, env=foam_env())
        try:
            ex.attach(proc, log)
            geo = ex.accept()
            np.testing.assert_allclose(geo.centres, case.centres, rtol=0, atol=1e-12)
            ex.send_solid(alpha, np.zeros((geo.n_cells, 3)))
            state = ex.receive()
            assert state is not None
            ex.send_solid(alpha, np.zeros((geo.n_cells, 3)))
            assert ex.receive() is None
            assert proc.wait(timeout=60) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
    f = state.fields["forceDensity"]
    assert np.all(f[alpha == 0] == 0.0)
    force = np.sum(alpha[:, None] * f * geo.volumes[:, None], axis=0)
    volume = np.pi * diameter**3 / 6
    archimedes = RHO_WATER * G * volume
    print(f"buoyancy: F_z / (rho_f g V) = {force[2] / archimedes:.5f}, alpha volume / V = "
          f"{np.sum(alpha * geo.volumes) / volume:.5f}")
    assert abs(force[2] / archimedes - 1) < 0.01, force
    assert np.max(np.abs(force[:2])) < 1e-3 * archimedes


def test_correcting_phi_breaks_boundedness_so_it_is_off(plugin: Path, tmp_path: Path) -> None:
    """Does making phi consistent with the reset matter?  Measured: yes, and it hurts.

    A solid block moving at 0.1 m/s through water for 20 steps. Blending the face flux phi
    with the solid's flux (``correctPhi true``) makes phi non-solenoidal, and MULES then
    carries alpha.water well above 1 (measured 1.077 against 1.006 without); the flow around
    the block differs by about 20 % of the block speed. The default is therefore off: phi stays
    the solenoidal flux of the projection and sees the reset at the next pressure corrector.
    """
    shape, length = (24, 12, 16), (0.12, 0.06, 0.08)
    results = {}
    for correct_phi in (False, True):
        root = tmp_path / f"correct_phi_{correct_phi}"
        case = BoxCase(root, shape, length)
        block = _block(case, (0.04, 0.03, 0.05), 0.0101)
        us = np.zeros((case.n_cells, 3))
        us[block] = (0.1, 0.0, 0.0)
        case = write_box_case(root, shape, length, plugin, alpha_solid=block.astype(float), solid_velocity=us,
                              water_level=0.075, correct_phi=correct_phi, steps=20, dt=2e-3)
        assert run_foam(case).returncode == 0, (case.root / "log.interFoam").read_text()[-2000:]
        results[correct_phi] = (_latest(case, "U"), _latest(case, "alpha.water"), block)
    (u_off, water_off, block), (u_on, water_on, _) = results[False], results[True]
    overshoot_off = water_off.max() - 1
    overshoot_on = water_on.max() - 1
    print(f"correctPhi off: max alpha.water - 1 = {overshoot_off:.4f}; on: {overshoot_on:.4f}; "
          f"max |U_on - U_off| outside the block = {np.max(np.abs(u_on - u_off)[~block]):.4f} m/s")
    assert overshoot_off < 0.02
    assert overshoot_on > 0.04
    assert overshoot_on > 4 * overshoot_off
    assert np.max(np.abs(u_on - u_off)[~block]) > 0.05 * 0.1


def test_viscous_force_density_in_plane_poiseuille_flow(plugin: Path, tmp_path: Path) -> None:
    """The plugin's force density over a sphere in plane Poiseuille flow = mu u'' V within 2 %.

    Between no-slip walls at z = 0 and H, periodic in x and y, the water moves with
    ``u_x = 4 U0 z (H - z) / H^2``: ``div(2 mu S) = mu u''(z) e_x = -8 mu U0 / H^2 e_x`` everywhere
    and the pressure has no gradient along x (the flow is undriven; over the one step of 1 ms
    it decays by ``nu t u'' / U0 = 5e-6``, the wall layers reach sqrt(nu t) = 0.03 mm, the sphere
    is 7 cells from the walls). The sphere (D = 16 mm, 10 cells per D) sent over the exchange
    moves with the water at each cell: ``Us`` is the profile at the end of the step (decayed by
    ``nu u'' dt``), so that the reset (``forcing matrix``, as coupled runs use it) leaves the flow
    it samples as it is. ``sum alpha f_x V`` is then the viscous force on that volume of water,
    ``mu u'' V_alpha`` (``V_alpha = sum alpha V``). Gauss-linear gradients and divergence are exact
    for a quadratic on a uniform mesh, so the 2 % of issue 14 is far above the discretisation
    (measured: 1 - 9e-6); a plugin without the viscous term reports 0. With ``Us`` the profile at
    the start of the step the region does not slow down with the water, and the pressure that
    the matrix forcing builds to hold it adds 28 % (an added-mass reaction, not the stress).
    """
    height, u0 = 0.04, 0.01  # m, m/s
    diameter = 0.016
    dx = diameter / 10
    shape = (16, 16, 25)
    length = (shape[0] * dx, shape[1] * dx, shape[2] * dx)
    mu = RHO_WATER * 1.004e-6  # Pa s, foam_box_case's water
    assert abs(length[2] - height) < 1e-12
    centre = np.array([0.5 * length[0], 0.5 * length[1], 0.5 * height])
    with FoamExchange("unix", tmp_path / "run", timeout=60.0) as ex:
        case = BoxCase(tmp_path / "case", shape, length)
        z = case.centres[:, 2]
        profile = np.zeros((case.n_cells, 3))
        profile[:, 0] = 4.0 * u0 * z * (height - z) / height**2
        # the water's velocity at the end of the step: the profile decays by nu u'' dt
        moving = profile.copy()
        moving[:, 0] += -8.0 * mu / RHO_WATER * u0 / height**2 * 1e-3
        case = write_box_case(tmp_path / "case", shape, length, plugin, steps=1, rho_fluid=RHO_WATER,
                              function_object=ex.function_object_text(plugin), cyclic="xy")
        walls = {"walls": {"type": "noSlip"}, **{f"{a}_{e}": {"type": "cyclic"} for a in "xy" for e in ("min", "max")}}
        write_field(case.root / "0/U", FoamField("U", "volVectorField", Dimensions((0, 1, -1, 0, 0, 0, 0)),
                                                 profile, walls))
        alpha = _sphere_fraction(case, centre, 0.5 * diameter, dx)
        log = case.root / "log.interFoam"
        with log.open("w") as handle:
            proc = subprocess.Popen(["interFoam", "-case", str(case.root)], stdout=handle,
                                    stderr=subprocess.STDOUT, env=foam_env())
        try:
            ex.attach(proc, log)
            geo = ex.accept()
            np.testing.assert_allclose(geo.centres, case.centres, rtol=0, atol=1e-12)
            ex.send_solid(alpha, moving)
            state = ex.receive()
            assert state is not None
            ex.send_solid(alpha, moving)
            assert ex.receive() is None
            assert proc.wait(timeout=60) == 0, log.read_text()[-2000:]
        finally:
            if proc.poll() is None:
                proc.kill()
    f = state.fields["forceDensity"]
    solid_volume = float(np.sum(alpha * geo.volumes))
    force = np.sum(alpha[:, None] * f * geo.volumes[:, None], axis=0)
    expected = -8.0 * mu * u0 / height**2 * solid_volume
    print(f"Poiseuille: F_x / (mu u'' V) = {force[0] / expected:.6f}, F_y / (mu u'' V) = {force[1] / expected:.2e}")
    assert abs(force[0] / expected - 1.0) <= 0.02, (force, expected)
    assert abs(force[1]) <= 0.02 * abs(expected)
