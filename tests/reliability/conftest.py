"""Fixtures of the reliability tests (see reliability_helpers)."""

from reliability_helpers import work  # noqa: F401
