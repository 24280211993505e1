"""Native (Python + numba) path of coupler: the reference implementation.

Sub-packages: :mod:`coupler.native.dem` (discrete elements of gravel clumps).
"""

__all__: list[str] = []
