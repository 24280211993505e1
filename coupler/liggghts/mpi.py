"""The few MPI calls the LIGGGHTS worker's ranks need, through ctypes on Open MPI's ``libmpi.so.40``.

Debian's ``libliggghts.so.3`` links Open MPI (``libmpi.so.40``); the worker loads that same
library, so no mpi4py and no compiled shim are needed. Only Open MPI's handles are known
here (``MPI_COMM_WORLD`` is the address of ``ompi_mpi_comm_world``, ``MPI_BYTE`` that of
``ompi_mpi_byte``, ``MPI_STATUS_IGNORE`` is NULL).

What the ranks exchange (:func:`coupler.liggghts.worker._serve_ranks`): rank 0 broadcasts each
call of the orchestrator to the other ranks (:meth:`Mpi.bcast_bytes`), every rank runs it (the
LIGGGHTS library calls are collective), and rank 0 gathers each rank's outcome
(:meth:`Mpi.gather_bytes`). A rank waiting for the next call polls a non-blocking broadcast
with short sleeps, so that a waiting rank does not spin a core while the fluid solver runs.
"""

from __future__ import annotations

import ctypes
import time

__all__ = ["MPI_LIBRARY", "Mpi"]

#: Open MPI's C library, the one ``libliggghts.so.3`` links.
MPI_LIBRARY = "libmpi.so.40"

#: Longest sleep (s) between two tests of a pending broadcast on a waiting rank.
POLL_SLEEP_MAX = 2.0e-4


class Mpi:
    """MPI_COMM_WORLD of this process: rank, size, byte broadcast and gather.

    Initialises MPI (``MPI_Init``) when it is not yet; LIGGGHTS's ``lammps_open`` then opens on
    the same ``MPI_COMM_WORLD``.
    """

    def __init__(self, library: str = MPI_LIBRARY) -> None:
        self.lib = lib = ctypes.CDLL(library, mode=ctypes.RTLD_GLOBAL)
        flag = ctypes.c_int(0)
        lib.MPI_Initialized(ctypes.byref(flag))
        if not flag.value:
            lib.MPI_Init(None, None)
        #: ``MPI_Comm`` handle (a pointer in Open MPI).
        self.comm = ctypes.c_void_p(ctypes.addressof(ctypes.c_char.in_dll(lib, "ompi_mpi_comm_world")))
        self._byte = ctypes.c_void_p(ctypes.addressof(ctypes.c_char.in_dll(lib, "ompi_mpi_byte")))
        self._long = ctypes.c_void_p(ctypes.addressof(ctypes.c_char.in_dll(lib, "ompi_mpi_long")))
        rank, size = ctypes.c_int(), ctypes.c_int()
        lib.MPI_Comm_rank(self.comm, ctypes.byref(rank))
        lib.MPI_Comm_size(self.comm, ctypes.byref(size))
        self.rank = rank.value
        self.size = size.value
        for name in ("MPI_Bcast", "MPI_Ibcast", "MPI_Test", "MPI_Gather", "MPI_Gatherv", "MPI_Wait"):
            getattr(lib, name).restype = ctypes.c_int

    def _bcast(self, buffer: ctypes.Array, count: int, datatype: ctypes.c_void_p, wait: bool) -> None:
        if not wait:
            self.lib.MPI_Bcast(buffer, ctypes.c_int(count), datatype, ctypes.c_int(0), self.comm)
            return
        # a non-blocking broadcast on every rank (blocking and non-blocking collectives do not match)
        request = ctypes.c_void_p()
        self.lib.MPI_Ibcast(buffer, ctypes.c_int(count), datatype, ctypes.c_int(0), self.comm, ctypes.byref(request))
        if self.rank == 0:
            self.lib.MPI_Wait(ctypes.byref(request), None)
            return
        done = ctypes.c_int(0)
        sleep = 1.0e-6
        while True:
            self.lib.MPI_Test(ctypes.byref(request), ctypes.byref(done), None)
            if done.value:
                return
            time.sleep(sleep)
            sleep = min(2.0 * sleep, POLL_SLEEP_MAX)

    def bcast_bytes(self, data: bytes | None, wait: bool = False) -> bytes:
        """Rank 0's ``data`` on every rank. ``wait``: the other ranks sleep between tests (a long wait)."""
        length = (ctypes.c_long * 1)(len(data) if self.rank == 0 and data is not None else 0)
        self._bcast(length, 1, self._long, wait)
        n = int(length[0])
        buffer = ctypes.create_string_buffer(data if self.rank == 0 and data is not None else b"", max(n, 1))
        if n:
            self._bcast(buffer, n, self._byte, False)
        return buffer.raw[:n]

    def gather_bytes(self, data: bytes) -> list[bytes] | None:
        """Every rank's ``data`` on rank 0 (a list in rank order); None on the other ranks."""
        length = (ctypes.c_int * 1)(len(data))
        lengths = (ctypes.c_int * self.size)()
        self.lib.MPI_Gather(length, ctypes.c_int(1), self._int_type(), lengths, ctypes.c_int(1), self._int_type(),
                            ctypes.c_int(0), self.comm)
        send = ctypes.create_string_buffer(data, max(len(data), 1))
        if self.rank == 0:
            sizes = list(lengths)
            offsets = (ctypes.c_int * self.size)(*[sum(sizes[:k]) for k in range(self.size)])
            receive = ctypes.create_string_buffer(max(sum(sizes), 1))
            self.lib.MPI_Gatherv(send, ctypes.c_int(len(data)), self._byte, receive, lengths, offsets, self._byte,
                                 ctypes.c_int(0), self.comm)
            raw = receive.raw
            return [raw[offsets[k] : offsets[k] + sizes[k]] for k in range(self.size)]
        self.lib.MPI_Gatherv(send, ctypes.c_int(len(data)), self._byte, None, None, None, self._byte,
                             ctypes.c_int(0), self.comm)
        return None

    def _int_type(self) -> ctypes.c_void_p:
        return ctypes.c_void_p(ctypes.addressof(ctypes.c_char.in_dll(self.lib, "ompi_mpi_int")))

    def finalize(self) -> None:
        """``MPI_Finalize`` (once, at the end of the rank)."""
        flag = ctypes.c_int(0)
        self.lib.MPI_Finalized(ctypes.byref(flag))
        if not flag.value:
            self.lib.MPI_Finalize()
