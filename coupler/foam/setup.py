"""One-command setup of the external path: Debian packages, OpenFOAM headers, wmake, plugin.

``coupler setup`` makes a fresh Debian 12 machine ready for the external backend:

1. installs the Debian packages ``openfoam``, ``liggghts`` and ``libliggghts-dev``
   (as root, non-interactively; otherwise it prints the exact commands and stops);
2. adds a ``deb-src`` entry beside the Debian apt source
   (``/etc/apt/sources.list.d/debian.sources``, deb822 format) and runs
   ``apt-get source openfoam`` into the cache folder: Debian's binary packages carry
   no headers and no wmake, the source package has both;
3. builds wmake's tools (``wmake/src``) and the ``lnInclude`` folders of ``src/``;
4. builds ``foam_plugin/`` (``libcouplerFoam.so``) with wmake against the libraries in
   ``/usr/lib`` (``WM_OPTIONS=linux64GccDPInt32Opt``: label size 32, double precision)
   into a folder of the cache, referenced later by its absolute path in ``libs (...)``.

Each step is skipped when its result is already there; the plugin is rebuilt only when
the SHA-256 of its sources changes. :func:`plugin_status` reports each piece for
``coupler doctor``.

The cache folder is ``$COUPLER_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/coupler``,
else ``~/.cache/coupler``.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import time
from pathlib import Path

from coupler.errors import CouplerError, ExternalCodeError

__all__ = [
    "APT_PACKAGES",
    "BUILD_PACKAGES",
    "DEB_SRC_FILE",
    "OPENFOAM_SOURCE_PACKAGE",
    "build_environment",
    "cache_dir",
    "ensure_plugin",
    "main_setup",
    "plugin_library_path",
    "plugin_sources_dir",
    "plugin_sources_hash",
    "plugin_status",
]

APT_PACKAGES: tuple[str, ...] = ("openfoam", "liggghts", "libliggghts-dev")
#: Needed to unpack the source package (dpkg-source) and to build wmake and the plugin.
BUILD_PACKAGES: tuple[str, ...] = ("dpkg-dev", "g++", "make")
OPENFOAM_SOURCE_PACKAGE = "openfoam"
DEBIAN_SOURCES = Path("/etc/apt/sources.list.d/debian.sources")
DEB_SRC_FILE = Path("/etc/apt/sources.list.d/coupler-debian-src.sources")
PLUGIN_NAME = "libcouplerFoam"
WM_OPTIONS = "linux64GccDPInt32Opt"


def cache_dir() -> Path:
    """Folder that holds the OpenFOAM source tree and the built plugin.

    Returns
    -------
    pathlib.Path
        ``$COUPLER_CACHE_DIR``, else ``$XDG_CACHE_HOME/coupler``, else ``~/.cache/coupler``.
    """
    explicit = os.environ.get("COUPLER_CACHE_DIR")
    if explicit:
        return Path(explicit).expanduser().resolve()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return (base / "coupler").resolve()


def plugin_sources_dir() -> Path:
    """The ``foam_plugin/`` source folder (``$COUPLER_PLUGIN_SOURCE`` overrides it)."""
    explicit = os.environ.get("COUPLER_PLUGIN_SOURCE")
    if explicit:
        return Path(explicit).resolve()
    return Path(__file__).resolve().parents[2] / "foam_plugin"


def _plugin_files(src: Path) -> list[Path]:
    """Source files of the plugin that enter its hash (build outputs excluded)."""
    files = []
    for path in sorted(src.rglob("*")):
        rel = path.relative_to(src)
        if not path.is_file():
            continue
        if rel.parts[0] == "lnInclude" or (len(rel.parts) > 1 and rel.parts[1].startswith("linux64")):
            continue
        if path.suffix in (".dep", ".o"):
            continue
        files.append(path)
    return files


def plugin_sources_hash(src: Path | None = None) -> str:
    """SHA-256 over the plugin's source files (relative names and contents).

    Parameters
    ----------
    src : pathlib.Path, optional
        Plugin source folder; default :func:`plugin_sources_dir`.

    Returns
    -------
    str
        Hex digest; the build is redone when it changes.
    """
    src = plugin_sources_dir() if src is None else src
    if not src.is_dir():
        raise CouplerError(f"{src}: plugin sources not found (set COUPLER_PLUGIN_SOURCE)")
    digest = hashlib.sha256()
    for path in _plugin_files(src):
        digest.update(str(path.relative_to(src)).encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


def plugin_library_path(cache: Path | None = None) -> Path:
    """Absolute path of the built plugin ``libcouplerFoam.so`` (it may not exist yet)."""
    cache = cache_dir() if cache is None else cache
    return cache / "plugin" / "lib" / f"{PLUGIN_NAME}.so"


def _stamp_path(cache: Path) -> Path:
    return cache / "plugin" / "sources.sha256"


def _openfoam_source_tree(cache: Path) -> Path | None:
    """The extracted ``openfoam-<version>`` source folder in the cache, if any."""
    src_root = cache / "src"
    if not src_root.is_dir():
        return None
    trees = sorted(p for p in src_root.glob("openfoam-*") if (p / "wmake" / "wmake").is_file())
    return trees[-1] if trees else None


def _wmake_built(tree: Path) -> bool:
    return (tree / "platforms" / "tools" / "linux64Gcc" / "wmkdepend").is_file()


def _lninclude_built(tree: Path) -> bool:
    src = tree / "src"
    return (src / "finiteVolume" / "lnInclude" / "fvOption.H").exists() and (
        src / "TurbulenceModels" / "incompressible" / "lnInclude" / "turbulentTransportModel.H"
    ).exists()


def build_environment(tree: Path, cache: Path | None = None) -> dict[str, str]:
    """Environment for wmake against Debian's OpenFOAM libraries.

    Debian's ``/usr/share/openfoam/etc/bashrc`` sets only a few ``WM_*`` variables and
    has no wmake, so the build uses the source tree as ``WM_PROJECT_DIR`` (headers,
    wmake rules) and links against ``/usr/lib`` (``FOAM_LIBBIN``).

    Parameters
    ----------
    tree : pathlib.Path
        Extracted OpenFOAM source folder.
    cache : pathlib.Path, optional
        Cache folder; the plugin goes to ``<cache>/plugin/lib``.

    Returns
    -------
    dict
        A full environment (a copy of ``os.environ`` with the build variables).
    """
    cache = cache_dir() if cache is None else cache
    env = dict(os.environ)
    env.update(
        {
            "WM_PROJECT": "OpenFOAM",
            "WM_PROJECT_VERSION": "v1912",
            "WM_PROJECT_DIR": str(tree),
            "WM_DIR": str(tree / "wmake"),
            "WM_ARCH": "linux64",
            "WM_ARCH_OPTION": "64",
            "WM_OSTYPE": "POSIX",
            "WM_COMPILER": "Gcc",
            "WM_COMPILER_TYPE": "system",
            "WM_COMPILER_LIB_ARCH": "64",
            "WM_PRECISION_OPTION": "DP",
            "WM_LABEL_SIZE": "32",
            "WM_LABEL_OPTION": "Int32",
            "WM_COMPILE_OPTION": "Opt",
            "WM_OPTIONS": WM_OPTIONS,
            "WM_MPLIB": "SYSTEMOPENMPI",
            "WM_CC": "gcc",
            "WM_CXX": "g++",
            "WM_CFLAGS": "-m64 -fPIC",
            "WM_CXXFLAGS": "-m64 -fPIC -std=c++11",
            "WM_LDFLAGS": "-m64",
            "FOAM_SRC": str(tree / "src"),
            "FOAM_LIBBIN": "/usr/lib",
            "FOAM_USER_LIBBIN": str(plugin_library_path(cache).parent),
            "FOAM_EXT_LIBBIN": "/usr/lib",
            "DEBIAN_FRONTEND": "noninteractive",
        }
    )
    env["PATH"] = f"{tree / 'wmake'}:{env.get('PATH', '/usr/bin:/bin')}"
    return env


def _run(cmd: list[str], log: Path, env: dict[str, str] | None = None, cwd: Path | None = None) -> None:
    """Run one setup command, its output appended to ``log``; raise with the log tail."""
    with log.open("a") as handle:
        handle.write(f"\n$ {' '.join(cmd)}\n")
        handle.flush()
        result = subprocess.run(cmd, stdout=handle, stderr=subprocess.STDOUT, env=env, cwd=cwd, check=False)
    if result.returncode != 0:
        tail = log.read_text(errors="replace").strip().splitlines()[-15:]
        detail = " | ".join(line.strip() for line in tail if line.strip())[-600:]
        raise ExternalCodeError(f"{' '.join(cmd)}: failed with status {result.returncode} (log {log}): {detail}")


def _installed_packages(packages: tuple[str, ...]) -> dict[str, bool]:
    """Which Debian packages are installed (``dpkg-query``)."""
    status = {}
    for name in packages:
        result = subprocess.run(
            ["dpkg-query", "-W", "-f=${Status}", name], capture_output=True, text=True, check=False
        )
        status[name] = result.returncode == 0 and result.stdout.strip().endswith("installed")
    return status


def _deb_src_text(sources: Path) -> str:
    """deb822 ``deb-src`` stanzas mirroring the ``Types: deb`` stanzas of ``sources``."""
    stanzas = [s for s in sources.read_text().split("\n\n") if s.strip()]
    out = ["# Added by `coupler setup`: Debian source packages (OpenFOAM headers and wmake)"]
    for stanza in stanzas:
        lines = [ln for ln in stanza.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        keys = {ln.split(":", 1)[0].strip(): ln for ln in lines if ":" in ln}
        if keys.get("Types", "").split(":", 1)[-1].split() != ["deb"]:
            continue
        out.append("\n".join(["Types: deb-src", *[ln for k, ln in keys.items() if k != "Types"]]))
    if len(out) == 1:
        raise CouplerError(f"{sources}: Types: no 'deb' stanza to mirror as deb-src")
    return "\n\n".join(out) + "\n"


def _has_deb_src() -> bool:
    candidates = [Path("/etc/apt/sources.list"), *Path("/etc/apt/sources.list.d").glob("*")]
    for path in candidates:
        if path.is_file() and path.suffix in ("", ".list", ".sources"):
            text = path.read_text(errors="replace")
            if "deb-src" in text and any(
                not ln.lstrip().startswith("#") and "deb-src" in ln for ln in text.splitlines()
            ):
                return True
    return False


def _say(msg: str) -> None:
    print(f"coupler setup: {msg}", flush=True)


def _step_packages(is_root: bool, log: Path) -> bool:
    wanted = APT_PACKAGES + BUILD_PACKAGES
    missing = [p for p, ok in _installed_packages(wanted).items() if not ok]
    if not missing:
        _say(f"packages {' '.join(wanted)}: installed")
        return True
    if not is_root:
        _say("not root: run these commands, then `coupler setup` again:")
        print("  sudo apt-get update")
        print(f"  sudo DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends {' '.join(missing)}")
        return False
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    _run(["apt-get", "update", "-q"], log, env=env)
    _run(["apt-get", "install", "-y", "-q", "--no-install-recommends", *missing], log, env=env)
    _say(f"installed {' '.join(missing)}")
    return True


def _step_source(cache: Path, is_root: bool, log: Path) -> Path | None:
    tree = _openfoam_source_tree(cache)
    if tree is not None:
        _say(f"OpenFOAM source: {tree}")
        return tree
    if not _has_deb_src():
        if not is_root:
            _say(f"not root: add a deb-src entry, e.g. write {DEB_SRC_FILE} with:")
            print(_deb_src_text(DEBIAN_SOURCES) if DEBIAN_SOURCES.is_file() else "  Types: deb-src ...")
            print("  then: sudo apt-get update")
            return None
        if not DEBIAN_SOURCES.is_file():
            raise CouplerError(f"{DEBIAN_SOURCES}: missing: cannot add a deb-src entry beside it")
        DEB_SRC_FILE.write_text(_deb_src_text(DEBIAN_SOURCES))
        _say(f"wrote {DEB_SRC_FILE}")
        _run(["apt-get", "update", "-q"], log, env=dict(os.environ, DEBIAN_FRONTEND="noninteractive"))
    src_root = cache / "src"
    src_root.mkdir(parents=True, exist_ok=True)
    _run(["apt-get", "source", "-q", OPENFOAM_SOURCE_PACKAGE], log, cwd=src_root)
    tree = _openfoam_source_tree(cache)
    if tree is None:
        raise ExternalCodeError(f"{src_root}: apt-get source {OPENFOAM_SOURCE_PACKAGE} left no source tree")
    _say(f"OpenFOAM source: {tree}")
    return tree


def _step_wmake(tree: Path, cache: Path, log: Path) -> None:
    env = build_environment(tree, cache)
    if not _wmake_built(tree):
        _run(["make", "-s", "-C", str(tree / "wmake" / "src"), f"WM_DIR={tree / 'wmake'}"], log, env=env)
        if not _wmake_built(tree):
            raise ExternalCodeError(f"{tree / 'wmake' / 'src'}: wmkdepend not built (log {log})")
    _say("wmake tools: built")
    if not _lninclude_built(tree):
        _run([str(tree / "wmake" / "wmakeLnIncludeAll"), "-j", str(os.cpu_count() or 1), "src"], log, env=env,
             cwd=tree)
        if not _lninclude_built(tree):
            raise ExternalCodeError(f"{tree / 'src'}: lnInclude folders not made (log {log})")
    _say("lnInclude folders: made")


def _step_plugin(tree: Path, cache: Path, log: Path, force: bool) -> Path:
    """Build the plugin under an exclusive lock on the cache's plugin folder.

    Two processes that find the plugin out of date at once (a run and a test on the same cache)
    would otherwise build in the same folder, and one of them fails half-way (its object files
    removed by the other's fresh copy); the second waits and finds it up to date.
    """
    import fcntl

    (cache / "plugin").mkdir(parents=True, exist_ok=True)
    with open(cache / "plugin" / "build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return _step_plugin_locked(tree, cache, log, force)


def _step_plugin_locked(tree: Path, cache: Path, log: Path, force: bool) -> Path:
    src = plugin_sources_dir()
    digest = plugin_sources_hash(src)
    lib = plugin_library_path(cache)
    stamp = _stamp_path(cache)
    if not force and lib.is_file() and stamp.is_file() and stamp.read_text().strip() == digest:
        _say(f"plugin up to date: {lib}")
        return lib
    build = cache / "plugin" / "build"
    if build.exists():
        shutil.rmtree(build)
    build.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(src, build, ignore=shutil.ignore_patterns("lnInclude", "linux64*", "*.dep"))
    lib.parent.mkdir(parents=True, exist_ok=True)
    if lib.exists():
        lib.unlink()
    env = build_environment(tree, cache)
    _run(["wmake", "libso"], log, env=env, cwd=build)
    if not lib.is_file():
        raise ExternalCodeError(f"{build}: wmake libso did not produce {lib} (log {log})")
    stamp.write_text(digest + "\n")
    _say(f"plugin built: {lib}")
    return lib


def ensure_plugin(force: bool = False) -> Path:
    """Build the plugin if its sources changed and return its absolute path.

    Needs the OpenFOAM source tree in the cache (``coupler setup`` fetches it).

    Parameters
    ----------
    force : bool
        Rebuild even when the hash stamp matches.

    Returns
    -------
    pathlib.Path
        ``libcouplerFoam.so``.
    """
    cache = cache_dir()
    tree = _openfoam_source_tree(cache)
    if tree is None:
        raise CouplerError(f"{cache / 'src'}: no OpenFOAM source tree: run `coupler setup` first")
    log = cache / "setup.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    if not (_wmake_built(tree) and _lninclude_built(tree)):
        _step_wmake(tree, cache, log)
    return _step_plugin(tree, cache, log, force)


def plugin_status() -> dict[str, object]:
    """State of each piece of the external path, for ``coupler doctor``.

    Returns
    -------
    dict
        ``packages`` (name -> installed), ``openfoam_source`` (path or None),
        ``wmake`` and ``lninclude`` (bool), ``plugin`` (path), ``plugin_built``,
        ``plugin_up_to_date`` (bool), ``cache_dir`` (path), ``ok`` (all of them).
    """
    cache = cache_dir()
    tree = _openfoam_source_tree(cache)
    lib = plugin_library_path(cache)
    stamp = _stamp_path(cache)
    try:
        digest = plugin_sources_hash()
    except CouplerError:
        digest = None
    up_to_date = bool(digest and lib.is_file() and stamp.is_file() and stamp.read_text().strip() == digest)
    packages = _installed_packages(APT_PACKAGES) if shutil.which("dpkg-query") else dict.fromkeys(APT_PACKAGES,
                                                                                                    False)
    status: dict[str, object] = {
        "cache_dir": str(cache),
        "packages": packages,
        "openfoam_source": str(tree) if tree else None,
        "wmake": bool(tree and _wmake_built(tree)),
        "lninclude": bool(tree and _lninclude_built(tree)),
        "plugin": str(lib),
        "plugin_built": lib.is_file(),
        "plugin_up_to_date": up_to_date,
    }
    status["ok"] = bool(all(packages.values()) and status["wmake"] and status["lninclude"] and up_to_date)
    return status


def main_setup(argv: list[str] | None = None) -> int:
    """Entry point of ``coupler setup``.

    Parameters
    ----------
    argv : list of str, optional
        ``[--force] [--skip-packages]``.

    Returns
    -------
    int
        0 when everything is ready, 1 when commands were printed for a non-root user.
        Failures raise :class:`coupler.errors.CouplerError` (the CLI prints one line).
    """
    parser = argparse.ArgumentParser(prog="coupler setup", description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="rebuild the plugin even if its hash matches")
    parser.add_argument("--skip-packages", action="store_true", help="do not check or install apt packages")
    args = parser.parse_args(argv)
    cache = cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    log = cache / "setup.log"
    is_root = os.geteuid() == 0
    start = time.perf_counter()
    timings = {}
    t0 = time.perf_counter()
    if not args.skip_packages and not _step_packages(is_root, log):
        return 1
    timings["packages"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    tree = _step_source(cache, is_root, log)
    if tree is None:
        return 1
    timings["source"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    _step_wmake(tree, cache, log)
    timings["wmake+lnInclude"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    lib = _step_plugin(tree, cache, log, args.force)
    timings["plugin"] = time.perf_counter() - t0
    summary = ", ".join(f"{k} {v:.1f} s" for k, v in timings.items())
    _say(f"ready in {time.perf_counter() - start:.1f} s ({summary}); plugin {lib}")
    return 0


if __name__ == "__main__":  # pragma: no cover - convenience for `python -m coupler.foam.setup`
    raise SystemExit(main_setup())
