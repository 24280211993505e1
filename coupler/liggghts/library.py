"""ctypes driver of the LIGGGHTS 3.8 shared library (``libliggghts.so.3``), in process.

This is the thin layer over LIGGGHTS's C library interface. It is meant to run inside
the worker process of :mod:`coupler.liggghts.worker`: any LIGGGHTS error calls
``MPI_Abort`` and ends the process that loaded the library, so the orchestrator never
loads it itself.

What it does, and the facts of LIGGGHTS 3.8 it relies on (measured on Debian's build):

* open with ``lammps_open_no_mpi`` (one rank) or, under ``mpirun``, ``lammps_open`` on
  ``MPI_COMM_WORLD`` (every rank builds the same instance and makes the same calls, see
  :func:`coupler.liggghts.worker.serve_ranks`), with ``-log FILE -screen FILE`` (``-screen none``
  segfaults); the library is loaded with ``RTLD_GLOBAL``;
* per-body state through the CFD coupling interface (``fix couple/cfd couple_every 0
  mpi`` + ``fix couple/cfd/force``): ``data_liggghts_to_of`` (a C++ symbol, called by
  its mangled name) fills tag-ordered arrays of ``xcm``, ``vcm``, ``angmom``,
  ``masstotal``, ``inertia`` (principal moments) and ``ex_space``/``ey_space``/``ez_space``
  (principal axes in the world frame); the angular velocity and the orientation
  quaternion are not reachable that way and are computed here from them;
* per-body writes through ``data_of_to_liggghts(..., "vector-multisphere")`` into any
  vector property of ``fix multisphere`` (``dragforce_cm``, ``hdtorque_cm``, ``xcm``,
  ``vcm``, ``angmom``, ``fcm``), after registering it as a pull property of
  the coupling fix (``FixCfdCoupling::add_pull_property``, again by mangled name, on the
  pointer that ``locate_coupling_fix`` returns);
* the same per-body arrays without copies (:meth:`LiggghtsLibrary.body_view`): LIGGGHTS's
  ``Properties::find_property`` (the look-up the coupling interface itself makes, called by its
  mangled name on an instance built here) returns the address of a ``fix multisphere`` per-body
  container (a ``double**`` whose rows are one contiguous block, in local body order), of
  ``nbody`` and ``nbody_all`` and of the body tags ``id_multisphere``. Each coupling-interface
  call instead zeroes a reduction buffer of at least 10,000 doubles and runs an
  ``MPI_Allreduce`` (40-50 us for 1000 bodies); the views are used only while every body is
  local and in tag order (one process, tags 1..N in order) and are fetched again after any
  command (a ``run`` may reallocate or reorder the containers);
* stepping with ``run N pre no post no`` (about 0.8 ms per step for 1000 clumps
  against 5.5 ms for a plain ``run N``).

A fluid force written with :meth:`LiggghtsLibrary.set_fluid_loads` (with ``dt``) acts
from the current step on: the first half kick of LIGGGHTS's velocity Verlet step uses
the body force stored at the last force evaluation, so the half kick of the change of
the fluid load is added to ``vcm`` and ``angmom`` at once; the step then sees the new
load over its whole length, as a force applied at the start of the step. (The body
torque cannot be written directly: the name ``torque`` resolves to the per-atom array.)
:class:`coupler.liggghts.session.LiggghtsSession` subtracts that pending kick from the
state it reports until the next step, so reads always give the state at the current time.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
from pathlib import Path

import numpy as np
import numpy.typing as npt

from coupler.errors import ExternalCodeError
from coupler.liggghts.exchange_kernels import load_change_kick

__all__ = [
    "LIBRARY_NAME",
    "VIEW_NAMES",
    "LiggghtsLibrary",
    "last_error",
    "omega_from_angular_momentum",
    "quaternion_from_axes",
]

FloatArray = npt.NDArray[np.float64]

#: Soname of the Debian package ``libliggghts3``.
LIBRARY_NAME = "libliggghts.so.3"

_DATA_TO_OF = "_Z19data_liggghts_to_ofPKcS0_PvRS1_S0_"
_DATA_FROM_OF = "_Z19data_of_to_liggghtsPKcS0_PvS1_S0_"
_LOCATE_FIX = "_Z19locate_coupling_fixPv"
_ADD_PULL = "_ZN9LAMMPS_NS14FixCfdCoupling17add_pull_propertyEPKcS2_"
_MAXTAG_MS = "_Z22liggghts_get_maxtag_msPv"
_PROPERTIES_NEW = "_ZN9LAMMPS_NS10PropertiesC1EPNS_6LAMMPSE"
_FIND_PROPERTY = "_ZN9LAMMPS_NS10Properties13find_propertyEPKcS2_RiS3_"
#: Bytes reserved for our own ``LAMMPS_NS::Properties`` object (it holds a vtable pointer,
#: about twenty references of ``Pointers`` and a few fields: under 300 bytes).
_PROPERTIES_BYTES = 1024
#: Per-body vectors of ``fix multisphere`` that :meth:`LiggghtsLibrary.body_view` maps.
VIEW_NAMES = ("xcm", "vcm", "angmom", "ex_space", "ey_space", "ez_space", "fcm", "dragforce_cm", "hdtorque_cm")

_ERROR_RE = re.compile(r"^(ERROR(?: on proc \d+)?:.*)$")


def last_error(*paths: str | Path) -> str | None:
    """LIGGGHTS's own error message from its screen or log file, as one line.

    Parameters
    ----------
    paths : str or Path
        Files to look in, in order; the first that holds an ``ERROR`` line wins.

    Returns
    -------
    str or None
        The last ``ERROR: ...`` line (source location kept) with any continuation
        lines joined, or None if no file has one.
    """
    for path in paths:
        try:
            lines = Path(path).read_text(errors="replace").splitlines()
        except OSError:
            continue
        for k in range(len(lines) - 1, -1, -1):
            match = _ERROR_RE.match(lines[k].strip())
            if match:
                text = [match.group(1)]
                # multi-line messages continue with indented lines
                for extra in lines[k + 1 : k + 8]:
                    if extra.startswith(("   ", " (")):
                        text.append(extra.strip())
                    else:
                        break
                # the message printed just before "This error is fatal" names the cause
                if "This error is fatal" in text[0] or "This is fatal" in text[0]:
                    for prev in reversed(lines[max(0, k - 3) : k]):
                        if prev.strip():
                            text.insert(0, prev.strip())
                            break
                return " ".join(" ".join(text).split())
    return None


def omega_from_angular_momentum(
    angmom: FloatArray, ex: FloatArray, ey: FloatArray, ez: FloatArray, inertia: FloatArray
) -> FloatArray:
    """World angular velocity (rad/s) of bodies from angular momentum and principal frame.

    Parameters
    ----------
    angmom : (N, 3) array
        Angular momentum in the world frame (kg m2/s).
    ex, ey, ez : (N, 3) arrays
        Principal axes in the world frame (unit vectors).
    inertia : (N, 3) array
        Principal moments (kg m2) along ex, ey, ez.

    Notes
    -----
    omega = sum_k (L . e_k / I_k) e_k, the inverse of L = R I* R^T omega with the body
    inertia I* diagonal (thesis Eq. (A.3.148) frame); LIGGGHTS's own
    ``angmom_to_omega``. A zero moment gives a zero component.
    """
    omega = np.zeros_like(angmom)
    for axis, moment in zip((ex, ey, ez), inertia.T, strict=True):
        projection = np.einsum("ij,ij->i", angmom, axis)
        safe = np.where(moment > 0.0, moment, 1.0)
        omega += np.where(moment > 0.0, projection / safe, 0.0)[:, None] * axis
    return omega


def quaternion_from_axes(ex: FloatArray, ey: FloatArray, ez: FloatArray) -> FloatArray:
    """Unit quaternions (scalar first, body to world) of rotation matrices [ex ey ez].

    Parameters
    ----------
    ex, ey, ez : (N, 3) arrays
        Columns of the body-to-world rotation matrix (the body axes in the world frame).

    Returns
    -------
    (N, 4) array
        q = (w, x, y, z) with w >= 0 (q and -q are the same rotation).

    Notes
    -----
    Shepperd's method: the largest of 1 + tr R, 1 + 2 R_kk - tr R picks the stable branch.
    """
    r = np.stack([ex, ey, ez], axis=2)  # (N, 3, 3), columns are the axes
    t = np.trace(r, axis1=1, axis2=2)
    branch = np.argmax(np.stack([t, r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]], axis=1), axis=1)
    q = np.zeros((r.shape[0], 4))
    # each branch divides by its own largest component, s = 4 |q_k|
    for k in range(4):
        pick = branch == k
        m = r[pick]
        tk = t[pick]
        if not pick.any():
            continue
        if k == 0:
            s = 2.0 * np.sqrt(1.0 + tk)
            q[pick] = np.stack([0.25 * s, (m[:, 2, 1] - m[:, 1, 2]) / s, (m[:, 0, 2] - m[:, 2, 0]) / s,
                                (m[:, 1, 0] - m[:, 0, 1]) / s], axis=1)
        elif k == 1:
            s = 2.0 * np.sqrt(1.0 + 2.0 * m[:, 0, 0] - tk)
            q[pick] = np.stack([(m[:, 2, 1] - m[:, 1, 2]) / s, 0.25 * s, (m[:, 0, 1] + m[:, 1, 0]) / s,
                                (m[:, 0, 2] + m[:, 2, 0]) / s], axis=1)
        elif k == 2:
            s = 2.0 * np.sqrt(1.0 + 2.0 * m[:, 1, 1] - tk)
            q[pick] = np.stack([(m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 0, 1] + m[:, 1, 0]) / s, 0.25 * s,
                                (m[:, 1, 2] + m[:, 2, 1]) / s], axis=1)
        else:
            s = 2.0 * np.sqrt(1.0 + 2.0 * m[:, 2, 2] - tk)
            q[pick] = np.stack([(m[:, 1, 0] - m[:, 0, 1]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s,
                                (m[:, 1, 2] + m[:, 2, 1]) / s, 0.25 * s], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0.0] *= -1.0
    return q


class LiggghtsLibrary:
    """One LIGGGHTS instance in this process: serial, or this rank's part of an MPI run.

    On ranks (Open MPI's ``OMPI_COMM_WORLD_SIZE`` > 1) every read of per-body or per-atom data is
    LIGGGHTS's sum over the ranks (each rank adds what it owns), so every rank gets the whole
    array; every write passes rank 0's values and zeros on the others (LIGGGHTS sums those too);
    the fluid loads go to the spheres (:meth:`atom_weights`); contacts are gathered on rank 0.

    Parameters
    ----------
    log_path, screen_path : str or Path
        LIGGGHTS's log file and the file its screen output goes to.
    library : str
        Shared library to load (default :data:`LIBRARY_NAME`).
    periodic_lengths : (3,) floats
        Box length (m) of each periodic axis, 0 for the others (used by :meth:`atom_weights`).

    Notes
    -----
    Any LIGGGHTS error aborts this process (``MPI_Abort``); run it in
    :class:`coupler.liggghts.worker.LiggghtsWorker`, which survives that and reports
    :func:`last_error`.
    """

    def __init__(self, log_path: str | Path, screen_path: str | Path, library: str = LIBRARY_NAME,
                 periodic_lengths: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        #: Box length (m) of each periodic axis, 0 for the others (the per-atom load split).
        self.periodic_lengths = np.asarray(periodic_lengths, dtype=np.float64)
        # under mpirun (Open MPI's environment): open on MPI_COMM_WORLD of all ranks
        self.mpi = None
        self.rank, self.size = 0, 1
        if int(os.environ.get("OMPI_COMM_WORLD_SIZE", "1")) > 1:
            from coupler.liggghts.mpi import Mpi

            self.mpi = Mpi()
            self.rank, self.size = self.mpi.rank, self.mpi.size
        try:
            self._lib = ctypes.CDLL(library, mode=ctypes.RTLD_GLOBAL)
        except OSError as exc:
            raise ExternalCodeError(
                f"LIGGGHTS: cannot load {library} ({exc}); install the Debian packages liggghts libliggghts-dev"
            ) from None
        lib = self._lib
        lib.lammps_open_no_mpi.argtypes = [
            ctypes.c_int,
            ctypes.POINTER(ctypes.c_char_p),
            ctypes.POINTER(ctypes.c_void_p),
        ]
        lib.lammps_open_no_mpi.restype = None
        lib.lammps_open.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_char_p), ctypes.c_void_p,
                                    ctypes.POINTER(ctypes.c_void_p)]
        lib.lammps_open.restype = None
        lib.lammps_command.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
        lib.lammps_command.restype = ctypes.c_char_p
        lib.lammps_file.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
        lib.lammps_file.restype = None
        lib.lammps_close.argtypes = [ctypes.c_void_p]
        lib.lammps_close.restype = None
        lib.lammps_extract_compute.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_int]
        lib.lammps_extract_compute.restype = ctypes.c_void_p
        lib.lammps_get_natoms.argtypes = [ctypes.c_void_p]
        lib.lammps_get_natoms.restype = ctypes.c_int
        self._to_of = getattr(lib, _DATA_TO_OF)
        self._to_of.argtypes = [
            ctypes.c_char_p,
            ctypes.c_char_p,
            ctypes.c_void_p,
            ctypes.POINTER(ctypes.c_void_p),
            ctypes.c_char_p,
        ]
        self._to_of.restype = None
        self._from_of = getattr(lib, _DATA_FROM_OF)
        self._from_of.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_char_p]
        self._from_of.restype = None
        self._locate = getattr(lib, _LOCATE_FIX)
        self._locate.argtypes = [ctypes.c_void_p]
        self._locate.restype = ctypes.c_void_p
        self._add_pull = getattr(lib, _ADD_PULL)
        self._add_pull.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_char_p]
        self._add_pull.restype = None
        self._maxtag_ms = getattr(lib, _MAXTAG_MS)
        self._maxtag_ms.argtypes = [ctypes.c_void_p]
        self._maxtag_ms.restype = ctypes.c_int
        self._find_property = None
        self._properties = None
        with contextlib.suppress(AttributeError):  # the views need both symbols
            construct = getattr(lib, _PROPERTIES_NEW)
            self._find_property = getattr(lib, _FIND_PROPERTY)
            construct.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
            construct.restype = None
            self._find_property.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_char_p,
                                            ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)]
            self._find_property.restype = ctypes.c_void_p
            self._construct_properties = construct

        self.log_path = str(log_path)
        self.screen_path = str(screen_path)
        args = [b"liggghts", b"-log", self.log_path.encode(), b"-screen", self.screen_path.encode()]
        argv = (ctypes.c_char_p * len(args))(*args)
        self._handle = ctypes.c_void_p()
        if self.mpi is not None:
            lib.lammps_open(len(args), argv, self.mpi.comm, ctypes.byref(self._handle))
        else:
            lib.lammps_open_no_mpi(len(args), argv, ctypes.byref(self._handle))
        if not self._handle.value:
            raise ExternalCodeError(f"LIGGGHTS: lammps_open failed (log: {self.log_path})")
        self._weights: tuple[npt.NDArray[np.int64], FloatArray, float] | None = None
        self._registered: dict[str, bytes] = {}
        self._row_cache: dict[int, ctypes.c_void_p] = {}
        self._row_keep: dict[int, object] = {}
        self._constants: tuple[FloatArray, FloatArray] | None = None
        self._fluid_force: FloatArray | None = None
        self._fluid_torque: FloatArray | None = None
        # direct views of the per-body arrays: None = not checked since the last command
        self._views: dict[str, FloatArray] | None = None
        self._views_ok = False
        self._n_bodies: int | None = None
        self._view_cache: dict[str, FloatArray] = {}
        # what the light check after a run compares: (n, address of the tags, of nbody, of
        # nbody_all, view of the tags); None: the full check next
        self._anchors: tuple[int, int, int, int, npt.NDArray[np.int32]] | None = None
        self._tags_in_order: npt.NDArray[np.int32] | None = None
        self._len = (ctypes.c_int(), ctypes.c_int())
        self._use_views = True
        # on several MPI ranks (mpirun's environment) the coupling interface is collective:
        # every rank must make the same calls, so no rank takes the views
        self._one_rank = self.mpi is None and self.size <= 1

    # ------------------------------------------------------------------ commands
    def command(self, line: str) -> None:
        """Execute one LIGGGHTS command (an error aborts the process)."""
        self._views = None
        self._n_bodies = None
        self._view_cache = {}  # any command may delete or rebuild the fix: the full check next
        self._anchors = None
        self._lib.lammps_command(self._handle, line.encode())

    def commands(self, text: str) -> None:
        """Execute each non-empty, non-comment line of ``text``."""
        for raw in text.splitlines():
            line = raw.split("#", 1)[0].strip()
            if line:
                self.command(line)

    def file(self, path: str | Path) -> None:
        """Execute an input script file."""
        self._views = None
        self._n_bodies = None
        self._lib.lammps_file(self._handle, str(path).encode())

    def run(self, n_steps: int, setup: bool = False) -> None:
        """Advance ``n_steps`` DEM steps; ``setup`` for the first run (full ``run N``)."""
        if n_steps < 1:
            return
        # a run keeps the fix: the views' addresses hold unless bodies came or went (the light
        # check of views_in_use)
        self._views = None
        self._n_bodies = None
        line = f"run {int(n_steps)}" if setup else f"run {int(n_steps)} pre no post no"
        self._lib.lammps_command(self._handle, line.encode())

    @property
    def n_atoms(self) -> int:
        """Number of spheres."""
        return int(self._lib.lammps_get_natoms(self._handle))

    @property
    def n_bodies(self) -> int:
        """Number of multisphere bodies (the largest body tag; asked once after each command:
        LIGGGHTS's ``liggghts_get_maxtag_ms`` costs about 10 us)."""
        if self._n_bodies is None:
            self._n_bodies = int(self._maxtag_ms(self._handle))
        return self._n_bodies

    @property
    def use_views(self) -> bool:
        """False: never use :meth:`body_view` (the coupling interface's copies only; the tests
        compare both ways)."""
        return self._use_views

    @use_views.setter
    def use_views(self, on: bool) -> None:
        self._use_views = bool(on)
        self._views = None

    # ------------------------------------------------------------------ per-body data
    def _property(self, name: str, kind: bytes) -> tuple[int, int, int]:
        """``Properties::find_property``: (address, len1, len2); address 0 if not found."""
        if self._properties is None:
            self._properties = ctypes.create_string_buffer(_PROPERTIES_BYTES)
            self._construct_properties(self._properties, self._handle)
        len1, len2 = self._len
        len1.value = len2.value = -1
        address = self._find_property(self._properties, name.encode(), kind, ctypes.byref(len1),
                                      ctypes.byref(len2))
        return int(address or 0), len1.value, len2.value

    def views_in_use(self) -> bool:
        """Whether :meth:`body_view` gives views now (checked once after each command).

        False when the symbols are missing, :attr:`use_views` is off, the process is one of
        several MPI ranks (the copies are collective calls, which every rank must make), or the
        bodies are not all local and in tag order
        (``nbody == nbody_all ==`` the largest tag, tags 1..N in local order); then the coupling
        interface's copies are the way.
        """
        if self._views is not None:
            return self._views_ok
        self._views = {}
        self._views_ok = False
        if not (self.use_views and self._one_rank) or self._find_property is None or not self._handle.value:
            return False
        scalar = b"scalar-multisphere"
        if self._anchors is not None:
            # after a run (same fix): one look-up. A body added moves the largest tag (and may
            # reallocate the containers), one removed lowers nbody or breaks the tag order;
            # with neither, LIGGGHTS has not touched the containers' memory in serial
            address, len1, _ = self._property("id_multisphere", scalar)
            n, id_address, nbody_address, nbody_all_address, tags = self._anchors
            if (address == id_address and len1 == n and ctypes.c_int.from_address(nbody_address).value == n
                    and ctypes.c_int.from_address(nbody_all_address).value == n
                    and np.array_equal(tags, self._tags_in_order)):
                self._n_bodies = n
                self._views = dict(self._view_cache)
                self._views_ok = True
                return True
            self._anchors = None
            self._view_cache = {}
        counts, addresses = [], []
        for name in ("nbody", "nbody_all"):
            address, _, _ = self._property(name, scalar)
            if not address:
                return False
            counts.append(ctypes.c_int.from_address(address).value)
            addresses.append(address)
        n = self.n_bodies
        if counts != [n, n] or n < 1:
            return False
        address, len1, len2 = self._property("id_multisphere", scalar)
        if not address or len1 != n or len2 != 1:
            return False
        tags = np.ctypeslib.as_array(ctypes.cast(address, ctypes.POINTER(ctypes.c_int)), shape=(n,))
        if self._tags_in_order is None or len(self._tags_in_order) != n:
            self._tags_in_order = np.arange(1, n + 1, dtype=tags.dtype)
        if not np.array_equal(tags, self._tags_in_order):
            return False
        self._anchors = (n, address, addresses[0], addresses[1], tags)
        self._views_ok = True
        return True

    def body_view(self, name: str) -> FloatArray | None:
        """A view (no copy) of the per-body vector ``name`` of ``fix multisphere`` (one of
        :data:`VIEW_NAMES`), (N, 3) in tag order, or None where it cannot be trusted
        (:meth:`views_in_use`).

        Valid until the next command (a ``run`` may reallocate or reorder the containers):
        never keep it. After a ``run`` that added and removed no body (the largest tag, the
        body count and the tag order unchanged, the tags' block where it was) the views of
        the run before are kept: in serial LIGGGHTS 3.8 reallocates the per-body containers
        only when it adds a body (``Multisphere::add_body``); any other command drops them.
        """
        if not self.views_in_use():
            return None
        assert self._views is not None
        view = self._views.get(name)
        if view is not None:
            return view
        if name not in VIEW_NAMES:
            return None
        n = self.n_bodies
        address, len1, len2 = self._property(name, b"vector-multisphere")
        if not address or len1 != n or len2 != 3:
            return None
        first = ctypes.c_void_p.from_address(address).value
        if not first:
            return None
        view = np.ctypeslib.as_array(ctypes.cast(first, ctypes.POINTER(ctypes.c_double)), shape=(n, 3))
        self._view_cache[name] = view
        self._views[name] = view
        return view

    def _push(self, name: str, width: int, n: int) -> FloatArray:
        view = self.body_view(name) if width == 3 else None
        if view is not None and len(view) == n:
            return view.copy()
        buffer = np.zeros((max(n, 1), width))
        rows = (ctypes.POINTER(ctypes.c_double) * 1)(buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        pointer = ctypes.c_void_p(ctypes.addressof(rows))
        kind = b"vector-multisphere" if width == 3 else b"scalar-multisphere"
        self._to_of(name.encode(), kind, self._handle, ctypes.byref(pointer), b"double")
        return buffer[:n]

    def _rows(self, array: FloatArray) -> ctypes.c_void_p:
        """The ``double**`` (one row pointer) that the coupling interface takes for ``array``'s data.

        Kept per data address: the blocks of shared memory and the library's own buffers are
        handed over every coupling step, and building the ctypes objects anew cost several
        microseconds a call."""
        address = array.ctypes.data
        pointer = self._row_cache.get(address)
        if pointer is None:
            if len(self._row_cache) > 64:  # temporaries of earlier calls
                self._row_cache.clear()
                self._row_keep.clear()
            rows = (ctypes.POINTER(ctypes.c_double) * 1)(ctypes.cast(address, ctypes.POINTER(ctypes.c_double)))
            pointer = ctypes.c_void_p(ctypes.addressof(rows))
            self._row_cache[address] = pointer
            self._row_keep[address] = rows
        return pointer

    def _pull(self, name: str, values: npt.ArrayLike, kind: str = "vector-multisphere") -> None:
        data = np.ascontiguousarray(values, dtype=np.float64)
        if data.ndim != 2 or data.shape[1] != 3:
            raise ValueError(f"{name}: expected an (N, 3) array, got shape {data.shape}")
        view = self.body_view(name) if kind == "vector-multisphere" else None
        if view is not None and data.shape == view.shape:
            np.copyto(view, data)
            return
        if self.rank != 0:
            # LIGGGHTS sums the array over the ranks (MPI_Allreduce): rank 0's values only
            data = np.zeros_like(data)
        if name not in self._registered:
            fix = self._locate(self._handle)
            if not fix:
                raise ExternalCodeError("LIGGGHTS: no fix couple/cfd defined (needed for per-body writes)")
            self._add_pull(fix, name.encode(), kind.encode())
            self._registered[name] = name.encode()
        self._from_of(self._registered[name], kind.encode(), self._handle, self._rows(data), b"double")

    def atom_body(self) -> npt.NDArray[np.int64]:
        """Body tag (1-based) of every sphere, in atom-tag order (-1: a sphere of no body)."""
        n = self.n_atoms
        buffer = np.zeros((max(n, 1), 1), dtype=np.int32)
        rows = (ctypes.POINTER(ctypes.c_int) * 1)(buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
        pointer = ctypes.c_void_p(ctypes.addressof(rows))
        self._to_of(b"body", b"scalar-atom", self._handle, ctypes.byref(pointer), b"int")
        return buffer[:n, 0].astype(np.int64)

    def compute_scalar(self, compute: str) -> float:
        """The global scalar of a compute (evaluated now if it was not this step)."""
        pointer = self._lib.lammps_extract_compute(self._handle, compute.encode(), 0, 0)
        if not pointer:
            raise ExternalCodeError(f"LIGGGHTS: no global scalar from compute '{compute}'")
        return float(ctypes.cast(pointer, ctypes.POINTER(ctypes.c_double))[0])

    def contacts(self) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
        """Sphere-sphere contacts of the last force evaluation (needs ``write_input(contacts=True)``).

        Returns
        -------
        atoms : (M, 2) int array
            Atom tags of the two spheres.
        force : (M, 3) array
            Force on the first sphere (N).
        point : (M, 3) array
            Contact point (m).
        """
        mean = self.compute_scalar("contacts_mean")
        count = int(round(self.compute_scalar("contacts_sum") / mean)) if mean > 0.0 else 0
        if count == 0:
            return np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3))
        if self.size > 1:
            return self._contacts_of_all_ranks(count)
        pointer = self._lib.lammps_extract_compute(self._handle, b"contacts", 2, 2)
        rows = ctypes.cast(pointer, ctypes.POINTER(ctypes.POINTER(ctypes.c_double)))
        # the rows of a LAMMPS local array are one contiguous block of 15 columns
        table = np.ctypeslib.as_array(rows[0], shape=(count, 15)).copy()
        return table[:, 6:8].astype(np.int64), table[:, 9:12], table[:, 12:15]

    def _contacts_of_all_ranks(self, count: int) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
        """:meth:`contacts` on MPI ranks: each rank lists its own pairs (a pair across a border once,
        on one rank); ``write_dump local`` gathers them on rank 0, the other ranks get none."""
        name = "contacts.local"
        columns = " ".join(f"c_contacts[{k}]" for k in (7, 8, 10, 11, 12, 13, 14, 15))
        fmt = " ".join(["%.17g"] * 8)
        self.command(f'write_dump all local {name} {columns} modify format "{fmt}"')
        if self.rank != 0:
            return np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3))
        lines = Path(name).read_text().splitlines()
        start = next(k for k, line in enumerate(lines) if line.startswith("ITEM: ENTRIES")) + 1
        table = np.array([line.split() for line in lines[start:] if line.strip()], dtype=np.float64).reshape(-1, 8)
        if len(table) != count:
            raise ExternalCodeError(f"LIGGGHTS: {len(table)} contacts gathered from the ranks, {count} counted")
        return table[:, 0:2].astype(np.int64), table[:, 2:5], table[:, 5:8]

    def wall_force(self, k: int) -> FloatArray:
        """Force (N) of the wall fix ``wall<k>`` on every sphere, (n_atoms, 3) in atom-tag order.

        Needs ``write_input(contacts=True)`` (``store_force yes``); zero for spheres off the wall.
        """
        n = self.n_atoms
        buffer = np.zeros((max(n, 1), 3))
        rows = (ctypes.POINTER(ctypes.c_double) * 1)(buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        pointer = ctypes.c_void_p(ctypes.addressof(rows))
        self._to_of(f"force_wall{int(k)}".encode(), b"vector-atom", self._handle, ctypes.byref(pointer), b"double")
        return buffer[:n]

    def atom_position(self) -> FloatArray:
        """Centre (m) of every sphere, (n_atoms, 3) in atom-tag order."""
        n = self.n_atoms
        buffer = np.zeros((max(n, 1), 3))
        rows = (ctypes.POINTER(ctypes.c_double) * 1)(buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        pointer = ctypes.c_void_p(ctypes.addressof(rows))
        self._to_of(b"x", b"vector-atom", self._handle, ctypes.byref(pointer), b"double")
        return buffer[:n]

    def atom_radius(self) -> FloatArray:
        """Radius (m) of every sphere, (n_atoms,) in atom-tag order."""
        n = self.n_atoms
        buffer = np.zeros((max(n, 1), 1))
        rows = (ctypes.POINTER(ctypes.c_double) * 1)(buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        pointer = ctypes.c_void_p(ctypes.addressof(rows))
        self._to_of(b"radius", b"scalar-atom", self._handle, ctypes.byref(pointer), b"double")
        return buffer[:n, 0]

    def body_vector(self, name: str) -> FloatArray:
        """A per-body vector of ``fix multisphere`` in tag order, (N, 3)."""
        return self._push(name, 3, self.n_bodies)

    def body_vector_into(self, name: str, out: FloatArray) -> None:
        """Write a per-body vector of ``fix multisphere`` (tag order) into ``out``, a C-contiguous
        (N, 3) float64 array (e.g. a block of shared memory): no copy."""
        if out.shape != (self.n_bodies, 3) or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f"{name}: out must be a C-contiguous ({self.n_bodies}, 3) float64 array")
        if not len(out):
            return
        view = self.body_view(name)
        if view is not None:
            np.copyto(out, view)
            return
        self._to_of(name.encode(), b"vector-multisphere", self._handle, ctypes.byref(self._rows(out)), b"double")

    def constants(self) -> tuple[FloatArray, FloatArray]:
        """Mass (N,) kg and principal moments (N, 3) kg m2 per body, tag order (read once: rigid
        bodies keep them)."""
        n = self.n_bodies
        if self._constants is None or len(self._constants[0]) != n:
            self._constants = (self._push("masstotal", 1, n)[:, 0], self._push("inertia", 3, n))
        return self._constants

    def state(self) -> dict[str, FloatArray]:
        """Per-body state in tag order (world frame, SI).

        Returns
        -------
        dict
            ``position`` (N, 3) centre of mass (m), ``velocity`` (m/s), ``omega``
            (rad/s), ``angular_momentum`` (kg m2/s), ``quaternion`` (N, 4, scalar first,
            body to world, w >= 0), ``mass`` (N,) kg, ``inertia`` (N, 3) principal
            moments (kg m2), ``axes`` (N, 3, 3) principal axes as columns.
        """
        n = self.n_bodies
        position = self._push("xcm", 3, n)
        velocity = self._push("vcm", 3, n)
        angmom = self._push("angmom", 3, n)
        mass, inertia = self.constants()
        ex = self._push("ex_space", 3, n)
        ey = self._push("ey_space", 3, n)
        ez = self._push("ez_space", 3, n)
        return {
            "position": position,
            "velocity": velocity,
            "angular_momentum": angmom,
            "omega": omega_from_angular_momentum(angmom, ex, ey, ez, inertia),
            "quaternion": quaternion_from_axes(ex, ey, ez),
            "mass": mass.copy(),
            "inertia": inertia.copy(),
            "axes": np.stack([ex, ey, ez], axis=2),
        }

    def motion(self) -> dict[str, FloatArray]:
        """The cheap part of :meth:`state`: position, velocity, angular momentum (tag order)."""
        n = self.n_bodies
        return {
            "position": self._push("xcm", 3, n),
            "velocity": self._push("vcm", 3, n),
            "angular_momentum": self._push("angmom", 3, n),
        }

    def set_motion(
        self,
        position: npt.ArrayLike | None = None,
        velocity: npt.ArrayLike | None = None,
        angular_momentum: npt.ArrayLike | None = None,
    ) -> None:
        """Overwrite centres of mass (m), velocities (m/s), angular momenta (kg m2/s), tag order.

        The spheres follow the body at the next step (LIGGGHTS rebuilds them from the pose).
        """
        if position is not None:
            self._pull("xcm", position)
        if velocity is not None:
            self._pull("vcm", velocity)
        if angular_momentum is not None:
            self._pull("angmom", angular_momentum)

    def set_fluid_loads(
        self,
        force: npt.ArrayLike,
        torque: npt.ArrayLike,
        dt: float | None = None,
        vcm: FloatArray | None = None,
        angmom: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Set the fluid force (N) and torque (N m) on every body, tag order, (N, 3) each.

        Parameters
        ----------
        force, torque : (N, 3) arrays
            The loads; they persist until the next call.
        dt : float, optional
            The DEM step (s). If given, the loads act from the coming step on: the first
            half kick of the next velocity Verlet step uses the force stored at the last
            force evaluation, so the half kick of the change, 0.5 dt dF / m on ``vcm`` and
            0.5 dt dT on ``angmom``, is added now. Without it the new loads enter at the
            next force evaluation (half a step later).
        vcm, angmom : (N, 3) arrays, optional
            LIGGGHTS's current ``vcm`` and ``angmom`` if the caller knows them (saves reading
            them back); they are updated in place with the kick.
        """
        n = self.n_bodies
        force = np.ascontiguousarray(force, dtype=np.float64).reshape(n, 3)
        torque = np.ascontiguousarray(torque, dtype=np.float64).reshape(n, 3)
        if self._fluid_force is None or self._fluid_force.shape != force.shape:
            self._fluid_force = np.zeros((n, 3))
            self._fluid_torque = np.zeros((n, 3))
        assert self._fluid_torque is not None
        if self.size > 1:
            self._pull_atom_loads(force, torque)
        else:
            self._pull("dragforce_cm", force)
            self._pull("hdtorque_cm", torque)
        kick_v = np.zeros((n, 3))
        kick_l = np.zeros((n, 3))
        if dt is None:
            self._fluid_force[...] = force
            self._fluid_torque[...] = torque
            return kick_v, kick_l
        if vcm is None or angmom is None:
            vcm, angmom = self._push("vcm", 3, n), self._push("angmom", 3, n)
        load_change_kick(force, torque, self._fluid_force, self._fluid_torque, self.constants()[0], 0.5 * dt,
                         vcm, angmom, kick_v, kick_l)
        self._pull("vcm", vcm)
        self._pull("angmom", angmom)
        return kick_v, kick_l

    def atom_weights(self) -> tuple[npt.NDArray[np.int64], FloatArray, float]:
        """Split of a body load over the body's spheres: body (0-based, -1 none) and weight of each
        sphere (atom-tag order), and the largest residual of the two conditions below.

        The weights w_i of the spheres of one body solve sum w_i = 1 and sum w_i (x_i - x_cm) = 0
        (least norm, ``numpy.linalg.pinv``): forces w_i F and torques w_i T on the spheres then add
        up to the body force F and torque T in every orientation, since x_i - x_cm turns rigidly
        with the body (LIGGGHTS's body torque is the sum of (x_i - x_cm) x f_i + t_i,
        ``FixMultisphere::calc_force``). Read once: rigid bodies keep them.
        """
        n_atoms = self.n_atoms
        if self._weights is not None and len(self._weights[0]) == n_atoms:
            return self._weights
        body = self.atom_body() - 1
        x = self.atom_position()
        xcm = self.body_vector("xcm")
        weight = np.zeros(n_atoms)
        residual = 0.0
        if self.rank == 0 and n_atoms:
            order = np.argsort(body, kind="stable")
            first = np.searchsorted(body[order], np.arange(len(xcm) + 1))
            for b in range(len(xcm)):
                atoms = order[first[b] : first[b + 1]]
                if not len(atoms):
                    continue
                r = x[atoms] - xcm[b]
                periodic = self.periodic_lengths > 0.0
                if periodic.any():
                    r[:, periodic] -= self.periodic_lengths[periodic] * np.round(r[:, periodic]
                                                                                 / self.periodic_lengths[periodic])
                a = np.vstack([np.ones(len(atoms)), r.T])
                w = np.linalg.pinv(a) @ np.array([1.0, 0.0, 0.0, 0.0])
                weight[atoms] = w
                scale = max(1.0, float(np.abs(r).max()))
                residual = max(residual, float(np.abs(a @ w - [1.0, 0.0, 0.0, 0.0]).max()) / scale)
        self._weights = (body, weight, residual)
        return self._weights

    def _pull_atom_loads(self, force: FloatArray, torque: FloatArray) -> None:
        """Body loads as sphere loads (``fix couple/cfd/force``'s per-atom ``dragforce`` and
        ``hdtorque``), on MPI ranks.

        ``fix multisphere`` keeps its per-body ``dragforce_cm``/``hdtorque_cm`` with the body's
        owner only (``comm_none``): a body that moves to another rank arrives without its load.
        Per-atom properties move with their spheres, so the load stays on the body whichever rank
        owns it; the split is :meth:`atom_weights`.
        """
        body, weight, _ = self.atom_weights()
        if not len(body):
            return
        inside = body >= 0
        f_atom = np.zeros((len(body), 3))
        t_atom = np.zeros((len(body), 3))
        if self.rank == 0:
            f_atom[inside] = weight[inside, None] * force[body[inside]]
            t_atom[inside] = weight[inside, None] * torque[body[inside]]
        self._pull("dragforce", f_atom, kind="vector-atom")
        self._pull("hdtorque", t_atom, kind="vector-atom")

    def close(self) -> None:
        """Close the instance (flushes the log)."""
        self._views = None
        self._view_cache = {}
        self._anchors = None
        if self._handle.value:
            self._lib.lammps_close(self._handle)
            self._handle = ctypes.c_void_p()
