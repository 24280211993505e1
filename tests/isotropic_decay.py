"""Decaying isotropic turbulence against Comte-Bellot & Corrsin (1971): the LES check of issue 15 item 3.

The wind-tunnel grid turbulence of Comte-Bellot & Corrsin (1971, J. Fluid Mech. 48, 273-337,
Table 3: the 3-D energy spectra E(k) "corrected" for the finite probe, at three stations
t U0 / M = 42, 98 and 171 behind a grid of mesh M = 5.08 cm at U0 = 10 m/s), taken in the frame
moving with the mean flow, is decaying isotropic turbulence. The standard LES set-up (Kang,
Chester & Meneveau 2003, J. Fluid Mech. 480, 129; Rozema et al. 2015, Phys. Fluids 27, 085107):
a periodic cube of side 11 M, a random-phase, divergence-free field with the spectrum of the
first station, run for 56 M/U0 and 129 M/U0, and the spectra at the later stations compared.

Here the cube is solved in SI units by :class:`coupler.native.fluid.FluidModel` (one fluid,
air, no gravity, every face periodic; the case schema allows periodic x and y only, so the model
is driven directly). The initial field is divergence-free in the discrete (MAC) sense: each
Fourier mode is projected normal to the modified wavenumber (2/h) sin(k h / 2) of the staggered
divergence, and each shell |k| / k0 = n is scaled to E_42(n k0) k0.

Not collected by pytest; used by ``tests/validation/test_fluid_isotropic_decay.py`` and
``benchmarks/fluid_isotropic_decay.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from coupler.native.fluid import FluidModel, Phase
from coupler.native.fluid_boundaries import FluidBoundaries
from coupler.native.grid import Grid
from coupler.native.turbulence import Smagorinsky

FloatArray = npt.NDArray[np.float64]

#: Grid mesh M (m) and mean speed U0 (m/s) of the experiment.
MESH = 0.0508
SPEED = 10.0
#: Kinematic viscosity of the air (m2/s), 20 C.
NU_AIR = 1.5e-5
#: Side of the periodic cube (m): 11 M.
BOX = 11.0 * MESH
#: The three stations t U0 / M.
STATIONS = (42.0, 98.0, 171.0)

#: Comte-Bellot & Corrsin (1971) Table 3, corrected 3-D spectra: wavenumber k (cm^-1) and
#: E(k) (cm^3/s^2) at t U0/M = 42, 98, 171 (NaN: not measured). Transcribed from the table
#: (as also tabulated in saadgroup/TurboGenPY, cbc_spectrum.txt).
CBC_TABLE = np.array(
    [
        # k      E42     E98     E171
        [0.20, 129.0, 106.0, 92.0],
        [0.25, 230.0, 196.0, 120.0],
        [0.30, 322.0, 195.0, 125.0],
        [0.40, 435.0, 202.0, 98.0],
        [0.50, 457.0, 168.0, 81.5],
        [0.70, 380.0, 127.0, 60.2],
        [1.00, 270.0, 79.2, 39.4],
        [1.50, 168.0, 47.8, 24.1],
        [2.00, 120.0, 34.6, 16.5],
        [2.50, 89.0, 28.6, 12.5],
        [3.00, 70.3, 23.1, 9.12],
        [4.00, 47.0, 14.3, 5.62],
        [6.00, 24.7, 5.95, 1.69],
        [8.00, 12.6, 2.23, 0.520],
        [10.00, 7.42, 0.900, 0.161],
        [12.50, 3.96, 0.363, 0.0520],
        [15.00, 2.33, 0.162, 0.0141],
        [17.50, 1.34, 0.0660, np.nan],
        [20.00, 0.80, 0.0330, np.nan],
    ]
)


def cbc_spectrum(station: float) -> tuple[FloatArray, FloatArray]:
    """The measured (k (1/m), E (m3/s2)) of one station, SI units."""
    column = 1 + STATIONS.index(station)
    ok = np.isfinite(CBC_TABLE[:, column])
    return CBC_TABLE[ok, 0] * 100.0, CBC_TABLE[ok, column] * 1e-6


def cbc_interpolated(station: float, k: FloatArray) -> FloatArray:
    """E(k) of one station interpolated log-log between the table's points (m3/s2)."""
    kd, ed = cbc_spectrum(station)
    return np.exp(np.interp(np.log(k), np.log(kd), np.log(ed)))


def cbc_resolved_energy(station: float, k_cut: float, k_low: float) -> float:
    """Integral of the measured E(k) from ``k_low`` to ``k_cut`` (m2/s2), log-log interpolated."""
    k = np.linspace(k_low, k_cut, 4001)
    e = cbc_interpolated(station, k)
    return float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(k)))


def wavenumbers(n: int, h: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Wavevector components (1/m) of ``numpy.fft.rfftn`` on an n^3 grid of spacing h."""
    k = 2.0 * np.pi * np.fft.fftfreq(n, d=h)
    kr = 2.0 * np.pi * np.fft.rfftfreq(n, d=h)
    return np.meshgrid(k, k, kr, indexing="ij")


def _shell_weights(n: int) -> FloatArray:
    """rfftn counts each mode with kz in (0, n/2) for itself and its conjugate: weight 2 there."""
    w = np.full(n // 2 + 1, 2.0)
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0
    return w[None, None, :]


def staggered_spectra(u_fcc: FloatArray, v_cfc: FloatArray, w_ccf: FloatArray, h: float):
    """Shell spectrum E(n k0) (m3/s2) of the staggered velocity, n = round(|k| / k0) = 1 .. n/2.

    Each component is transformed on its own faces (a phase shift, which leaves |u_k| unchanged);
    ``0.5 sum |u_k|^2`` over the modes of shell n, divided by k0, is E(n k0).
    """
    n = u_fcc.shape[1]
    k0 = 2.0 * np.pi / (n * h)
    kx, ky, kz = wavenumbers(n, h)
    shell = np.rint(np.sqrt(kx**2 + ky**2 + kz**2) / k0).astype(int)
    density = np.zeros(shell.shape)
    for comp in (u_fcc[:-1], v_cfc[:, :-1], w_ccf[:, :, :-1]):
        density += np.abs(np.fft.rfftn(comp) / comp.size) ** 2
    density *= 0.5 * _shell_weights(n)
    energy = np.bincount(shell.ravel(), weights=density.ravel())
    shells = np.arange(1, n // 2 + 1)
    return shells * k0, energy[1 : n // 2 + 1] / k0


def initial_field(n: int, seed: int = 1971) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Random-phase, discretely divergence-free face velocities with the spectrum of station 42.

    Shells n = 1 .. n/2 - 1 carry E_42(n k0) k0 (E_42 extrapolated log-log below the table's
    first wavenumber); the shells beyond, and modes at the Nyquist index, are empty.
    """
    h = BOX / n
    k0 = 2.0 * np.pi / BOX
    rng = np.random.default_rng(seed)
    kx, ky, kz = wavenumbers(n, h)
    # modified wavenumbers of the staggered divergence (u[i+1] - u[i]) / h
    kmod = [2.0 / h * np.sin(0.5 * k * h) for k in (kx, ky, kz)]
    modes = [np.fft.rfftn(rng.standard_normal((n, n, n))) for _ in range(3)]
    kk = sum(q * q for q in kmod)
    kk[0, 0, 0] = 1.0
    dot = sum(q * m for q, m in zip(kmod, modes, strict=True)) / kk
    modes = [m - q * dot for q, m in zip(kmod, modes, strict=True)]
    shell = np.rint(np.sqrt(kx**2 + ky**2 + kz**2) / k0).astype(int)
    nyquist = (np.abs(kx) >= np.pi / h * (1 - 1e-12)) | (np.abs(ky) >= np.pi / h * (1 - 1e-12))
    nyquist |= np.abs(kz) >= np.pi / h * (1 - 1e-12)
    keep = (shell >= 1) & (shell <= n // 2 - 1) & ~nyquist
    density = 0.5 * _shell_weights(n) * sum(np.abs(m) ** 2 for m in modes)
    have = np.bincount(shell[keep], weights=density[keep], minlength=n)
    kd, ed = cbc_spectrum(42.0)
    slope = np.log(ed[1] / ed[0]) / np.log(kd[1] / kd[0])
    target = np.zeros(n)
    ks = np.arange(1, n // 2) * k0
    e = cbc_interpolated(42.0, ks)
    e = np.where(ks < kd[0], ed[0] * (ks / kd[0]) ** slope, e)
    target[1 : n // 2] = e * k0
    scale = np.zeros(n)
    scale[1 : n // 2] = np.sqrt(target[1 : n // 2] / have[1 : n // 2])
    factor = np.where(keep, scale[np.clip(shell, 0, n - 1)], 0.0)
    fields = []
    for axis, m in enumerate(modes):
        # the component lives on faces half a cell below the centres along its own axis
        shift = np.exp(-0.5j * (kx, ky, kz)[axis] * h)
        fields.append(np.fft.irfftn(m * factor * shift * (n**3), s=(n, n, n), axes=(0, 1, 2)))
    u = np.concatenate([fields[0], fields[0][:1]], axis=0)
    v = np.concatenate([fields[1], fields[1][:, :1]], axis=1)
    w = np.concatenate([fields[2], fields[2][:, :, :1]], axis=2)
    return u, v, w


@dataclass
class DecayResult:
    """Spectra and resolved energies at the stations of one run."""

    n: int
    constant: float
    k: FloatArray
    spectra: dict[float, FloatArray]
    energy: dict[float, float]
    steps: int
    max_divergence: float


def run_decay(n: int, constant: float | None = 0.17, advection: str = "central", cfl: float = 0.5,
              seed: int = 1971) -> DecayResult:
    """Run the cube from station 42 to 171 and return its spectra at 42, 98, 171.

    ``constant`` None runs without a sub-grid model.
    """
    h = BOX / n
    grid = Grid((0.0, 0.0, 0.0), (n, n, n), (h, h, h), (True, True, True))
    model = FluidModel(
        grid, FluidBoundaries.uniform("periodic"), water=Phase(1.2, NU_AIR), gravity=(0.0, 0.0, 0.0),
        advection=advection, turbulence=None if constant is None else Smagorinsky(constant), cfl=cfl,
        pressure_solver="fft",
    )
    u, v, w = initial_field(n, seed)
    model.u_fcc[...], model.v_cfc[...], model.w_ccf[...] = u, v, w
    spectra: dict[float, FloatArray] = {}
    energy: dict[float, float] = {}
    k, e = staggered_spectra(model.u_fcc, model.v_cfc, model.w_ccf, h)
    spectra[42.0], energy[42.0] = e, float(np.sum(e) * (k[1] - k[0]))
    max_div = float(np.max(np.abs(model.divergence_ccc())))
    t0 = STATIONS[0] * MESH / SPEED
    for station in STATIONS[1:]:
        t_end = station * MESH / SPEED - t0
        while model.time < t_end - 1e-12:
            model.step(min(model.stable_dt(), t_end - model.time))
        k, e = staggered_spectra(model.u_fcc, model.v_cfc, model.w_ccf, h)
        spectra[station], energy[station] = e, float(np.sum(e) * (k[1] - k[0]))
    return DecayResult(n, -1.0 if constant is None else constant, k, spectra, energy, model.steps, max_div)
