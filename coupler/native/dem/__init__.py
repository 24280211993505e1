"""Native DEM of rigid gravel clumps (thesis appendices A.3.2-A.3.5, A.4.2).

Modules: ``contact`` (laws, time step), ``walls``, ``model`` (:class:`DemModel`),
``run`` (:func:`run_dem`); numba kernels in ``*_kernels.py``.
"""

from .contact import ContactLaw
from .model import Clump, DemModel
from .walls import Walls, walls_from_case

__all__ = ["Clump", "ContactLaw", "DemModel", "Walls", "walls_from_case"]
