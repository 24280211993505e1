"""Errors that the command line turns into one line and exit status 2.

Library code raises these instead of exiting; :mod:`coupler.cli` prints the message
(already one line: ``file: key: reason``) and returns status 2, without a traceback.
"""

from __future__ import annotations

__all__ = ["CouplerError", "CaseError", "ExternalCodeError"]


class CouplerError(Exception):
    """A user-facing failure: bad input, a refused setting, a failed external code."""


class CaseError(CouplerError):
    """A case file (or a ``--set`` override) that cannot be accepted.

    The message names the file, the dotted key path and the reason, and the line
    where it can be told, e.g. ``cases/x.toml:12: grains.classes[0].diameter: must be > 0``.
    """


class ExternalCodeError(CouplerError):
    """OpenFOAM or LIGGGHTS failed; the message carries the code's own error text."""
