"""Native LES against Comte-Bellot & Corrsin (1971) decaying isotropic turbulence, 32^3 and 64^3 (issue 15 item 3).

The convergence study behind the bounds of ``tests/validation/test_fluid_isotropic_decay.py``:
the periodic cube of side 11 M from station t U0/M = 42 to 98 and 171 (``tests/isotropic_decay.py``)
at 32^3 and 64^3, second-order central advection with C_s = 0.17 (Lilly), C_s x 2 and / 2, no
model, and the van Leer (``tvd``) advection the shipped flume cases use with their C_s = 0.1 and
with 0.17. Prints, per run, the resolved energy over the measured one in the same band (shells
2 .. n/2) and E_sim / E_CBC at the table's wavenumbers up to the cut-off; the load average before
and after. Last lines ``RESULT les_cbc_energy_98_<n>=<ratio>`` and ``..._171_<n>`` for C_s = 0.17,
central. About 2 minutes on two cores.

    python benchmarks/fluid_isotropic_decay.py
    python benchmarks/fluid_isotropic_decay.py --sizes 32 --seeds 1971 1 2
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import isotropic_decay as decay  # noqa: E402

#: (label, advection, C_s or None)
VARIANTS = (
    ("central C_s 0.17", "central", 0.17),
    ("central C_s 0.34 (x2)", "central", 0.34),
    ("central C_s 0.085 (/2)", "central", 0.085),
    ("central no model", "central", None),
    ("tvd C_s 0.1 (cases)", "tvd", 0.1),
    ("tvd C_s 0.17", "tvd", 0.17),
)


def ratios(result: decay.DecayResult, station: float) -> tuple[float, np.ndarray, np.ndarray]:
    k0 = result.k[0]
    energy = float(np.sum(result.spectra[station][1:]) * k0)
    measured = decay.cbc_resolved_energy(station, result.k[-1] + 0.5 * k0, 1.5 * k0)
    kd, ed = decay.cbc_spectrum(station)
    sel = (kd >= 0.4e2) & (kd <= result.k[-1])
    sim = np.exp(np.interp(np.log(kd[sel]), np.log(result.k), np.log(result.spectra[station])))
    return energy / measured, kd[sel] / 100.0, sim / ed[sel]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[32, 64])
    parser.add_argument("--seeds", type=int, nargs="*", default=[1971])
    args = parser.parse_args()
    print(f"fluid_isotropic_decay: load {os.getloadavg()}")
    results = {}
    print("| n | run | seed | steps | wall s | energy 98 | energy 171 | E/E_CBC at 98 (k cm^-1) | E/E_CBC at 171 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        for label, advection, constant in VARIANTS:
            for seed in args.seeds:
                start = time.perf_counter()
                result = decay.run_decay(n, constant, advection=advection, seed=seed)
                wall = time.perf_counter() - start
                e98, k, s98 = ratios(result, 98.0)
                e171, _, s171 = ratios(result, 171.0)
                results[(n, label, seed)] = (e98, e171)
                spectrum98 = " ".join(f"{kk:g}:{r:.2f}" for kk, r in zip(k, s98, strict=True))
                spectrum171 = " ".join(f"{kk:g}:{r:.2f}" for kk, r in zip(k, s171, strict=True))
                print(f"| {n} | {label} | {seed} | {result.steps} | {wall:.1f} | {e98:.3f} | {e171:.3f} | "
                      f"{spectrum98} | {spectrum171} |")
    print(f"load after: {os.getloadavg()}")
    for n in args.sizes:
        e98, e171 = results[(n, VARIANTS[0][0], args.seeds[0])]
        print(f"RESULT les_cbc_energy_98_{n}={e98:.3f}")
        print(f"RESULT les_cbc_energy_171_{n}={e171:.3f}")


if __name__ == "__main__":
    main()
