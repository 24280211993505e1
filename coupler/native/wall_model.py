"""Log-law wall model of the native LES: the shear stress of a wall whose viscous layer the grid
does not resolve (``boundaries.<face>.wall_function``).

A resolved no-slip wall puts the velocity to zero half a cell from the face centre, so its stress
is ``mu_eff 2 u / h``. On a flume grid (h = 1-2 cm, u = 3 m/s) that is ``rho nu_t 2 u / h`` with
the Smagorinsky viscosity of that strain, about 200 Pa against the 10-20 Pa of the log law: the
side walls then brake the water about ten times too hard (a friction slope of about 0.1 m/m in
the 0.3 m flume). The wall model instead takes the stress from the log law at the first face,
a distance ``y = h / 2`` from the wall (Schumann 1975; Piomelli & Balaras 2002):

    U / u* = (1 / kappa) ln(y / z0),    z0 = k_s / 30 + nu / (9 u*),                 (1)

which is the smooth law ``U/u* = 2.44 ln(y u*/nu) + 5.4`` for ``k_s = 0`` and the rough law
``U/u* = 2.44 ln(y / k_s) + 8.3`` for ``k_s >> nu / u*`` (the hydraulically smooth-to-rough
transition of Christoffersen & Jonsson 1985); below ``y+ = y u*/nu = 11`` the viscous sublayer
``u* = sqrt(nu U / y)`` holds. The wall-adjacent momentum cell of a tangential component then
gets the acceleration ``-u*^2 sign(U) / h`` (the stress ``rho u*^2`` over its width ``h``; the
ghost velocity is that of a free-slip wall, so the resolved stress at the wall is zero and the
Smagorinsky viscosity sees no spurious wall strain). Each tangential component is taken on its
own (``U`` its own magnitude), which is exact for flow along one wall direction.

References
----------
Schumann, U. (1975), J. Comput. Phys. 18, 376-404.
Christoffersen, J. B. & Jonsson, I. G. (1985), Ocean Eng. 12, 387-423.
Piomelli, U. & Balaras, E. (2002), Annu. Rev. Fluid Mech. 34, 349-374.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["KAPPA", "SUBLAYER_Y_PLUS", "friction_velocity"]

FloatArray = npt.NDArray[np.float64]
#: von Karman's constant.
KAPPA = 0.41
#: y+ below which the viscous sublayer (U = u*^2 y / nu) replaces the log law.
SUBLAYER_Y_PLUS = 11.0
_ITERATIONS = 12


def friction_velocity(speed: npt.ArrayLike, distance: float, nu: npt.ArrayLike, roughness: float) -> FloatArray:
    """u* (m/s) of Eq. (1) for the speed ``speed`` (m/s, >= 0) at ``distance`` (m) from the wall.

    Parameters
    ----------
    speed : array
        Tangential speed at the first face (m/s).
    distance : float
        Its distance from the wall (m).
    nu : array or float
        Molecular kinematic viscosity there (m2/s).
    roughness : float
        Equivalent sand roughness k_s (m); 0 for a smooth wall.

    Notes
    -----
    The fixed point ``u* = kappa U / ln(y / z0(u*))`` converges from the sublayer value (its
    derivative is ``1 / ln(y / z0)``, below 0.5 in the log region); ``ln(y/z0)`` is kept at or
    above 1 (a roughness above ``30 y / e`` gives the fully rough ``u* = kappa U``).
    """
    u = np.abs(np.asarray(speed, dtype=np.float64))
    nu = np.broadcast_to(np.asarray(nu, dtype=np.float64), u.shape)
    y = float(distance)
    laminar = np.sqrt(nu * u / y)
    ustar = np.maximum(laminar, 1e-12)
    for _ in range(_ITERATIONS):
        z0 = roughness / 30.0 + nu / (9.0 * ustar)
        ustar = np.maximum(KAPPA * u / np.maximum(np.log(y / z0), 1.0), 1e-12)
    sublayer = (y * ustar / nu < SUBLAYER_Y_PLUS) & (roughness * ustar / nu < 5.0)  # smooth regime
    return np.where(sublayer | (u == 0.0), laminar, ustar)
