"""The thesis's chapter-6 analyses of a run (one module each), the report and the comparison.

Every analysis reads ``results.h5`` through :mod:`coupler.results` (via
:class:`coupler.analysis.run.RunData`) and imports no engine.
"""

from coupler.analysis.run import MOVING_SPEED, RunData, Window, open_run

__all__ = ["MOVING_SPEED", "RunData", "Window", "open_run"]
