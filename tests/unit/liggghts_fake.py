"""A working fake of the LIGGGHTS engine, only for the worker-protocol unit tests.

It answers like :class:`coupler.liggghts.session.LiggghtsSession` (advance, state,
set_fluid_loads) with a ballistic point mass, and can die the way LIGGGHTS dies: it
writes an ``ERROR:`` line to its log and ends the process at once (``os._exit``, as
``MPI_Abort`` does). The real LIGGGHTS is tested in tests/integration.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["FakeLiggghts"]


class FakeLiggghts:
    def __init__(self, log_path: str, screen_path: str, n: int, dt: float, fail_on_start: bool = False) -> None:
        self.log = Path(log_path)
        self.log.write_text("LIGGGHTS (fake)\n")
        Path(screen_path).write_text("")
        if fail_on_start:
            self._die("ERROR: Illegal fix wall/gran command (./src/fix_wall_gran.cpp:99)")
        self.dt = dt
        self.x = np.zeros((n, 3))
        self.v = np.ones((n, 3))
        self.force = np.zeros((n, 3))

    def _die(self, line: str) -> None:
        with self.log.open("a") as handle:
            handle.write(line + "\n")
        os._exit(1)

    def advance(self, n_steps: int) -> float:
        self.v += self.force * self.dt * n_steps
        self.x += self.v * self.dt * n_steps
        return n_steps * self.dt

    def state(self) -> dict[str, np.ndarray]:
        return {"position": self.x.copy(), "velocity": self.v.copy()}

    def set_fluid_loads(self, force: np.ndarray, torque: np.ndarray) -> None:
        self.force = np.asarray(force, dtype=np.float64)

    def command(self, line: str) -> None:
        if line.startswith("bogus"):
            self._die(f"ERROR: Unknown command: {line} (./src/input.cpp:253)")

    def divide(self, a: float, b: float) -> float:
        return a / b

    def sleep(self, seconds: float) -> float:
        """A call that takes ``seconds`` (a hung engine, for the timeout tests)."""
        import time

        time.sleep(seconds)
        return seconds

    def main_module(self) -> str:
        """The child's ``__main__`` file (``python -c``: none)."""
        import sys

        return str(getattr(sys.modules["__main__"], "__file__", "<none>"))
