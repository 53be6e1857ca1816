"""Warp kernels of the differentiable hop: parameters -> initial state, rotor speeds -> thrust and power, rotor
wrench, path penalties and the scalar loss. Every kernel writes fresh entries (one row per step), so a ``wp.Tape``
over the whole hop can be replayed backwards.

Decision vector ``params`` (float32, length ``2 n_ctrl + N_STATE``), the layout of
:mod:`hopnewton.tools.optimal.problem`:
    params[g * n_ctrl + c]   s = sqrt(throttle) of rotor group g (0 front, 1 back) in control step c, in [0, 1]
    params[2 n_ctrl + k]     the apex state: pitch [rad], pitch rate [rad/s], v_x [m/s], omega_front / omega_max,
                             omega_back / omega_max (rotor speeds at the apex, the lagged motor state)
"""

from __future__ import annotations

import warp as wp

from hopnewton.physics.motor import MotorParams, electrical_power, first_order_lag, rotor_thrust
from hopnewton.physics.sim import rotor_wrench

N_STATE = 5  # apex pitch, pitch rate, v_x, omega_front, omega_back
N_RESIDUALS = wp.constant(10)
RESIDUAL_NAMES = (
    "z",  # apex height at the end minus the target [m]
    "vz",  # vertical speed at the end [m/s] (0 at an apex)
    "vx",  # forward speed at the end minus at the start [m/s]
    "pitch",  # pitch at the end minus at the start [rad]
    "pitch_rate",  # [rad/s]
    "leg_q",  # leg compression at the end [m] (0 at the start)
    "leg_qd",  # [m/s]
    "omega_front",  # rotor speed at the end minus at the start, / omega_max
    "omega_back",
    "vx_mean",  # (x_end - x_start) / T minus the commanded speed [m/s]
)


@wp.kernel
def init_state_kernel(
    params: wp.array[float],
    n_ctrl: int,
    z0_m: float,
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    rotor_group: wp.array[wp.int32],
    omega_max: float,
    omega0: wp.array2d[float],
):
    """The apex state from the decision vector: body at (0, 0, z0), pitched about y, leg at rest; rotor speeds."""
    base = 2 * n_ctrl
    half = 0.5 * params[base + 0]
    joint_q[0] = 0.0
    joint_q[1] = 0.0
    joint_q[2] = z0_m
    joint_q[3] = 0.0
    joint_q[4] = wp.sin(half)
    joint_q[5] = 0.0
    joint_q[6] = wp.cos(half)
    joint_q[7] = 0.0
    joint_qd[0] = params[base + 2]
    joint_qd[1] = 0.0
    joint_qd[2] = 0.0
    joint_qd[3] = 0.0
    joint_qd[4] = params[base + 1]
    joint_qd[5] = 0.0
    joint_qd[6] = 0.0
    for i in range(4):
        omega0[0, i] = omega_max * params[base + 3 + rotor_group[i]]


@wp.kernel
def motor_step_kernel(
    params: wp.array[float],
    n_ctrl: int,
    ctrl: int,
    rotor_group: wp.array[wp.int32],
    motor: MotorParams,
    alpha: float,
    dt_s: float,
    omega_in: wp.array2d[float],
    omega_out: wp.array2d[float],
    thrust_n: wp.array2d[float],
    p_elec_w: wp.array2d[float],
    energy_j: wp.array[float],
):
    """One 1 ms motor step of the four rotors (one thread per rotor), as ``motor_substep_kernel`` of the env.

    The command is omega_cmd = omega_max s with s = sqrt(throttle): the motor model's omega_max sqrt(u) with
    u = s^2, written without the square root so its derivative stays finite at zero throttle.
    Shapes: omega_in, omega_out, thrust_n, p_elec_w (1, 4) rows of this step; energy_j (1,) += sum P_elec dt.
    """
    i = wp.tid()
    s = wp.clamp(params[rotor_group[i] * n_ctrl + ctrl], 0.0, 1.0)
    omega = first_order_lag(omega_in[0, i], motor.omega_max * s, alpha)
    omega_out[0, i] = omega
    thrust_n[0, i] = rotor_thrust(omega, motor)
    p = electrical_power(omega, motor)
    p_elec_w[0, i] = p
    wp.atomic_add(energy_j, 0, p * dt_s)


@wp.kernel
def rotor_wrench_kernel(
    joint_q: wp.array[float],
    thrust_n: wp.array2d[float],
    rotor_pos_b: wp.array[wp.vec3],
    rotor_spin: wp.array[float],
    k_yaw: float,
    body_f: wp.array[wp.spatial_vector],
):
    """The four rotor wrenches on the body (body 0), from the FREE joint's pose (the body frame, COM at its origin).

    Reads joint_q rather than body_q: Featherstone rewrites the input state's body_q from joint_q inside its step,
    so joint_q is the coordinate the step differentiates.
    """
    pos = wp.vec3(joint_q[0], joint_q[1], joint_q[2])
    rot = wp.quat(joint_q[3], joint_q[4], joint_q[5], joint_q[6])
    force = wp.vec3(0.0)
    torque = wp.vec3(0.0)
    for i in range(4):
        f, t = rotor_wrench(rot, pos, pos, rotor_pos_b[i], rotor_spin[i], thrust_n[0, i], k_yaw)
        force += f
        torque += t
    body_f[0] = wp.spatial_vector(force, torque)


@wp.kernel
def path_penalty_kernel(
    joint_q: wp.array[float],
    cos_max_tilt: float,
    min_height_m: float,
    dt_s: float,
    penalty: wp.array[float],
):
    """+= (cos_max_tilt - R_zz)_+^2 dt + (min_height - z)_+^2 dt: the env's tilt and low-body terminations, soft."""
    rot = wp.quat(joint_q[3], joint_q[4], joint_q[5], joint_q[6])
    r_zz = wp.quat_rotate(rot, wp.vec3(0.0, 0.0, 1.0))[2]
    tilt = wp.max(cos_max_tilt - r_zz, 0.0)
    low = wp.max(min_height_m - joint_q[2], 0.0)
    wp.atomic_add(penalty, 0, (tilt * tilt + low * low) * dt_s)


@wp.kernel
def loss_kernel(
    params: wp.array[float],
    n_ctrl: int,
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    omega_end: wp.array2d[float],
    rotor_group: wp.array[wp.int32],
    omega_max: float,
    z0_m: float,
    vx_cmd_m_s: float,
    period_s: float,
    energy_j: wp.array[float],
    penalty: wp.array[float],
    weights: wp.array[float],
    residual: wp.array[float],
    loss: wp.array[float],
):
    """loss = E / T + sum_k weights[k] residual_k^2 + weights[N_RESIDUALS] * path penalty.

    The residuals (RESIDUAL_NAMES) compare the state one period later with the apex state the period starts from.
    """
    base = 2 * n_ctrl
    rot = wp.quat(joint_q[3], joint_q[4], joint_q[5], joint_q[6])
    om_f = float(0.0)
    om_b = float(0.0)
    for i in range(4):
        if rotor_group[i] == 0:
            om_f += 0.5 * omega_end[0, i] / omega_max
        else:
            om_b += 0.5 * omega_end[0, i] / omega_max
    r0 = joint_q[2] - z0_m
    r1 = joint_qd[2]
    r2 = joint_qd[0] - params[base + 2]
    r3 = wp.quat_to_rpy(rot)[1] - params[base + 0]  # theta_y of euler_zyx (Warp's formula is the same)
    r4 = joint_qd[4] - params[base + 1]
    r5 = joint_q[7]
    r6 = joint_qd[6]
    r7 = om_f - params[base + 3]
    r8 = om_b - params[base + 4]
    r9 = joint_q[0] / period_s - vx_cmd_m_s
    residual[0] = r0
    residual[1] = r1
    residual[2] = r2
    residual[3] = r3
    residual[4] = r4
    residual[5] = r5
    residual[6] = r6
    residual[7] = r7
    residual[8] = r8
    residual[9] = r9
    total = energy_j[0] / period_s + weights[N_RESIDUALS] * penalty[0]
    total += weights[0] * r0 * r0 + weights[1] * r1 * r1 + weights[2] * r2 * r2 + weights[3] * r3 * r3
    total += weights[4] * r4 * r4 + weights[5] * r5 * r5 + weights[6] * r6 * r6 + weights[7] * r7 * r7
    total += weights[8] * r8 * r8 + weights[9] * r9 * r9
    loss[0] = total


@wp.kernel
def restore_body_f_ext_kernel(
    body_q_com: wp.array[wp.transform],
    body_solve_origin: wp.array[wp.vec3],
    body_f_ext: wp.array[wp.spatial_vector],
):
    """Undo, in the backward pass, the in-place rewrite of Featherstone's external wrench buffer (Newton 1.8).

    ``eval_rigid_tau`` reads ``body_f_ext[b]`` = (f, tau) at the COM and overwrites it with
    -(f, tau + x_com_s x f). Its adjoint replays the kernel from the overwritten value, so the derivatives with
    respect to the body position come out with f of the wrong sign (the rotor thrust and the foot's contact force
    both go through this buffer). Run just before that adjoint, this restores (f, tau), the value the forward read.
    """
    b = wp.tid()
    shifted = body_f_ext[b]
    force = -wp.spatial_top(shifted)
    x_com_s = wp.transform_get_translation(body_q_com[b]) - body_solve_origin[b]
    body_f_ext[b] = wp.spatial_vector(force, -wp.spatial_bottom(shifted) - wp.cross(x_com_s, force))


@wp.kernel
def foot_contact_kernel(
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    leg_rest_m: float,
    foot_radius_m: float,
    ke: float,
    kd: float,
    kf: float,
    mu: float,
    ramp_m: float,
    body_f: wp.array[wp.spatial_vector],
):
    """The foot sphere on the ground plane z = 0: Newton's penalty law with the damper faded in over ``ramp_m``.

    Newton's ``eval_body_contact``: f_n = ke d + kd max(-v_n, 0), friction kf v_t capped at mu f_n. Its damper
    switches on at full strength the step the foot first penetrates, a jump of up to kd v_td (23 N at 2.3 m/s) that
    makes the hop's loss jump when a parameter moves the touchdown by one step. Here the damper grows as
    kd min(d / ramp_m, 1): the same law beyond 1 mm of penetration, continuous at touchdown.
    The foot pose comes from the joint coordinates (body pose, leg compression q: the foot centre sits at
    (0, 0, -(L0 - q)) in the body frame), the wrench goes onto the foot (body 1) at its centre, world frame.
    """
    pos = wp.vec3(joint_q[0], joint_q[1], joint_q[2])
    rot = wp.quat(joint_q[3], joint_q[4], joint_q[5], joint_q[6])
    r_foot = wp.quat_rotate(rot, wp.vec3(0.0, 0.0, -(leg_rest_m - joint_q[7])))
    v_body = wp.vec3(joint_qd[0], joint_qd[1], joint_qd[2])
    omega = wp.vec3(joint_qd[3], joint_qd[4], joint_qd[5])
    v_foot = v_body + wp.cross(omega, r_foot) + wp.quat_rotate(rot, wp.vec3(0.0, 0.0, joint_qd[6]))
    d = foot_radius_m - (pos[2] + r_foot[2])  # penetration [m]
    f = wp.vec3(0.0)
    if d > 0.0:
        r_c = wp.vec3(0.0, 0.0, -foot_radius_m)
        v_c = v_foot + wp.cross(omega, r_c)
        fade = wp.min(d / ramp_m, 1.0)
        f_n = ke * d + kd * fade * wp.max(-v_c[2], 0.0)
        v_t = wp.vec3(v_c[0], v_c[1], 0.0)
        f_t = -kf * v_t
        limit = mu * f_n
        speed_sq = wp.dot(v_t, v_t)
        if speed_sq * kf * kf > limit * limit:
            f_t = -v_t * (limit / wp.sqrt(speed_sq))
        f = wp.vec3(0.0, 0.0, f_n) + f_t
        body_f[1] = wp.spatial_vector(f, wp.cross(r_c, f))
