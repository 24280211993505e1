"""Shared test helpers: paths and the rule for external codes (a missing one fails under CI=true)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CASES = REPO / "cases"


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def require(condition: bool, what: str) -> None:
    """Skip when ``what`` is missing on a developer machine; fail under CI=true."""
    if condition:
        return
    if in_ci():
        pytest.fail(f"{what} is required in CI (CI=true) but missing")
    pytest.skip(f"{what} not available")


def require_openfoam() -> None:
    require(Path("/usr/share/openfoam/etc/bashrc").is_file(), "OpenFOAM (Debian package openfoam)")


def require_liggghts() -> None:
    found = any(Path(p).exists() for p in ("/usr/lib/x86_64-linux-gnu/libliggghts.so.3", "/usr/lib/libliggghts.so.3"))
    require(found or shutil.which("liggghts") is not None, "LIGGGHTS (Debian packages liggghts, libliggghts-dev)")


@pytest.fixture
def cases_dir() -> Path:
    return CASES


def _file_rank(item: pytest.Item) -> int:
    """0 for the heavy validations, 1 for slow or external-code tests, 2 for the rest."""
    if item.get_closest_marker("heavy") is not None:
        return 0
    if any(item.get_closest_marker(name) is not None for name in ("slow", "openfoam", "liggghts")):
        return 1
    return 2


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Put the files that hold the longest tests first, keeping the order inside each file.

    ``make test`` runs the suite on two pytest-xdist workers with ``--dist loadfile
    --no-loadscope-reorder``: each worker takes the next file in this order when it runs dry, so the
    minutes-long files start first and the two workers finish close together.
    """
    rank: dict[str, int] = {}
    for item in items:
        rank[item.nodeid.split("::")[0]] = min(rank.get(item.nodeid.split("::")[0], 2), _file_rank(item))
    items.sort(key=lambda item: rank[item.nodeid.split("::")[0]])
