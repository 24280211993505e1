"""Contact law of the native DEM: the one of :mod:`coupler.contact_law`, shared with LIGGGHTS.

The parameters, the damping from the restitution, the effective moduli and masses, the
contact duration and the t_c/20 step rule live in :mod:`coupler.contact_law`, which the
LIGGGHTS input writer also uses; this module keeps the names the native DEM imports.
The force law itself is :func:`coupler.native.dem.contact_kernels.contact_force`.

References
----------
Thesis appendix A.3.4 (Voigt model).
"""

from __future__ import annotations

from coupler.contact_law import (
    DT_FRACTION_MAX,
    MODELS,
    TANGENTIAL_CAPS,
    ContactLaw,
    contact_duration_hertz,
    contact_duration_hooke,
    damping_ratio,
)

__all__ = ["ContactLaw", "DT_FRACTION_MAX", "MODELS", "TANGENTIAL_CAPS", "damping_ratio", "contact_duration_hooke",
           "contact_duration_hertz"]
