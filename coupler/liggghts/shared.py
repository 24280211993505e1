"""Per-body arrays shared between the orchestrator and the LIGGGHTS worker (one mmap'd file).

Both processes map the same file (in ``/dev/shm`` where it exists, so in memory) and see
the same ``(N, 3)`` float64 blocks, as the OpenFOAM exchange does with its mmap
(:mod:`coupler.foam.exchange`). The orchestrator writes the loads and reads the motion;
the worker reads the loads and writes the motion with ``data_liggghts_to_of`` straight
into the blocks. Only a short message goes through the socket per coupling step; the
order of the blocks and the calls (the worker answers after it has written) is the
synchronisation.

The creator unlinks the file as soon as the worker has mapped it, so nothing is left
behind if either process dies.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import tempfile
from pathlib import Path

import numpy as np
import numpy.typing as npt

__all__ = ["BLOCKS", "SharedBodies"]

#: The blocks, in file order: loads to LIGGGHTS, then what LIGGGHTS writes (tag order).
#: ``xcm`` centre of mass (m, wrapped), ``vcm`` (m/s), ``angmom`` (kg m2/s),
#: ``ex``/``ey``/``ez`` principal axes (world frame), ``fcm`` total force at the last force
#: evaluation (N): written only when asked.
BLOCKS = ("force", "torque", "xcm", "vcm", "angmom", "ex", "ey", "ez", "fcm")


class SharedBodies:
    """The blocks of :data:`BLOCKS` for ``n`` bodies over one shared file.

    Parameters
    ----------
    n : int
        Number of bodies.
    path : str or Path, optional
        Map this existing file (the worker's side); None creates a new one.
    """

    def __init__(self, n: int, path: str | Path | None = None) -> None:
        self.n = int(n)
        size = max(1, len(BLOCKS) * max(self.n, 1) * 3 * 8)
        if path is None:
            folder = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
            fd, name = tempfile.mkstemp(prefix="coupler-liggghts-", suffix=".bodies", dir=folder)
            os.ftruncate(fd, size)
            self.path: str | None = name
        else:
            fd = os.open(str(path), os.O_RDWR)
            self.path = str(path)
        try:
            self._map = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        rows = max(self.n, 1)
        whole = np.frombuffer(self._map, dtype=np.float64).reshape(len(BLOCKS), rows, 3)
        self.blocks: dict[str, npt.NDArray[np.float64]] = {
            name: whole[k, : self.n] for k, name in enumerate(BLOCKS)
        }

    def __getitem__(self, name: str) -> npt.NDArray[np.float64]:
        return self.blocks[name]

    def unlink(self) -> None:
        """Remove the file (both mappings stay valid)."""
        if self.path is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            self.path = None

    def close(self) -> None:
        self.blocks = {}
        # a view still held somewhere keeps the mapping until it goes
        with contextlib.suppress(BufferError):
            self._map.close()
