"""The native Smagorinsky LES against decaying isotropic turbulence (Comte-Bellot & Corrsin 1971).

Issue 15 item 3: the size of the sub-grid viscosity checked against a turbulent answer. A 32^3
periodic cube of side 11 M starts from the spectrum of station t U0/M = 42 (random phases,
discretely divergence-free, ``tests/isotropic_decay.py``) and runs to 98 and 171 with the
second-order central momentum advection (an LES without upwind dissipation) and C_s = 0.17
(Lilly's value for isotropic turbulence).

Bounds, from the data and a convergence study (``benchmarks/fluid_isotropic_decay.py``):

- **resolved energy** (shells 2 .. 16, k0 = 2 pi / 11 M) within 20 % of the measured spectrum
  integrated over the same band: 10 % for the data (our allowance, not a figure CBC state: the
  3-D spectra are built from 1-D spectra assuming isotropy, which the grid turbulence meets to a
  few percent) plus 10 % for the grid: 32^3 gives 1.15 and 1.05 of the data at 98
  and 171, 64^3 gives 1.04 and 0.97 (the difference, 0.11 and 0.08, bounds the 32^3 error);
  three seeds move the ratio by under 0.01;
- **spectrum** at the table's wavenumbers 0.4 - 1.5 cm^-1 (inside the 32^3 cut-off 1.8 cm^-1,
  above the lowest shells whose few modes follow the box rather than the cascade) within a
  factor 1.5: 10 % data, up to 0.17 between 32^3 and 64^3 at these points, up to 0.12 between
  seeds, plus the random-phase start (no cascade at t = 42: the spectrum near the cut-off
  overshoots first; 64^3 and 32^3 overshoot by 25-35 % at k = 1 cm^-1).

A doubled C_s leaves 0.66 and 0.64 of the resolved energy and 0.13 of the spectrum at
1.5 cm^-1; a halved C_s leaves 1.63 and 1.59 and 2.9-3.8 there: both fail both bounds
(``benchmarks/fluid_mutations.py`` smagorinsky_x2, smagorinsky_half). The run takes ~70
steps, a few seconds.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import isotropic_decay as decay  # noqa: E402

ENERGY_TOLERANCE = 0.20
SPECTRUM_FACTOR = 1.5
BAND_CM = (0.4, 1.5)


@pytest.fixture(scope="module")
def run() -> decay.DecayResult:
    return decay.run_decay(32, 0.17, advection="central")


def test_initial_field_is_divergence_free_with_the_spectrum_of_station_42(run: decay.DecayResult) -> None:
    assert run.max_divergence < 1e-10
    k0 = run.k[0]
    shells = slice(1, 15)  # shells 2 .. 15 carry the start
    expected = decay.cbc_interpolated(42.0, run.k[shells])
    np.testing.assert_allclose(run.spectra[42.0][shells], expected, rtol=1e-10)
    assert run.spectra[42.0][15] < 1e-20 * expected[-1] / k0


@pytest.mark.parametrize("station", [98.0, 171.0])
def test_resolved_energy_decays_as_measured(run: decay.DecayResult, station: float) -> None:
    k0 = run.k[0]
    simulated = float(np.sum(run.spectra[station][1:]) * k0)
    measured = decay.cbc_resolved_energy(station, run.k[-1] + 0.5 * k0, 1.5 * k0)
    ratio = simulated / measured
    print(f"t U0/M = {station:.0f}: resolved energy {simulated:.4e} m2/s2, CBC {measured:.4e}, ratio {ratio:.3f}")
    assert abs(ratio - 1.0) <= ENERGY_TOLERANCE, ratio


@pytest.mark.parametrize("station", [98.0, 171.0])
def test_spectrum_in_the_resolved_band_follows_the_measured_one(run: decay.DecayResult, station: float) -> None:
    kd, ed = decay.cbc_spectrum(station)
    band = (kd >= BAND_CM[0] * 100.0) & (kd <= BAND_CM[1] * 100.0)
    simulated = np.exp(np.interp(np.log(kd[band]), np.log(run.k), np.log(run.spectra[station])))
    ratio = simulated / ed[band]
    print(f"t U0/M = {station:.0f}: E_sim / E_CBC at k = {kd[band] / 100} cm^-1: {np.round(ratio, 3)}")
    assert np.all(ratio <= SPECTRUM_FACTOR) and np.all(ratio >= 1.0 / SPECTRUM_FACTOR), ratio
