"""The DEM warm-up process of a cold numba cache (coupler.native.warmup)."""

from __future__ import annotations

import os

import pytest

from coupler.case import load_case
from coupler.native import warmup
from tests.conftest import CASES

SPHERE = CASES / "settling_sphere.toml"


def test_the_warm_up_makes_the_coupled_loops_dem_and_solid_map_calls() -> None:
    case = load_case(SPHERE, overrides=["domain.cell_size=0.004"])
    warmup._warm(case)  # the participant and map calls of the coupled loop, on the case's own lattices


def test_no_warm_up_without_fluid_or_when_switched_off(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(warmup, "dem_cache_is_cold", lambda: True)
    assert warmup.start(load_case(CASES / "bed_pour.toml")) is None  # grains only: no fluid to overlap with
    monkeypatch.setenv("COUPLER_NO_WARMUP", "1")
    assert warmup.start(load_case(SPHERE)) is None


def test_a_started_warm_up_is_stopped_and_leaves_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("COUPLER_NO_WARMUP", raising=False)
    monkeypatch.setattr(warmup, "dem_cache_is_cold", lambda: True)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    warm = warmup.start(load_case(SPHERE))
    assert warm is not None and warm.case_file.is_file()
    warm.stop()
    assert warm.process.returncode is not None  # ended (killed, or done)
    assert not warm.case_file.exists()


def test_the_cache_probe_sees_the_step_kernels_index() -> None:
    from coupler.native.dem import step_kernels

    index = step_kernels.advance._cache._cache_file._index_path
    assert warmup.dem_cache_is_cold() == (not os.path.isfile(index))
