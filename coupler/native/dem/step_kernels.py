"""One DEM time step of clumps, fused so that many steps run without leaving numba.

Order of operations of a step (velocity Verlet, kick-drift-kick):

1. half kick with the forces of the previous step: ``v += dt/2 (F/m + g)``,
   ``omega* += dt/2 I*^-1 N*`` (A.3.186-A.3.187), F = contact + held external force;
2. drift: ``x += dt v``; torque-free rotation of ``q, omega*`` (A.3.148, A.3.189-A.3.192);
3. periodic wrap of the centres of mass; bodies whose centre crossed an outflow or open
   face get ``exit_time`` and are frozen (no motion, no contacts);
4. sphere centres rebuilt from the poses (A.3.193-A.3.194);
5. Verlet list rebuilt once the largest sphere displacements of two bodies since the last
   build add up to more than the skin (or a body exited): a pair left out of the list was
   ``r_i + r_j + skin`` apart or more, so it cannot touch before (spheres of one body are
   never paired; the usual rule is twice the largest displacement: 103 rebuilds against 91
   over 1500 steps of the settling benchmark pour); the list only ever holds more pairs than
   touch, so the trajectory does not depend on when it is rebuilt; contact histories
   (tangential and normal step state) carried over;
6. contact forces at the new positions, with the end-of-step velocities predicted from
   the half-step ones and the previous forces (:func:`predict_velocity`); the normal force
   is the step impulse of :func:`~coupler.native.dem.contact_kernels.normal_force_step`
   (exact restitution of the linear spring-dashpot whatever the onset phase);
7. second half kick with the new forces.

Pure numba (arrays and scalars only).
"""

import numpy as np
from numba import njit, prange

from .clumps_kernels import (
    BLOCK,
    drift_block,
    kick_block,
    omega_world_block,
    predict_block,
    rebuild_block_spheres,
)
from .contact_kernels import body_contact_sum, gather_body_forces, sphere_pair_forces
from .neighbours_kernels import (
    bitonic_argsort,
    build_verlet_list,
    cell_keys,
    cell_starts,
    counting_argsort,
    reverse_list,
    transfer_history,
)

__all__ = ["rebuild_lists", "compute_forces", "update_bodies", "advance"]


@njit(cache=True)
def rebuild_lists(sphere_position, sphere_radius, sphere_body, n_moving, active,
                  grid_lower, cell_size, n_cells, box_length, periodic, skin, use_bitonic,
                  old_start, old_neighbour, old_shear):
    """Cell lists (sorted cell ids), Verlet list, transferred history, transposed list.

    Returns
    -------
    tuple
        ``(row_start, neighbour, shear, reverse_start, reverse_pair)``.
    """
    n_all = sphere_position.shape[0]
    include = np.empty(n_all, dtype=np.bool_)
    for s in range(n_all):
        b = sphere_body[s]
        include[s] = b < 0 or active[b]
    keys = cell_keys(sphere_position, include, grid_lower, cell_size, n_cells, box_length, periodic)
    total = n_cells[0] * n_cells[1] * n_cells[2]
    if use_bitonic:
        order = bitonic_argsort(keys)
    else:
        order = counting_argsort(keys, total + 1)
    start = cell_starts(keys, order, total)
    row_start, neighbour = build_verlet_list(sphere_position, sphere_radius, sphere_body, n_moving, include,
                                             keys, order, start, n_cells, box_length, periodic, skin)
    shear = np.zeros((neighbour.shape[0], old_shear.shape[1]))
    if old_start.shape[0] == row_start.shape[0]:
        transfer_history(old_start, old_neighbour, old_shear, row_start, neighbour, shear)
    reverse_start, reverse_pair = reverse_list(row_start, neighbour, n_all)
    return row_start, neighbour, shear, reverse_start, reverse_pair


@njit(cache=True)
def compute_forces(body_sphere_start, sphere_position, sphere_radius, sphere_body, n_moving,
                   position, velocity, omega, mass, active,
                   row_start, neighbour, shear, pair_force, pair_torque_arm, in_contact,
                   reverse_start, reverse_pair,
                   wall_point, wall_normal, wall_mu, wall_shear, wall_force, wall_touch,
                   box_length, periodic, dt, model, kn, kt, damping, e_star, g_star, mu,
                   body_force, body_torque, inertia, mu_roll, cap):
    """Contact forces and torques on all bodies (pairs, then per-body gather with walls).

    ``cap`` is the Coulomb cap variant (0 total, 1 spring), see
    :func:`coupler.native.dem.contact_kernels.contact_force`.
    """
    sphere_pair_forces(sphere_position, sphere_radius, sphere_body, n_moving,
                       position, velocity, omega, mass, active,
                       row_start, neighbour, shear, pair_force, pair_torque_arm, in_contact,
                       box_length, periodic, dt, model, kn, kt, damping, e_star, g_star, mu, inertia, mu_roll,
                       cap)
    gather_body_forces(body_sphere_start, sphere_position, sphere_radius,
                       position, velocity, omega, mass, active,
                       row_start, reverse_start, reverse_pair, pair_force, pair_torque_arm, in_contact,
                       wall_point, wall_normal, wall_mu, wall_shear, wall_force, wall_touch, dt,
                       model, kn, kt, damping, e_star, g_star, body_force, body_torque, inertia, mu_roll, cap)


@njit(cache=True, parallel=True)
def update_bodies(finish, start, dt, exit_time_new,
                  position, quaternion, velocity, omega_body, omega, inv_mass, mass, inertia, active, exit_time,
                  body_sphere_start, sphere_offset, sphere_position, sphere_radius,
                  external_force, external_torque, gravity, body_force, body_torque, total_force, total_torque,
                  row_start, reverse_start, reverse_pair, pair_force, pair_torque_arm, in_contact,
                  reference_position, displacement_sq, exited,
                  wall_point, wall_normal, wall_mu, wall_shear, wall_force, wall_touch,
                  grid_lower, box_length, periodic, exit_axis, exit_side, exit_coordinate,
                  model, kn, kt, damping, e_star, g_star, velocity_predicted, omega_predicted, mu_roll, cap):
    """Everything of a step that is local to one body, in one parallel region over the bodies.

    With ``finish``: gather the contact forces of the body (pairs already computed by
    :func:`~coupler.native.dem.contact_kernels.sphere_pair_forces`, walls here, with the
    predicted velocities), second half kick (step 7 of the module notes), world angular
    velocity. With ``start``: the next step's steps 1-4 and the predictor of step 6 (half
    kick, drift, wrap / exit at ``exit_time_new`` (s), sphere centres), the largest squared
    displacement of the body's spheres since ``reference_position`` in
    ``displacement_sq[b]`` (m^2) and ``exited[b]``. Each body touches only its own
    entries, so the result does not depend on the number of threads.
    """
    n_bodies = position.shape[0]
    for chunk in prange((n_bodies + BLOCK - 1) // BLOCK):
        lo = chunk * BLOCK
        hi = min(n_bodies, lo + BLOCK)
        if finish:
            body_contact_sum(lo, hi, body_sphere_start, sphere_position, sphere_radius, position,
                             velocity_predicted, omega_predicted, mass, active, row_start, reverse_start,
                             reverse_pair, pair_force, pair_torque_arm, in_contact, wall_point, wall_normal, wall_mu,
                             wall_shear, wall_force, wall_touch, dt, model, kn, kt, damping, e_star, g_star, inertia,
                             mu_roll, cap, body_force, body_torque)
        _move_block(lo, hi, finish, start, dt, exit_time_new,
                    position, quaternion, velocity, omega_body, omega, inv_mass, inertia, active, exit_time,
                    body_sphere_start, sphere_offset, sphere_position,
                    external_force, external_torque, gravity, body_force, body_torque, total_force, total_torque,
                    reference_position, displacement_sq, exited,
                    grid_lower, box_length, periodic, exit_axis, exit_side, exit_coordinate,
                    velocity_predicted, omega_predicted)


@njit(cache=True)
def _move_block(lo, hi, finish, start, dt, exit_time_new,
                position, quaternion, velocity, omega_body, omega, inv_mass, inertia, active, exit_time,
                body_sphere_start, sphere_offset, sphere_position,
                external_force, external_torque, gravity, body_force, body_torque, total_force, total_torque,
                reference_position, displacement_sq, exited,
                grid_lower, box_length, periodic, exit_axis, exit_side, exit_coordinate,
                velocity_predicted, omega_predicted):  # pragma: no cover - numba
    """The kinematics of :func:`update_bodies` for bodies ``lo:hi`` (one call per block of bodies)."""
    h = 0.5 * dt
    for b in range(lo, hi):
        for c in range(3):
            total_force[b, c] = body_force[b, c] + external_force[b, c]
            total_torque[b, c] = body_torque[b, c] + external_torque[b, c]
        exited[b] = False
        displacement_sq[b] = 0.0
    if finish:
        kick_block(lo, hi, velocity, omega_body, quaternion, total_force, total_torque, inv_mass, inertia, gravity,
                   h, active)
        omega_world_block(lo, hi, quaternion, omega_body, omega)
    if not start:
        return
    kick_block(lo, hi, velocity, omega_body, quaternion, total_force, total_torque, inv_mass, inertia, gravity, h,
               active)
    drift_block(lo, hi, position, velocity, quaternion, omega_body, inertia, dt, active)
    for b in range(lo, hi):
        if not active[b]:
            continue
        for a in range(3):
            if periodic[a]:
                x = position[b, a] - grid_lower[a]
                position[b, a] = grid_lower[a] + x - box_length[a] * np.floor(x / box_length[a])
        for e in range(exit_axis.shape[0]):
            a = exit_axis[e]
            if (exit_side[e] > 0 and position[b, a] > exit_coordinate[e]) or (
                    exit_side[e] < 0 and position[b, a] < exit_coordinate[e]):
                active[b] = False
                exit_time[b] = exit_time_new
                exited[b] = True
                for c in range(3):
                    velocity[b, c] = 0.0
                    omega_body[b, c] = 0.0
                break
    rebuild_block_spheres(lo, hi, position, quaternion, body_sphere_start, sphere_offset, sphere_position)
    for b in range(lo, hi):
        worst = 0.0
        for s in range(body_sphere_start[b], body_sphere_start[b + 1]):
            d2 = 0.0
            for a in range(3):
                d = sphere_position[s, a] - reference_position[s, a]
                if periodic[a]:
                    d -= box_length[a] * np.floor(d / box_length[a] + 0.5)
                d2 += d * d
            worst = max(worst, d2)
        displacement_sq[b] = worst
    predict_block(lo, hi, velocity, omega_body, quaternion, total_force, total_torque, inv_mass, inertia, gravity, h,
                  active, velocity_predicted, omega_predicted)


@njit(cache=True)
def advance(n_steps, dt, time,
            position, quaternion, velocity, omega_body, omega, inv_mass, mass, inertia, active, exit_time,
            body_sphere_start, sphere_body, sphere_offset, sphere_position, sphere_radius, n_moving,
            external_force, external_torque, gravity, body_force, body_torque, total_force, total_torque,
            row_start, neighbour, shear, pair_force, pair_torque_arm, in_contact, reverse_start, reverse_pair,
            reference_position,
            wall_point, wall_normal, wall_mu, wall_shear, wall_force, wall_touch,
            grid_lower, cell_size, n_cells, box_length, periodic, skin, use_bitonic,
            exit_axis, exit_side, exit_coordinate,
            model, kn, kt, damping, e_star, g_star, mu, velocity_predicted, omega_predicted, mu_roll, cap):
    """Advance the clumps by ``n_steps`` steps of ``dt`` (s) from ``time`` (s); see module notes.

    Arrays are updated in place. ``body_force``/``body_torque`` must hold the contact
    forces at the start (from :func:`compute_forces`) and hold those of the end on return.

    Two parallel regions per step (each region costs a thread wake-up and join): the pair
    forces over the spheres, and :func:`update_bodies` over the bodies, which fuses the
    end of one step with the start of the next. Between them a serial check of the
    displacements decides on a list rebuild (the two largest body displacements against
    the skin, module notes step 5).

    Returns
    -------
    tuple
        The possibly rebuilt list arrays ``(row_start, neighbour, shear, pair_force,
        pair_torque_arm, in_contact, reverse_start, reverse_pair)`` and the number of rebuilds.
    """
    n_bodies = position.shape[0]
    n_rebuilds = 0
    displacement_sq = np.zeros(n_bodies)
    exited = np.zeros(n_bodies, dtype=np.bool_)
    update_bodies(False, True, dt, time + dt,
                  position, quaternion, velocity, omega_body, omega, inv_mass, mass, inertia, active, exit_time,
                  body_sphere_start, sphere_offset, sphere_position, sphere_radius,
                  external_force, external_torque, gravity, body_force, body_torque, total_force, total_torque,
                  row_start, reverse_start, reverse_pair, pair_force, pair_torque_arm, in_contact,
                  reference_position, displacement_sq, exited,
                  wall_point, wall_normal, wall_mu, wall_shear, wall_force, wall_touch,
                  grid_lower, box_length, periodic, exit_axis, exit_side, exit_coordinate,
                  model, kn, kt, damping, e_star, g_star, velocity_predicted, omega_predicted, mu_roll, cap)
    for step in range(n_steps):
        any_exit = False
        worst = 0.0
        second = 0.0
        for b in range(n_bodies):
            if exited[b]:
                any_exit = True
            d2 = displacement_sq[b]
            if d2 > second:
                if d2 > worst:
                    second = worst
                    worst = d2
                else:
                    second = d2
        if any_exit or np.sqrt(worst) + np.sqrt(second) > skin:
            row_start, neighbour, shear, reverse_start, reverse_pair = rebuild_lists(
                sphere_position, sphere_radius, sphere_body, n_moving, active,
                grid_lower, cell_size, n_cells, box_length, periodic, skin, use_bitonic,
                row_start, neighbour, shear)
            k = neighbour.shape[0]
            pair_force = np.zeros((k, 3))
            pair_torque_arm = np.zeros((k, 8))
            in_contact = np.zeros(k, dtype=np.bool_)
            reference_position[:, :] = sphere_position[:n_moving]
            n_rebuilds += 1
        sphere_pair_forces(sphere_position, sphere_radius, sphere_body, n_moving,
                           position, velocity_predicted, omega_predicted, mass, active,
                           row_start, neighbour, shear, pair_force, pair_torque_arm, in_contact,
                           box_length, periodic, dt, model, kn, kt, damping, e_star, g_star, mu, inertia, mu_roll,
                           cap)
        update_bodies(True, step < n_steps - 1, dt, time + (step + 2) * dt,
                      position, quaternion, velocity, omega_body, omega, inv_mass, mass, inertia, active, exit_time,
                      body_sphere_start, sphere_offset, sphere_position, sphere_radius,
                      external_force, external_torque, gravity, body_force, body_torque, total_force, total_torque,
                      row_start, reverse_start, reverse_pair, pair_force, pair_torque_arm, in_contact,
                      reference_position, displacement_sq, exited,
                      wall_point, wall_normal, wall_mu, wall_shear, wall_force, wall_touch,
                      grid_lower, box_length, periodic, exit_axis, exit_side, exit_coordinate,
                      model, kn, kt, damping, e_star, g_star, velocity_predicted, omega_predicted, mu_roll, cap)
    return (row_start, neighbour, shear, pair_force, pair_torque_arm, in_contact, reverse_start, reverse_pair,
            n_rebuilds)
