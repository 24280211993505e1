"""The cheap checks :func:`coupler.runner.run_case` makes before the run folder exists.

A refusal here leaves nothing behind, so a corrected case reruns without ``--force``:
the memory estimate, a fixed ``time.dt`` above the stable step the physics allows
(:func:`coupler.checks.check_fixed_dt`), the external programs the chosen engines need, what stock OpenFOAM
cannot run (:func:`coupler.foam.case_writer.check_foam_case`), and the native DEM's
initial state (overlaps beyond 1 % of the smaller radius, grains outside the domain or in
a wall, the DEM step and the step count), which is built once more by the engine itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from coupler.checks import check_fixed_dt, check_memory
from coupler.errors import CaseError, CouplerError, ExternalCodeError

__all__ = ["preflight", "CHECKS", "MAX_DEM_STEPS"]

#: A DEM run of more steps cannot finish (and its step count overflows the kernels' integers).
MAX_DEM_STEPS = 1e12


def _openfoam(case: Any) -> None:
    from coupler.foam import runner

    if not runner.have_openfoam():
        raise ExternalCodeError(
            f"{case.source_path}: coupling.fluid: OpenFOAM is not installed ({runner.FOAM_BASHRC} or interFoam "
            "missing); install it with `coupler setup` or run the native fluid"
        )


def _openfoam_path(out_dir: str | Path) -> None:
    """The run folder's path reaches OpenFOAM's ``controlDict`` (the exchange address): refuse what
    cannot be written there as a plain quoted string (a backslash, a newline, a control character)."""
    from coupler.foam.dictionary import quote

    try:
        quote(str(Path(out_dir).absolute()))
    except CouplerError as exc:
        raise CouplerError(f"--out {str(out_dir)!r}: an OpenFOAM run folder cannot hold a backslash or a control "
                           f"character (its path is written into OpenFOAM's dictionaries): {exc}") from None


def _liggghts(case: Any) -> None:
    import ctypes

    from coupler.liggghts.library import LIBRARY_NAME

    try:
        ctypes.CDLL(LIBRARY_NAME)
    except OSError as exc:
        raise ExternalCodeError(
            f"{case.source_path}: coupling.dem: LIGGGHTS cannot be loaded ({exc}); install the Debian packages "
            "liggghts libliggghts-dev (`coupler setup`) or run the native DEM"
        ) from None


def _native_dem(case: Any) -> None:
    from coupler.native.dem.model import DemModel
    from coupler.native.dem.run import dem_time_step

    model = DemModel.from_case(case)  # refuses overlaps, grains outside the box or in a wall
    dt = dem_time_step(case, model)
    steps = case.time.end / dt if dt > 0 else math.inf
    if not steps <= MAX_DEM_STEPS:
        key = "time.dem_dt" if case.time.dem_dt is not None else "contact.normal_stiffness"
        raise CaseError(
            f"{case.source_path}: {key}: the DEM step {dt:.4g} s (contact duration {model.contact_duration():.4g} s) "
            f"gives {steps:.4g} steps over time.end = {case.time.end:g} s, above {MAX_DEM_STEPS:.0e}; "
            "the run cannot finish (lower the stiffness or time.end)"
        )


#: Engine name -> its check (engines without an entry need none).
CHECKS: dict[str, Callable[[Any], None]] = {"openfoam": _openfoam, "liggghts": _liggghts, "native_dem": _native_dem}


def preflight(case: Any, out_dir: str | Path | None = None) -> None:
    """Run every cheap check of ``case``'s engines (and of the run folder ``out_dir`` they will
    write into); raise the first refusal (one line)."""
    check_memory(case)
    if case.has_fluid:
        check_fixed_dt(case)  # a fixed time.dt above the physics' stable step, on every fluid engine
    if case.has_fluid and case.coupling.fluid_engine == "openfoam":
        from coupler.foam.case_writer import check_foam_case

        check_foam_case(case)  # what the case writer would refuse (pure Python: no OpenFOAM needed to refuse)
        CHECKS["openfoam"](case)
        if out_dir is not None:
            _openfoam_path(out_dir)
    if case.has_grains:
        engine = case.coupling.dem_engine
        CHECKS["native_dem" if engine == "native" else engine](case)
