"""Quaternion algebra for clump orientation (scalar-first, body -> world).

Pure numba functions on arrays and scalars only.

References
----------
Thesis appendix A.3.5, Eqs. (A.3.184)-(A.3.194).
"""

import numpy as np
from numba import njit

__all__ = [
    "quat_multiply",
    "quat_rotate",
    "quat_rotate_inverse",
    "quat_from_rotation_vector",
    "quat_normalise",
]


@njit(cache=True)
def quat_multiply(a0, a1, a2, a3, b0, b1, b2, b3):  # pragma: no cover - numba
    """Hamilton product ``a b`` of two quaternions given by components.

    Returns the four components of the product (scalar first).
    """
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    )


@njit(cache=True)
def quat_rotate(q0, q1, q2, q3, x, y, z):  # pragma: no cover - numba
    """Rotate the body-frame vector ``(x, y, z)`` to the world: ``q r* q^*`` (A.3.193).

    Uses the expanded form ``r + 2 q0 (u x r) + 2 u x (u x r)`` with ``u = (q1, q2, q3)``.
    """
    tx = 2.0 * (q2 * z - q3 * y)
    ty = 2.0 * (q3 * x - q1 * z)
    tz = 2.0 * (q1 * y - q2 * x)
    return (
        x + q0 * tx + (q2 * tz - q3 * ty),
        y + q0 * ty + (q3 * tx - q1 * tz),
        z + q0 * tz + (q1 * ty - q2 * tx),
    )


@njit(cache=True)
def quat_rotate_inverse(q0, q1, q2, q3, x, y, z):  # pragma: no cover - numba
    """Rotate the world vector ``(x, y, z)`` to the body frame: ``q^* r q`` (A.3.186)."""
    return quat_rotate(q0, -q1, -q2, -q3, x, y, z)


@njit(cache=True)
def quat_from_rotation_vector(wx, wy, wz):  # pragma: no cover - numba
    """Quaternion of the rotation by the vector ``phi`` (angle |phi|, axis phi/|phi|).

    ``q = (cos(theta/2), sin(theta/2) p)``, ``theta = |phi|``, ``p = phi/|phi|`` (A.3.189-A.3.192).
    """
    theta = np.sqrt(wx * wx + wy * wy + wz * wz)
    if theta < 1e-300:
        return 1.0, 0.0, 0.0, 0.0
    s = np.sin(0.5 * theta) / theta
    return np.cos(0.5 * theta), s * wx, s * wy, s * wz


@njit(cache=True)
def quat_normalise(q0, q1, q2, q3):  # pragma: no cover - numba
    """Return the quaternion divided by its norm (renormalisation after A.3.192)."""
    inv = 1.0 / np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return q0 * inv, q1 * inv, q2 * inv, q3 * inv
