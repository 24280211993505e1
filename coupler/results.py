"""The results contract: ``RUN_DIR/results.h5`` and the VTK series, for every backend.

Layout (documented in the README, checked by the tests)::

    /time                      (T,)        s, strictly increasing frame times
    /bodies/diameter           (N,)        m, equivalent-volume diameter
    /bodies/class              (N,)        int, index into attribute class_names
    /bodies/mass               (N,)        kg
    /bodies/position           (T, N, 3)   m, centre of mass, unwrapped along periodic axes
    /bodies/quaternion         (T, N, 4)   scalar first, body-to-world
    /bodies/velocity           (T, N, 3)   m/s
    /bodies/omega              (T, N, 3)   rad/s, world frame
    /bodies/fluid_force        (T, N, 3)   N
    /bodies/fluid_torque       (T, N, 3)   N m, about the centre of mass
    /bodies/contact_force      (T, N, 3)   N, sum over the body's contacts
    /bodies/exit_time          (N,)        s, NaN while inside; a body that left keeps its last state
                                           (first exit; a recirculated body enters again)
    /exits/body, /exits/time   (E,)        every exit in order: body id, time (s); only in a run
    /exits/position            (E, 3)      with a recirculating feed (grains.feed.recirculate), m
    /contacts/frame_offset     (T + 1,)    contacts of frame t are rows offset[t]:offset[t+1]
    /contacts/body_pair        (M, 2)      int, body ids (-1: a wall or a fixed bed sphere)
    /contacts/force            (M, 3)      N, force on the first body of the pair
    /contacts/point            (M, 3)      m, contact point
    /fluid/time                (F,)        s, snapshot times
    /fluid/x, /fluid/y, /fluid/z           m, cell-centre coordinates
    /fluid/<field>             (F, nx, ny, nz[, 3]) cell-centred snapshots
    attributes: backend, case_toml, coupler_version, created

Crash safety: the file is opened in HDF5's single-writer/multiple-reader (SWMR) mode
and flushed after every frame, so a run killed at any moment leaves a file that opens
and holds every frame flushed before. Every dataset is created before SWMR starts, which
is why the writer is told up front which groups a run has.
"""

from __future__ import annotations

import base64
import datetime as _dt
import functools
import os
import re
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

from coupler.signals import raise_pending

__all__ = [
    "BodiesMeta",
    "FluidMeta",
    "ResultsWriter",
    "ResultsReader",
    "write_spheres_vtp",
    "write_rectilinear_vtr",
    "PvdSeries",
    "BODY_SERIES",
    "abandoned_files",
    "close_open_writers",
    "repair_results",
    "opens_plainly",
    "clear_open_flags",
    "extract_frame",
]

FloatArray = npt.NDArray[np.float64]

#: Per-frame body datasets and their last dimension.
BODY_SERIES = {
    "position": 3,
    "quaternion": 4,
    "velocity": 3,
    "omega": 3,
    "fluid_force": 3,
    "fluid_torque": 3,
    "contact_force": 3,
}
VECTOR_FIELDS = ("velocity", "vorticity")
#: Writers whose file is open: closed by :func:`close_open_writers` when a run stops on an error or a signal.
_OPEN_WRITERS: weakref.WeakSet[ResultsWriter] = weakref.WeakSet()
#: h5py files that a failed write (a full disk) left unclosable: kept referenced and never closed,
#: since HDF5 would try to write its metadata again (messages on stderr, a crash at exit); the
#: frames flushed before stay on disk, ``coupler repair`` clears the open flag.
_ABANDONED: list[h5py.File] = []


def abandoned_files() -> int:
    """How many results files a failed write left open (``python -m coupler`` then exits at once)."""
    return len(_ABANDONED)


def _write_failure(exc: BaseException, path: Path, frames: int) -> OSError | None:
    """The OSError behind an HDF5 write failure (HDF5 names the errno in its message), or None."""
    code = exc.errno if isinstance(exc, OSError) and exc.errno else None
    if code is None:
        found = re.search(r"errno = (\d+)", str(exc))
        code = int(found.group(1)) if found else None
    if code is None or code == 0:
        return None
    return OSError(code, f"{os.strerror(code)} (the {frames} frames flushed before are kept; "
                         f"`coupler repair {path.parent}` makes the file open with plain h5py)", str(path))


def _guarded(method: Callable[..., Any]) -> Callable[..., Any]:
    """A write that fails for want of disk space (or any errno) raises one OSError naming the file
    and abandons the file (:data:`_ABANDONED`) instead of leaving HDF5 to fail again on close."""

    @functools.wraps(method)
    def wrapper(self: ResultsWriter, *args: Any, **kwargs: Any) -> Any:
        if getattr(self, "_failure", None) is not None:
            raise self._failure
        try:
            return method(self, *args, **kwargs)
        except (OSError, RuntimeError) as exc:
            frames = max(getattr(self, "frames", 0), getattr(self, "fluid_frames", 0))
            failure = _write_failure(exc, self.path, frames)
            if failure is None:
                raise
            self._failure = failure
            _OPEN_WRITERS.discard(self)
            if getattr(self, "_file", None) is not None:
                _ABANDONED.append(self._file)
            raise failure from None

    return wrapper


@dataclass(frozen=True)
class BodiesMeta:
    """Constant per-body data of a run."""

    diameter: FloatArray
    class_index: npt.NDArray[np.int64]
    class_names: Sequence[str] = ()
    mass: FloatArray | None = None


@dataclass(frozen=True)
class FluidMeta:
    """Cell-centre coordinates (m) and the names of the snapshot fields."""

    x: FloatArray
    y: FloatArray
    z: FloatArray
    fields: Sequence[str] = field(default_factory=lambda: ("alpha_water", "velocity", "pressure"))

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.x), len(self.y), len(self.z))


def _version() -> str:
    from coupler import __version__

    return __version__


class ResultsWriter:
    """Append frames to ``results.h5`` crash-safely (SWMR, flushed per frame).

    Parameters
    ----------
    path : path
        The file; it must not exist (run folders are never overwritten silently).
    backend : str
        ``native`` or ``external`` (or a finer name such as ``external:liggghts``).
    case_toml : str
        The full resolved case text.
    bodies : BodiesMeta or None
        Bodies of the run (None: a fluid-only run).
    fluid : FluidMeta or None
        Fluid snapshot layout (None: no fluid snapshots).
    contacts : bool
        Whether contact pairs are stored per frame.
    exits : bool
        Whether every exit is logged in ``/exits`` (a body may leave more than once).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        backend: str,
        case_toml: str,
        bodies: BodiesMeta | None = None,
        fluid: FluidMeta | None = None,
        contacts: bool = False,
        attrs: Mapping[str, object] | None = None,
        chunk_frames: int | None = None,
        exits: bool = False,
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists; results are never overwritten")
        self._failure: OSError | None = None
        self._file = h5py.File(self.path, "w", libver="latest")
        f = self._file
        f.attrs["backend"] = backend
        f.attrs["case_toml"] = case_toml
        f.attrs["coupler_version"] = _version()
        f.attrs["created"] = _dt.datetime.now(_dt.UTC).isoformat()
        for key, value in (attrs or {}).items():
            f.attrs[key] = value
        f.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(256,))
        self.n_bodies = 0
        self._bodies = bodies
        if bodies is not None:
            n = len(bodies.diameter)
            self.n_bodies = n
            g = f.create_group("bodies")
            g.create_dataset("diameter", data=np.asarray(bodies.diameter, dtype="f8"))
            g.create_dataset("class", data=np.asarray(bodies.class_index, dtype="i8"))
            if bodies.mass is not None:
                g.create_dataset("mass", data=np.asarray(bodies.mass, dtype="f8"))
            g.attrs["class_names"] = list(bodies.class_names)
            g.create_dataset("exit_time", data=np.full(n, np.nan))
            frames_per_chunk = chunk_frames or max(1, min(64, 2**20 // max(1, n * 32)))
            for name, width in BODY_SERIES.items():
                g.create_dataset(
                    name,
                    shape=(0, n, width),
                    maxshape=(None, n, width),
                    dtype="f8",
                    chunks=(frames_per_chunk, max(n, 1), width),
                )
        self._contacts = contacts
        if contacts:
            g = f.create_group("contacts")
            g.create_dataset("frame_offset", data=np.zeros(1, dtype="i8"), maxshape=(None,), chunks=(256,))
            g.create_dataset("body_pair", shape=(0, 2), maxshape=(None, 2), dtype="i8", chunks=(4096, 2))
            g.create_dataset("force", shape=(0, 3), maxshape=(None, 3), dtype="f8", chunks=(4096, 3))
            g.create_dataset("point", shape=(0, 3), maxshape=(None, 3), dtype="f8", chunks=(4096, 3))
        if exits:
            g = f.create_group("exits")
            g.create_dataset("body", shape=(0,), maxshape=(None,), dtype="i8", chunks=(1024,))
            g.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(1024,))
            g.create_dataset("position", shape=(0, 3), maxshape=(None, 3), dtype="f8", chunks=(1024, 3))
        self._fluid = fluid
        if fluid is not None:
            g = f.create_group("fluid")
            g.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(64,))
            for axis in "xyz":
                g.create_dataset(axis, data=np.asarray(getattr(fluid, axis), dtype="f8"))
            shape = fluid.shape
            for name in fluid.fields:
                extra = (3,) if name in VECTOR_FIELDS else ()
                g.create_dataset(
                    name,
                    shape=(0, *shape, *extra),
                    maxshape=(None, *shape, *extra),
                    dtype="f4" if name != "pressure" else "f8",
                    chunks=(1, *shape, *extra),
                    compression="gzip",
                    compression_opts=1,
                )
        f.swmr_mode = True
        f.flush()
        self.frames = 0
        self.fluid_frames = 0
        _OPEN_WRITERS.add(self)

    @classmethod
    def reopen(cls, path: str | Path, frames: int, fluid_frames: int, time: float) -> ResultsWriter:
        """Continue a file after a checkpoint: keep its first ``frames`` frames and
        ``fluid_frames`` snapshots, drop what came later (written after the checkpoint), and clear
        the exit times later than ``time`` (s), so that a resumed run writes each frame once.
        """
        self = cls.__new__(cls)
        self.path = Path(path)
        try:
            self._file = h5py.File(self.path, "r+", libver="latest")
        except OSError:
            # a killed writer leaves the file marked open: clear the marks and try again
            if not clear_open_flags(self.path):
                raise
            self._file = h5py.File(self.path, "r+", libver="latest")
        f = self._file
        written = int(f["time"].shape[0])
        if written < frames:
            f.close()
            raise ValueError(f"{self.path}: holds {written} frames, the checkpoint needs {frames}")
        f["time"].resize(frames, axis=0)
        self._bodies = None
        self.n_bodies = 0
        if "bodies" in f:
            g = f["bodies"]
            self.n_bodies = int(g["diameter"].shape[0])
            self._bodies = BodiesMeta(g["diameter"][...], g["class"][...], list(g.attrs["class_names"]))
            for name in BODY_SERIES:
                g[name].resize(frames, axis=0)
            exit_time = g["exit_time"][...]
            exit_time[exit_time > time] = np.nan
            g["exit_time"][...] = exit_time
        if "exits" in f:
            g = f["exits"]
            keep = int(np.sum(g["time"][...] <= time))
            for name in ("body", "time", "position"):
                g[name].resize(keep, axis=0)
        self._contacts = "contacts" in f
        if self._contacts:
            g = f["contacts"]
            offsets = g["frame_offset"]
            offsets.resize(frames + 1, axis=0)
            rows = int(offsets[frames])
            for name in ("body_pair", "force", "point"):
                g[name].resize(rows, axis=0)
        self._fluid = None
        if "fluid" in f:
            g = f["fluid"]
            names = tuple(k for k in g if k not in ("time", "x", "y", "z"))
            self._fluid = FluidMeta(g["x"][...], g["y"][...], g["z"][...], names)
            for name in (*names, "time"):
                g[name].resize(fluid_frames, axis=0)
        f.swmr_mode = True
        f.flush()
        self.frames = frames
        self.fluid_frames = fluid_frames if self._fluid is not None else 0
        _OPEN_WRITERS.add(self)
        return self

    # -- frames ------------------------------------------------------------------------
    @_guarded
    def write_frame(
        self,
        time: float,
        *,
        contacts: tuple[npt.ArrayLike, npt.ArrayLike, npt.ArrayLike] | None = None,
        **series: npt.ArrayLike,
    ) -> None:
        """Append one frame: the time and the body series (missing series are written as zeros,
        except ``quaternion`` which defaults to the identity).

        ``contacts`` = (body_pair (M, 2), force (M, 3), point (M, 3)) when the writer stores contacts.
        """
        raise_pending()  # a signal whose exception was dropped stops the run here (coupler.signals)
        f = self._file
        unknown = set(series) - set(BODY_SERIES)
        if unknown:
            raise KeyError(f"unknown body series {sorted(unknown)} (valid: {sorted(BODY_SERIES)})")
        t = f["time"]
        if t.shape[0] and not time > t[t.shape[0] - 1]:
            raise ValueError(f"frame time {time} is not after the last frame {t[t.shape[0] - 1]}")
        k = t.shape[0]
        if self._bodies is not None:
            g = f["bodies"]
            for name, width in BODY_SERIES.items():
                value = series.get(name)
                if value is None:
                    value = np.zeros((self.n_bodies, width))
                    if name == "quaternion":
                        value[:, 0] = 1.0
                value = np.asarray(value, dtype="f8")
                if value.shape != (self.n_bodies, width):
                    raise ValueError(f"/bodies/{name}: shape {value.shape}, want ({self.n_bodies}, {width})")
                ds = g[name]
                ds.resize(k + 1, axis=0)
                ds[k] = value
        elif series:
            raise ValueError("this run has no bodies")
        if self._contacts:
            g = f["contacts"]
            pair, force, point = (np.zeros((0, w)) for w in (2, 3, 3)) if contacts is None else contacts
            pair = np.asarray(pair, dtype="i8").reshape(-1, 2)
            force = np.asarray(force, dtype="f8").reshape(-1, 3)
            point = np.asarray(point, dtype="f8").reshape(-1, 3)
            if not (len(pair) == len(force) == len(point)):
                raise ValueError("contacts: body_pair, force and point need the same number of rows")
            offsets = g["frame_offset"]
            start = int(offsets[offsets.shape[0] - 1])
            for name, value in (("body_pair", pair), ("force", force), ("point", point)):
                ds = g[name]
                ds.resize(start + len(value), axis=0)
                ds[start:] = value
            offsets.resize(offsets.shape[0] + 1, axis=0)
            offsets[offsets.shape[0] - 1] = start + len(pair)
        # The time is written last: a frame counts once its time is there.
        t.resize(k + 1, axis=0)
        t[k] = time
        f.flush()
        self.frames = k + 1

    @_guarded
    def write_fluid(self, time: float, fields: Mapping[str, npt.ArrayLike]) -> None:
        """Append one fluid snapshot (cell-centred arrays, vectors with a last axis of 3)."""
        raise_pending()
        if self._fluid is None:
            raise ValueError("this run stores no fluid snapshots")
        g = self._file["fluid"]
        k = g["time"].shape[0]
        for name in self._fluid.fields:
            if name not in fields:
                raise KeyError(f"fluid snapshot lacks field '{name}'")
            ds = g[name]
            value = np.asarray(fields[name])
            if value.shape != ds.shape[1:]:
                raise ValueError(f"/fluid/{name}: shape {value.shape}, want {ds.shape[1:]}")
            ds.resize(k + 1, axis=0)
            ds[k] = value
        g["time"].resize(k + 1, axis=0)
        g["time"][k] = time
        self._file.flush()
        self.fluid_frames = k + 1

    @_guarded
    def mark_exit(self, bodies: npt.ArrayLike, time: float) -> None:
        """Record that ``bodies`` left the domain at ``time`` (first exit only)."""
        ds = self._file["bodies/exit_time"]
        current = ds[...]
        for b in np.atleast_1d(np.asarray(bodies, dtype=np.int64)):
            if np.isnan(current[b]):
                current[b] = time
        ds[...] = current
        self._file.flush()

    @_guarded
    def log_exits(self, bodies: npt.ArrayLike, times: npt.ArrayLike, positions: npt.ArrayLike) -> None:
        """Bring ``/exits`` up to the engine's whole exit log (bodies (E,), times (E,) s, positions
        (E, 3) m, in order): the rows past those already written are appended."""
        g = self._file["exits"]
        k = int(g["time"].shape[0])
        times = np.asarray(times, dtype=np.float64)
        if len(times) <= k:
            return
        for name, value in (("body", np.asarray(bodies, dtype=np.int64)), ("time", times),
                            ("position", np.asarray(positions, dtype=np.float64).reshape(-1, 3))):
            g[name].resize(len(times), axis=0)
            g[name][k:] = value[k:]
        self._file.flush()

    def close(self) -> None:
        """Flush and close; after this the file opens with plain ``h5py.File(path, "r")``
        (a file a failed write abandoned stays as it is: ``coupler repair``)."""
        _OPEN_WRITERS.discard(self)
        if getattr(self, "_failure", None) is None and self._file.id.valid:
            try:
                self._file.flush()
            finally:
                self._file.close()

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins's lookup3 ``hashlittle`` (byte order independent form), HDF5's metadata checksum."""
    mask = 0xFFFFFFFF

    def rot(x: int, k: int) -> int:
        return ((x << k) | (x >> (32 - k))) & mask

    length = len(data)
    a = b = c = (0xDEADBEEF + length + initval) & mask
    i = 0
    while length > 12:
        a = (a + int.from_bytes(data[i:i + 4], "little")) & mask
        b = (b + int.from_bytes(data[i + 4:i + 8], "little")) & mask
        c = (c + int.from_bytes(data[i + 8:i + 12], "little")) & mask
        a = (a - c) & mask; a ^= rot(c, 4); c = (c + b) & mask  # noqa: E702
        b = (b - a) & mask; b ^= rot(a, 6); a = (a + c) & mask  # noqa: E702
        c = (c - b) & mask; c ^= rot(b, 8); b = (b + a) & mask  # noqa: E702
        a = (a - c) & mask; a ^= rot(c, 16); c = (c + b) & mask  # noqa: E702
        b = (b - a) & mask; b ^= rot(a, 19); a = (a + c) & mask  # noqa: E702
        c = (c - b) & mask; c ^= rot(b, 4); b = (b + a) & mask  # noqa: E702
        length -= 12
        i += 12
    if length == 0:
        return c
    tail = data[i:i + length] + bytes(12 - length)
    a = (a + int.from_bytes(tail[0:4], "little")) & mask
    b = (b + int.from_bytes(tail[4:8], "little")) & mask
    c = (c + int.from_bytes(tail[8:12], "little")) & mask
    for x, y, k in (("c", "b", 14), ("a", "c", 11), ("b", "a", 25), ("c", "b", 16), ("a", "c", 4), ("b", "a", 14),
                    ("c", "b", 24)):
        v = {"a": a, "b": b, "c": c}
        v[x] ^= v[y]
        v[x] = (v[x] - rot(v[y], k)) & mask
        a, b, c = v["a"], v["b"], v["c"]
    return c


def clear_open_flags(path: str | Path) -> bool:
    """Clear the "open for write / SWMR write" flags a killed writer leaves in ``results.h5``.

    HDF5 refuses to open such a file except for SWMR reading (its tool ``h5clear`` clears the
    flags; it is not installed here). The flags are one byte of the version 2/3 superblock
    (file consistency flags, byte 11), which is followed by four addresses and a lookup3 checksum
    (HDF5 file format specification, "Version 2 Superblock"); this rewrites the byte and the
    checksum in place. Every frame the writer flushed stays readable.

    Returns
    -------
    bool
        Whether flags were set (and are now cleared).
    """
    path = Path(path)
    with open(path, "r+b") as fh:
        head = fh.read(12)
        if len(head) < 12 or head[:8] != b"\x89HDF\r\n\x1a\n" or head[8] not in (2, 3):
            raise ValueError(f"{path}: not an HDF5 file with a version 2/3 superblock at offset 0")
        size = 12 + 4 * head[9]
        fh.seek(0)
        block = bytearray(fh.read(size + 4))
        if block[11] == 0:
            return False
        block[11] = 0
        block[size:size + 4] = _lookup3(bytes(block[:size])).to_bytes(4, "little")
        fh.seek(0)
        fh.write(block)
        fh.flush()
        os.fsync(fh.fileno())
    return True


class ResultsReader:
    """Read ``results.h5`` (also while a run writes it: SWMR read)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = h5py.File(self.path, "r", libver="latest", swmr=True)

    @property
    def attrs(self) -> dict[str, object]:
        return dict(self._file.attrs)

    @property
    def time(self) -> FloatArray:
        return self._file["time"][...]

    @property
    def n_frames(self) -> int:
        return int(self._file["time"].shape[0])

    @property
    def has_bodies(self) -> bool:
        return "bodies" in self._file

    @property
    def has_fluid(self) -> bool:
        return "fluid" in self._file

    @property
    def fluid_fields(self) -> tuple[str, ...]:
        """Names of the stored fluid snapshot fields."""
        if "fluid" not in self._file:
            return ()
        return tuple(k for k in self._file["fluid"] if k not in ("time", "x", "y", "z"))

    @property
    def body_datasets(self) -> tuple[str, ...]:
        """Names of the ``/bodies`` datasets."""
        return tuple(self._file["bodies"]) if "bodies" in self._file else ()

    def bodies(self, name: str) -> npt.NDArray:
        """A body dataset, cut to the frames whose time was written."""
        ds = self._file["bodies"][name]
        if name in BODY_SERIES:
            return ds[: self.n_frames]
        return ds[...]

    @property
    def class_names(self) -> list[str]:
        return [str(s) for s in self._file["bodies"].attrs.get("class_names", [])]

    @property
    def has_exits(self) -> bool:
        """Whether the run logged every exit (``/exits``: a recirculating feed)."""
        return "exits" in self._file

    def exits(self) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
        """(body (E,), time (E,) s, position (E, 3) m) of every logged exit, in order."""
        g = self._file["exits"]
        return g["body"][...], g["time"][...], g["position"][...]

    def contacts(self, frame: int) -> tuple[npt.NDArray, FloatArray, FloatArray]:
        """(body_pair, force, point) of one frame."""
        g = self._file["contacts"]
        offsets = g["frame_offset"]
        a, b = int(offsets[frame]), int(offsets[frame + 1])
        return g["body_pair"][a:b], g["force"][a:b], g["point"][a:b]

    def fluid(self, name: str, snapshot: int | slice = slice(None)) -> npt.NDArray:
        g = self._file["fluid"]
        n = g["time"].shape[0]
        return g[name][:n][snapshot]

    @property
    def fluid_time(self) -> FloatArray:
        return self._file["fluid/time"][...]

    @property
    def fluid_coordinates(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        g = self._file["fluid"]
        return g["x"][...], g["y"][...], g["z"][...]

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> ResultsReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- VTK

_VTK_TYPES = {
    np.dtype("float32"): "Float32",
    np.dtype("float64"): "Float64",
    np.dtype("int32"): "Int32",
    np.dtype("int64"): "Int64",
    np.dtype("uint8"): "UInt8",
}


def _data_array(name: str, values: npt.ArrayLike, components: int | None = None) -> str:
    arr = np.ascontiguousarray(values)
    if arr.dtype not in _VTK_TYPES:
        arr = arr.astype(np.float64)
    if components is None:
        components = 1 if arr.ndim == 1 else int(np.prod(arr.shape[1:]))
    raw = arr.tobytes(order="C")
    payload = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    return (
        f'<DataArray type="{_VTK_TYPES[arr.dtype]}" Name="{name}" NumberOfComponents="{components}" '
        f'format="binary">{payload}</DataArray>'
    )


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="ascii")
    os.replace(tmp, path)


def write_spheres_vtp(
    path: str | Path,
    centres: npt.ArrayLike,
    radii: npt.ArrayLike,
    point_data: Mapping[str, npt.ArrayLike] | None = None,
) -> Path:
    """Spheres as VTK PolyData points with a ``radius`` array (ParaView: Glyph, Sphere, scale by radius)."""
    path = Path(path)
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    n = len(c)
    arrays = [_data_array("radius", np.asarray(radii, dtype=np.float64))]
    for name, value in (point_data or {}).items():
        arrays.append(_data_array(name, np.asarray(value).reshape(n, -1).squeeze()))
    connectivity = np.arange(n, dtype=np.int64)
    offsets = np.arange(1, n + 1, dtype=np.int64)
    text = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n'
        f'<PolyData><Piece NumberOfPoints="{n}" NumberOfVerts="{n}">\n'
        f'<PointData Scalars="radius">{"".join(arrays)}</PointData>\n'
        f"<Points>{_data_array('Points', c, 3)}</Points>\n"
        f"<Verts>{_data_array('connectivity', connectivity)}{_data_array('offsets', offsets)}</Verts>\n"
        "</Piece></PolyData></VTKFile>\n"
    )
    _atomic_write(path, text)
    return path


def write_rectilinear_vtr(
    path: str | Path,
    x_nodes: npt.ArrayLike,
    y_nodes: npt.ArrayLike,
    z_nodes: npt.ArrayLike,
    cell_data: Mapping[str, npt.ArrayLike],
) -> Path:
    """A rectilinear grid with cell data (arrays shaped (nx, ny, nz) or (nx, ny, nz, 3))."""
    path = Path(path)
    xs, ys, zs = (np.asarray(a, dtype=np.float64) for a in (x_nodes, y_nodes, z_nodes))
    nx, ny, nz = len(xs) - 1, len(ys) - 1, len(zs) - 1
    arrays = []
    for name, value in cell_data.items():
        arr = np.asarray(value)
        if arr.shape[:3] != (nx, ny, nz):
            raise ValueError(f"cell field {name}: shape {arr.shape}, want ({nx}, {ny}, {nz}[, 3])")
        comps = 1 if arr.ndim == 3 else arr.shape[3]
        # VTK orders cells with x fastest.
        flat = np.ascontiguousarray(np.transpose(arr, (2, 1, 0, *range(3, arr.ndim)))).reshape(-1, comps)
        arrays.append(_data_array(name, flat.squeeze() if comps == 1 else flat, comps))
    extent = f"0 {nx} 0 {ny} 0 {nz}"
    text = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="RectilinearGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n'
        f'<RectilinearGrid WholeExtent="{extent}"><Piece Extent="{extent}">\n'
        f"<CellData>{''.join(arrays)}</CellData>\n"
        f"<Coordinates>{_data_array('x', xs)}{_data_array('y', ys)}{_data_array('z', zs)}</Coordinates>\n"
        "</Piece></RectilinearGrid></VTKFile>\n"
    )
    _atomic_write(path, text)
    return path


class PvdSeries:
    """A ParaView .pvd index of a time series of VTK files, rewritten atomically on each add."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.entries: list[tuple[float, str, int]] = []

    def add(self, time: float, file: str | Path, part: int = 0) -> None:
        rel = os.path.relpath(Path(file), self.path.parent)
        self.entries.append((float(time), rel, part))
        body = "".join(f'<DataSet timestep="{t:.9g}" part="{p}" file="{name}"/>\n' for t, name, p in self.entries)
        _atomic_write(
            self.path,
            '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
            f"<Collection>\n{body}</Collection>\n</VTKFile>\n",
        )


# --------------------------------------------------------------------------- crash recovery


def close_open_writers() -> int:
    """Close every :class:`ResultsWriter` still open (a run stopped by an error or a signal).

    Returns the number closed. Each file is then marked closed and opens without SWMR.
    """
    closed = 0
    for writer in list(_OPEN_WRITERS):
        try:
            writer.close()
            closed += 1
        except (OSError, RuntimeError, ValueError):
            _OPEN_WRITERS.discard(writer)
    return closed


def opens_plainly(path: str | Path) -> bool:
    """True if ``h5py.File(path, "r")`` opens the file (it is not marked open for writing)."""
    try:
        with h5py.File(path, "r"):
            return True
    except OSError:
        return False


def _copy_attrs(src: h5py.AttributeManager, dst: h5py.AttributeManager) -> None:
    for key, value in src.items():
        dst[key] = value


def repair_results(path: str | Path) -> tuple[bool, int]:
    """Make a crashed run's ``results.h5`` open with plain h5py, with h5py alone (no h5clear).

    A run killed while writing leaves the file flagged "open for write (SWMR)"; only an SWMR
    reader opens it. This first clears the flags in place (:func:`clear_open_flags`); if the file
    still does not open plainly, it reads it as an SWMR reader, copies every group, dataset and attribute into
    ``results.h5.repair-tmp`` (cutting the per-frame series to the frames whose time was
    written), checks that the copy opens plainly and then replaces the file with it.

    Returns
    -------
    (repaired, frames) : (bool, int)
        ``repaired`` is False when the file already opened plainly (nothing was changed).
    """
    path = Path(path)
    if opens_plainly(path):
        with h5py.File(path, "r") as f:
            return False, int(f["time"].shape[0]) if "time" in f else 0
    try:
        # In place first: the flags are one superblock byte (clear_open_flags); fall back to the copy.
        if clear_open_flags(path) and opens_plainly(path):
            with h5py.File(path, "r") as f:
                return True, int(f["time"].shape[0]) if "time" in f else 0
    except (OSError, ValueError):
        pass
    tmp = path.with_name(path.name + ".repair-tmp")
    tmp.unlink(missing_ok=True)
    with h5py.File(path, "r", libver="latest", swmr=True) as src, h5py.File(tmp, "w", libver="latest") as dst:
        frames = int(src["time"].shape[0]) if "time" in src else 0
        _copy_attrs(src.attrs, dst.attrs)

        def copy(name: str, obj: h5py.Group | h5py.Dataset) -> None:
            if isinstance(obj, h5py.Group):
                _copy_attrs(obj.attrs, dst.require_group(name).attrs)
                return
            data = obj[...]
            if name.startswith("bodies/") and name.split("/", 1)[1] in BODY_SERIES:
                data = data[:frames]
            elif name.startswith("fluid/") and name != "fluid/time" and obj.ndim >= 4:
                data = data[: src["fluid/time"].shape[0]]
            layout: dict[str, object] = {}
            if data.ndim and obj.chunks is not None:
                layout = {"maxshape": (None, *data.shape[1:]), "chunks": obj.chunks,
                          "compression": obj.compression, "compression_opts": obj.compression_opts}
            ds = dst.create_dataset(name, data=data, **layout)
            _copy_attrs(obj.attrs, ds.attrs)

        src.visititems(copy)
    if not opens_plainly(tmp):
        tmp.unlink(missing_ok=True)
        raise OSError(f"{path}: the repaired copy does not open; the original is left as it was")
    os.replace(tmp, path)
    return True, frames
def extract_frame(source: str | Path, target: str | Path, frame: int = -1) -> Path:
    """Write one frame of a run's bodies (and the run's case) into a new small ``results.h5``.

    Used to ship a settled bed that a scene starts from (``grains.initial = { run = "..." }``):
    poses, velocities, the per-body series, exit times and the run's ``case_toml`` (so that the
    classes can be checked); no contacts, no fluid.
    """
    source, target = Path(source), Path(target)
    with ResultsReader(source) as r:
        n = r.n_frames
        k = frame if frame >= 0 else n + frame
        if not (r.has_bodies and 0 <= k < n):
            raise ValueError(f"{source}: no body frame {frame} (frames: {n})")
        attrs = r.attrs
        t = float(r.time[k])
        series = {name: r.bodies(name)[k] for name in BODY_SERIES}
        meta = BodiesMeta(r.bodies("diameter"), r.bodies("class"), r.class_names,
                          r.bodies("mass") if "mass" in r.body_datasets else None)
        exit_time = r.bodies("exit_time")
    with ResultsWriter(target, backend=str(attrs["backend"]), case_toml=str(attrs["case_toml"]), bodies=meta,
                       attrs={"extracted_from": str(source), "extracted_frame": k}, chunk_frames=1) as w:
        w.write_frame(t, **series)
        left = np.isfinite(exit_time) & (exit_time <= t)
        for b in np.flatnonzero(left):
            w.mark_exit([b], float(exit_time[b]))
    return target


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m coupler.results extract SOURCE TARGET [--frame N]`` (see :func:`extract_frame`)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m coupler.results")
    sub = parser.add_subparsers(dest="verb", required=True)
    p = sub.add_parser("extract", help="write one frame of a run's bodies into a new small results.h5")
    p.add_argument("source", type=Path)
    p.add_argument("target", type=Path)
    p.add_argument("--frame", type=int, default=-1)
    args = parser.parse_args(argv)
    path = extract_frame(args.source, args.target, args.frame)
    print(f"{path}: {path.stat().st_size / 1024:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
