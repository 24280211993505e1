"""Helpers of an OpenFOAM case folder: its mesh, its time folders, its solver log.

``prepare_mesh`` builds the mesh of a written case (blockMesh, plus topoSet + subsetMesh for a
fixed bed cut out of a fluid-only mesh); ``time_folders`` lists the written times;
``count_time_steps`` counts a solver log's steps. Every run, the OpenFOAM-only ones included,
goes through the one loop (:mod:`coupler.simulation`) with
:class:`coupler.foam.participant.FoamParticipant`.
"""

from __future__ import annotations

import re
from pathlib import Path

from coupler.foam.case_writer import FoamCase
from coupler.foam.runner import run_foam_program

__all__ = ["count_time_steps", "prepare_mesh", "time_folders"]

_TIME_LINE = re.compile(rb"^Time = ", re.MULTILINE)


def prepare_mesh(foam_case: FoamCase, timeout: float | None = None) -> None:
    """Build the mesh of a written case: ``blockMesh`` (then topoSet + subsetMesh for a fixed bed)."""
    for program, args in foam_case.mesh_steps:
        run_foam_program(program, foam_case.path, args, timeout=timeout)


def count_time_steps(log: str | Path) -> int:
    """Number of time steps a solver log reports (lines starting ``Time = ``)."""
    return len(_TIME_LINE.findall(Path(log).read_bytes()))


def time_folders(case_dir: str | Path) -> list[tuple[float, Path]]:
    """Written time folders of a (serial or reconstructed) case, ascending: (time s, folder)."""
    out = []
    for p in Path(case_dir).iterdir():
        if not p.is_dir():
            continue
        try:
            t = float(p.name)
        except ValueError:
            continue
        out.append((t, p))
    return sorted(out)
