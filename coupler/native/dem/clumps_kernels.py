"""Rigid-clump kinematics: sphere positions from the pose, kicks, drift and free rotation.

Pure numba kernels (arrays and scalars only). The orientation is a unit quaternion
``q`` (scalar first, body -> world); the rotational state is the body-frame angular
velocity ``omega*`` of the thesis (A.3.148), stored per body in principal axes.

Notes
-----
Translation is velocity Verlet (kick-drift-kick), second order. Rotation follows the
body-frame Euler equations (A.3.148)

    d omega*/dt = I*^-1 (N* - omega* x I* omega*)

split into a torque kick (the torque taken to the body frame with the quaternion,
A.3.186, then integrated, A.3.187) and the torque-free part. The torque-free part is
integrated by the symmetric splitting of Dullweber, Leimkuhler & McLachlan (1997):
rotations about the principal axes 1, 2, 3, 2, 1 (half, half, full, half, half step).
Each sub-rotation solves the Euler equations exactly for the Hamiltonian part
``(I_k omega*_k)^2 / (2 I_k)`` and updates the orientation with the thesis's quaternion
increment ``(cos(theta/2), sin(theta/2) p)``, ``theta = omega*_k h`` (A.3.189-A.3.192),
here composed on the body side (``q <- q q_k``, the same as ``q <- q_{n+1} q`` with the
world-frame axis ``p = q e_k q^*``), and renormalised. The scheme conserves |L| and the
world-frame L exactly (up to round-off) and keeps the kinetic energy error bounded
(O(dt^2), no drift).

References
----------
Thesis appendix A.3.5, Eqs. (A.3.148), (A.3.184)-(A.3.194).
Dullweber, A., Leimkuhler, B., McLachlan, R. (1997). Symplectic splitting methods for
rigid body molecular dynamics. J. Chem. Phys. 107, 5840.
"""

import numpy as np
from numba import njit, prange

from .quaternion_kernels import (
    quat_multiply,
    quat_normalise,
    quat_rotate,
    quat_rotate_inverse,
)

__all__ = [
    "rebuild_sphere_positions",
    "kick",
    "drift",
    "rotate_free",
    "omega_world",
]


@njit(cache=True, parallel=True)
def rebuild_sphere_positions(position, quaternion, sphere_body, sphere_offset, sphere_position):
    """Sphere centres from the body pose: ``r_i = r_G + q r_i* q^*`` (A.3.193-A.3.194).

    Parameters
    ----------
    position : (N, 3) float64, m
        Centres of mass.
    quaternion : (N, 4) float64
        Orientation, scalar first, body -> world.
    sphere_body : (S,) int64
        Body of each sphere.
    sphere_offset : (S, 3) float64, m
        Sphere centre in the body (principal) frame, relative to the centre of mass.
    sphere_position : (S, 3) float64, m
        Output, world sphere centres (overwritten).
    """
    for s in prange(sphere_body.shape[0]):
        b = sphere_body[s]
        q = quaternion[b]
        dx, dy, dz = quat_rotate(q[0], q[1], q[2], q[3],
                                 sphere_offset[s, 0], sphere_offset[s, 1], sphere_offset[s, 2])
        sphere_position[s, 0] = position[b, 0] + dx
        sphere_position[s, 1] = position[b, 1] + dy
        sphere_position[s, 2] = position[b, 2] + dz


@njit(cache=True)
def _rotate_axis(q, pi_body, axis, angle):  # pragma: no cover - numba
    """Exact torque-free sub-flow about principal axis ``axis`` by ``angle`` (rad)."""
    c = np.cos(angle)
    s = np.sin(angle)
    a = (axis + 1) % 3
    b = (axis + 2) % 3
    # body angular momentum rotates by -angle about e_axis (dPi/dt = Pi x omega)
    pa = pi_body[a]
    pb = pi_body[b]
    pi_body[a] = c * pa + s * pb
    pi_body[b] = -s * pa + c * pb
    # orientation: the body turns by +angle about its own axis (A.3.189-A.3.192)
    h0 = np.cos(0.5 * angle)
    hs = np.sin(0.5 * angle)
    h1 = hs if axis == 0 else 0.0
    h2 = hs if axis == 1 else 0.0
    h3 = hs if axis == 2 else 0.0
    r0, r1, r2, r3 = quat_multiply(q[0], q[1], q[2], q[3], h0, h1, h2, h3)
    q[0] = r0
    q[1] = r1
    q[2] = r2
    q[3] = r3


@njit(cache=True)
def rotate_free(q, omega_body, inertia, dt):  # pragma: no cover - numba
    """Torque-free rotation of one body over ``dt`` (s), in place.

    Parameters
    ----------
    q : (4,) float64
        Orientation (scalar first), updated and renormalised.
    omega_body : (3,) float64, rad/s
        Body-frame angular velocity omega*, updated.
    inertia : (3,) float64, kg m^2
        Principal moments I*.
    dt : float
        Time step, s.
    """
    pi_body = np.empty(3)
    for k in range(3):
        pi_body[k] = inertia[k] * omega_body[k]
    h = 0.5 * dt
    _rotate_axis(q, pi_body, 0, pi_body[0] / inertia[0] * h)
    _rotate_axis(q, pi_body, 1, pi_body[1] / inertia[1] * h)
    _rotate_axis(q, pi_body, 2, pi_body[2] / inertia[2] * dt)
    _rotate_axis(q, pi_body, 1, pi_body[1] / inertia[1] * h)
    _rotate_axis(q, pi_body, 0, pi_body[0] / inertia[0] * h)
    q0, q1, q2, q3 = quat_normalise(q[0], q[1], q[2], q[3])
    q[0] = q0
    q[1] = q1
    q[2] = q2
    q[3] = q3
    for k in range(3):
        omega_body[k] = pi_body[k] / inertia[k]


@njit(cache=True, parallel=True)
def kick(velocity, omega_body, quaternion, force, torque, inv_mass, inertia, gravity, h, active):
    """Half-step kick: ``v += h (F/m + g)``, ``omega* += h I*^-1 N*`` (A.3.186-A.3.187).

    Parameters
    ----------
    velocity : (N, 3) float64, m/s
    omega_body : (N, 3) float64, rad/s
    quaternion : (N, 4) float64
    force : (N, 3) float64, N
        Total force on each body except gravity (contact + external), world frame.
    torque : (N, 3) float64, N m
        Total torque about the centre of mass, world frame.
    inv_mass : (N,) float64, 1/kg
    inertia : (N, 3) float64, kg m^2
    gravity : (3,) float64, m/s^2
    h : float
        Kick length, s (half the time step).
    active : (N,) bool
        Bodies still in the domain; exited bodies are frozen.
    """
    for b in prange(velocity.shape[0]):
        if not active[b]:
            continue
        for k in range(3):
            velocity[b, k] += h * (force[b, k] * inv_mass[b] + gravity[k])
        q = quaternion[b]
        tx, ty, tz = quat_rotate_inverse(q[0], q[1], q[2], q[3], torque[b, 0], torque[b, 1], torque[b, 2])
        omega_body[b, 0] += h * tx / inertia[b, 0]
        omega_body[b, 1] += h * ty / inertia[b, 1]
        omega_body[b, 2] += h * tz / inertia[b, 2]


@njit(cache=True, parallel=True)
def drift(position, velocity, quaternion, omega_body, inertia, dt, active):
    """Drift over ``dt`` (s): ``x += dt v`` and the torque-free rotation (see module notes)."""
    for b in prange(position.shape[0]):
        if not active[b]:
            continue
        for k in range(3):
            position[b, k] += dt * velocity[b, k]
        rotate_free(quaternion[b], omega_body[b], inertia[b], dt)


@njit(cache=True, parallel=True)
def omega_world(quaternion, omega_body, out):
    """World-frame angular velocity ``omega = q omega* q^*`` (A.3.188), written to ``out``."""
    for b in prange(quaternion.shape[0]):
        q = quaternion[b]
        wx, wy, wz = quat_rotate(q[0], q[1], q[2], q[3], omega_body[b, 0], omega_body[b, 1], omega_body[b, 2])
        out[b, 0] = wx
        out[b, 1] = wy
        out[b, 2] = wz


@njit(cache=True, parallel=True)
def predict_velocity(velocity, omega_body, quaternion, force, torque, inv_mass, inertia, gravity, h, active,
                     velocity_out, omega_out):
    """Velocities at the end of the step predicted from the half-step ones and the previous forces.

    ``v* = v^(n+1/2) + h (F^n/m + g)``, ``omega* = q (omega*^(n+1/2) + h I*^-1 N*^n) q^*`` (world).
    The contact dashpots and the tangential increments use these instead of the half-step
    velocities: a half-step lag in the dashpot velocity makes the restitution of a
    contact resolved with 20 steps several percent too low; the predictor removes
    that first-order error.
    """
    for b in prange(velocity.shape[0]):
        q = quaternion[b]
        if not active[b]:
            for k in range(3):
                velocity_out[b, k] = 0.0
                omega_out[b, k] = 0.0
            continue
        for k in range(3):
            velocity_out[b, k] = velocity[b, k] + h * (force[b, k] * inv_mass[b] + gravity[k])
        tx, ty, tz = quat_rotate_inverse(q[0], q[1], q[2], q[3], torque[b, 0], torque[b, 1], torque[b, 2])
        wx, wy, wz = quat_rotate(q[0], q[1], q[2], q[3],
                                 omega_body[b, 0] + h * tx / inertia[b, 0],
                                 omega_body[b, 1] + h * ty / inertia[b, 1],
                                 omega_body[b, 2] + h * tz / inertia[b, 2])
        omega_out[b, 0] = wx
        omega_out[b, 1] = wy
        omega_out[b, 2] = wz
