"""Compile the native DEM's kernels in a second process while the run compiles the fluid's.

On a fresh machine numba compiles every kernel at its first call, one after the other, on one
core: a coupled native run of the flume spends about 180 s compiling before its steps reach full
speed (measured with numba's compile events at load 2: about 90 s for the DEM's kernels -- the
neighbour lists, the contact forces and the step -- and about 90 s for the fluid's and the solid
map's). The kernels are cached on disk (``cache=True``), and a process that calls a kernel whose
cache entry exists loads it instead of compiling it. So, when the DEM's cache is cold and a
second core is free, :func:`start` launches ``python -m coupler.native.warmup`` on a copy of the
case: it builds the native DEM participant and the solid map, and takes a few steps with zero
fluid loads, the same calls and argument types as the coupled loop
(:class:`coupler.coupling.step.CoupledStep`), which fills their cache entries. Meanwhile the run
builds its fluid, whose kernels the warm-up never touches; when the run reaches its solid map and
its first DEM step, their kernels are already on disk.

The warm-up changes nothing the run computes: it writes only numba's cache (the same files the
run would write), its output goes nowhere, and the run stops it (:meth:`Warmup.stop`) when it
ends, however it ends.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Warmup", "start", "dem_cache_is_cold"]

#: DEM steps the warm-up takes: enough to reach every kernel of the step (list rebuild included).
WARM_STEPS = 3


def dem_cache_is_cold() -> bool:
    """True when the DEM step kernel has no entry in numba's on-disk cache yet."""
    from coupler.native.dem import step_kernels

    try:
        index = Path(step_kernels.advance._cache._cache_file._index_path)
    except AttributeError:  # numba's cache layout changed: assume warm, start nothing
        return False
    return not index.is_file()


class Warmup:
    """The warm-up process; :meth:`stop` ends it (and removes its copy of the case)."""

    def __init__(self, process: subprocess.Popen, case_file: Path) -> None:
        self.process = process
        self.case_file = case_file

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
        self.case_file.unlink(missing_ok=True)


def start(case: Any) -> Warmup | None:
    """Start the DEM warm-up for a coupled native run of ``case``, or return None when it would
    not help: no fluid or no native DEM, one core only, the DEM's cache already warm, or
    ``COUPLER_NO_WARMUP`` set."""
    if os.environ.get("COUPLER_NO_WARMUP"):
        return None
    if not (case.has_fluid and case.has_grains and case.coupling.dem_engine == "native"):
        return None
    if (os.cpu_count() or 1) < 2 or not dem_cache_is_cold():
        return None
    handle, name = tempfile.mkstemp(prefix="coupler-warmup-", suffix=".pickle")
    with os.fdopen(handle, "wb") as file:
        pickle.dump(case, file)
    process = subprocess.Popen([sys.executable, "-m", "coupler.native.warmup", name], stdin=subprocess.DEVNULL,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    return Warmup(process, Path(name))


class _SolidSink:
    """The fluid side of :class:`coupler.coupling.step.CoupledStep`'s set-up for the warm-up: the
    case's staggered lattices (no fluid model is built), and the solid fields written nowhere."""

    def __init__(self, case: Any) -> None:
        from coupler.coupling.solid_map import native_lattices
        from coupler.native.grid import Grid

        grid = Grid.from_case(case)
        self._lattices = native_lattices(grid.lower, grid.shape, grid.spacing, grid.periodic)

    def lattices(self) -> dict[str, Any]:
        return dict(self._lattices)

    def write(self, name: str, values: Any) -> None:
        pass


def _warm(case: Any) -> None:
    """In the order that keeps ahead of the run: the DEM model (the run's preflight builds it too),
    the solid map (while the run builds its fluid), then the DEM step (while the run compiles the
    fluid's step), each through the calls the coupled loop makes, with zero fluid loads."""
    from coupler.coupling.step import CoupledStep
    from coupler.native.participants import NativeDem

    dem = NativeDem()
    dem.initialize(case)
    coupling = CoupledStep(case, _SolidSink(case), dem, force_model=case.coupling.force_model,
                           reset=case.coupling.reset)
    force = np.zeros((dem.n_bodies, 3))
    for _ in range(WARM_STEPS):
        dem.write("fluid_force", force)
        dem.write("fluid_torque", force)
        dem.advance(dem.substep_dt())
        coupling._read_bodies()
        coupling.map.update(coupling.sphere_position, coupling.active)
        coupling._write_solid()


def _die_with_parent() -> None:
    """Linux: the kernel kills this process when the run that started it dies (kill -9 included)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() == 1:  # the run died before the line above ran
        sys.exit(0)


def main(argv: list[str] | None = None) -> int:
    _die_with_parent()
    args = sys.argv[1:] if argv is None else argv
    with open(args[0], "rb") as file:
        case = pickle.load(file)
    _warm(case)
    return 0


if __name__ == "__main__":
    sys.exit(main())
