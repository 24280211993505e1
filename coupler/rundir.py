"""Run folders that ``--force`` may replace, and the lock a running job holds on its folder.

A run folder is made by :func:`create_run_dir`, which writes the marker file
``.coupler-run`` (JSON: coupler version, pid, host, creation time) before anything else.
``--force`` replaces a folder only if it holds that marker; any other folder, a file, a
symlink, the current directory, a parent of it, and the folder of the case file or a parent
of it are refused with one line, so that ``--force`` can never delete user data.

While a job runs it holds an exclusive ``fcntl.flock`` on the marker (:class:`RunLock`); a
second run into that folder, forced or not, is refused with the holder's pid. The lock goes
with the process (also when it is killed), so a crashed run never blocks its folder.
"""

from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import json
import os
import shutil
import socket
from pathlib import Path

from coupler.errors import CouplerError

__all__ = ["MARKER", "RunLock", "check_out_path", "create_run_dir", "holder_pid", "is_run_dir"]

#: The marker file coupler writes first into every run folder it makes.
MARKER = ".coupler-run"


def _version() -> str:
    from coupler import __version__

    return __version__


def is_run_dir(path: Path) -> bool:
    """True if ``path`` is a real folder (not a symlink) holding coupler's marker file."""
    return path.is_dir() and not path.is_symlink() and (path / MARKER).is_file()


def holder_pid(path: Path) -> int | None:
    """Pid of the process that holds the lock on the run folder ``path``, or None if it is free."""
    marker = path / MARKER
    try:
        fd = os.open(marker, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            try:
                return int(json.loads(marker.read_text(encoding="utf-8")).get("pid", -1))
            except (OSError, ValueError, AttributeError):
                return -1
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _is_within(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def check_out_path(out_dir: str | Path, case_path: str | Path | None = None) -> Path:
    """Refuse, with one line, an ``--out`` that a run must never write into or replace.

    Refused: an empty name, the current directory or one of its parents, the folder of the
    case file or one of its parents, a symlink, and anything that is not a folder.
    """
    raw = str(out_dir)
    if not raw.strip():
        raise CouplerError("--out: empty run folder name; give a new folder, e.g. --out runs/my_run")
    out = Path(raw)
    try:
        return _check_out_path(out, case_path)
    except OSError as exc:
        raise CouplerError(f"{out}: --out cannot be used: {exc.strerror or exc}") from None


def _check_out_path(out: Path, case_path: str | Path | None) -> Path:
    if out.is_symlink():
        raise CouplerError(f"{out}: --out is a symlink; give the real folder (symlinks are never followed or replaced)")
    here = Path.cwd().resolve()
    try:
        target = out.resolve()
    except (OSError, RuntimeError) as exc:
        raise CouplerError(f"{out}: --out cannot be resolved: {exc}") from None
    if _is_within(here, target):
        what = "the current directory" if target == here else "a parent of the current directory"
        raise CouplerError(f"{out}: --out is {what}; a run needs a folder of its own, e.g. --out runs/my_run")
    if case_path is not None and str(case_path) not in ("", "<string>"):
        case_file = Path(case_path)
        if case_file.exists():
            folder = case_file.resolve().parent
            if _is_within(folder, target):
                what = "the folder of" if target == folder else "a parent of"
                raise CouplerError(f"{out}: --out is {what} the case file {case_file}; give a folder of its own")
    if out.exists() and not out.is_dir():
        raise CouplerError(f"{out}: --out exists and is not a folder; it is never replaced, choose another --out")
    return out


def create_run_dir(out_dir: str | Path, force: bool = False, case_path: str | Path | None = None) -> Path:
    """Make the run folder with its marker; replace an earlier coupler run folder only with ``force``.

    Raises
    ------
    CouplerError
        One line: a refused path (:func:`check_out_path`), a non-empty folder without ``force``,
        a folder coupler did not make (no marker), a folder a running job holds (its pid), or
        an OSError while creating it (the path and the reason).
    """
    out = check_out_path(out_dir, case_path)
    if out.is_dir() and any(out.iterdir()):
        pid = holder_pid(out)
        if pid is not None:
            raise CouplerError(f"{out}: run folder is in use by a running coupler (pid {pid}); choose another --out")
        if not force:
            raise CouplerError(f"{out}: run folder exists and is not empty; choose another --out or pass --force")
        if not is_run_dir(out):
            raise CouplerError(
                f"{out}: not a coupler run folder (no {MARKER} marker): --force replaces only folders coupler made; "
                "choose another --out (a run made before markers existed: remove it yourself)"
            )
        try:
            shutil.rmtree(out)
        except OSError as exc:
            raise CouplerError(f"{out}: cannot remove the earlier run: {exc.strerror or exc}") from None
    try:
        out.mkdir(parents=True, exist_ok=True)
        marker = out / MARKER
        info = {
            "coupler_version": _version(),
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "created": _dt.datetime.now(_dt.UTC).isoformat(),
        }
        marker.write_text(json.dumps(info) + "\n", encoding="utf-8")
    except OSError as exc:
        raise CouplerError(f"{out}: cannot create the run folder: {exc.strerror or exc}") from None
    return out


class RunLock:
    """An exclusive lock on a run folder's marker, held while a job writes the folder.

    Use as a context manager; :meth:`acquire` refuses a folder another process holds,
    naming its pid, and records this process's pid in the marker.
    """

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        marker = self.run_dir / MARKER
        try:
            fd = os.open(marker, os.O_RDWR | os.O_CREAT, 0o644)  # a folder made before markers gets one
        except OSError as exc:
            raise CouplerError(f"{marker}: cannot open the run marker: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            pid = holder_pid(self.run_dir)
            raise CouplerError(
                f"{self.run_dir}: run folder is in use by a running coupler (pid {pid}); choose another --out"
            ) from None
        try:
            info = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            info = {}
        info["pid"] = os.getpid()
        data = (json.dumps(info) + "\n").encode()
        os.ftruncate(fd, 0)
        os.pwrite(fd, data, 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire() if self._fd is None else self

    def __exit__(self, *exc: object) -> None:
        self.release()
