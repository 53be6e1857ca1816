"""Reward terms of the hopping task (paper Sec. II-D, II-E, Table II) as one Warp kernel + a float64 reference.

Sign convention: every term is written *signed* (penalties are <= 0) and every weight is >= 0, so
``reward = sum_k w_k * term_k`` over ``TERM_NAMES`` with no dt scaling (the paper's per-step SB3 rewards).
The weight of term ``name`` is the ``RewardConfig`` field ``w_<name>``; ``TERM_NAMES`` is the one list that fixes
the column order of the kernel's ``terms`` array, the weight vector and the log keys.

Inputs are per env and in the world frame unless named ``_b``: ``pos_w`` is the body COM position [m],
``quat_w`` the body-to-world rotation (Warp/Newton order x, y, z, w), ``lin_vel_w`` the COM velocity [m/s],
``ang_vel_w`` the angular velocity [rad/s]. The heading is fixed along world +x, so "forward" is world x.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import warp as wp

from hopnewton import G
from hopnewton.physics.motor import NUM_ROTORS
from hopnewton.physics.rotations import euler_zyx, quat_to_matrix
from hopnewton.util.fields import check_numbers

TERM_NAMES: tuple[str, ...] = (
    "manifold",  # exp(-lambda_e (E - z_tgt)^2), E = z + v_z^2 / (2 g) [+ k q^2 / (2 m g)]; eq. (5), (9)
    "naive",  # exp(-lambda_e |z - z_tgt|); the height-tracking ablation
    "phase",  # ReLU(u_bar v_z) [m/s]; eq. (7), (10)
    "waste",  # -P_waste = -sum_i (P_elec_i - P_mech_i) [W]; the paper's efficiency cost, eq. (11)
    "vel_track",  # exp(-((v_x - v_x_cmd)^2 + v_y^2) / sigma_v^2): the commanded planar velocity (v_x_cmd, 0)
    "vel_err",  # -|v_x - v_x_cmd| [m/s]: a linear tracking cost, whose slope does not vanish at the command
    "vel_stride",  # n exp(-e_bar^2 / sigma_v^2) when a stride of n steps with mean v_x - v_x_cmd = e_bar ends, else 0
    "lat_vel",  # -v_y^2 [m^2/s^2]
    "heading",  # -psi^2 [rad^2], psi = yaw of the body x axis from world +x
    "yaw_rate",  # -omega_z^2 [rad^2/s^2], world z
    "upright",  # -(1 - R_zz)
    "action_rate",  # -sum_i (u_i - u_prev_i)^2
    "alive",  # 1
    "termination",  # -1 if terminated this step (not on timeouts), else 0
)
NUM_TERMS = len(TERM_NAMES)
WASTE = wp.constant(TERM_NAMES.index("waste"))
"""The waste term's column (the energy curriculum scales its weight)."""
VEL_ERR = wp.constant(TERM_NAMES.index("vel_err"))
"""The linear speed-error cost's column (the command curriculum can hold its weight at 0, ``vel_err_from_vx``)."""

TermVec = wp.types.vector(length=NUM_TERMS, dtype=wp.float32)
"""One env's terms (or the weights), in ``TERM_NAMES`` order."""


@dataclass
class RewardConfig:
    """Reward weights (all >= 0; the sign lives in the term) and the shape parameters of the bounded terms."""

    RENAMED_FIELDS: ClassVar[dict[str, str]] = {"w_eff": "w_waste"}
    """{old name: new name} of renamed fields: a saved config (config.json) with an old name still loads."""
    ADDED_FIELDS: ClassVar[dict[str, object]] = {
        "waste_by_tracking": False,
        "w_vel_err": 0.0,
        "w_vel_stride": 0.0,
        "stride_max_s": 1.0,
    }
    """{field: the value that trains as before the field existed}: a saved config without the field had it."""

    w_manifold: float = 6.0
    """Energy-manifold reward weight, the paper's w_e (Table II)."""
    lambda_e: float = 30.0
    """Sharpness of the manifold (and naive) kernels [1/m^2] (for naive, [1/m]). Table II has 10, at which a 5 cm
    apex error costs 2.5 % of the manifold reward (0.15 per step, what 0.5 W of waste costs): the apex settled
    6 cm above the target. At 30 the same error costs 7 %."""
    w_naive: float = 0.0
    """Height-tracking ablation; off by default (the hop_forward_naive task sets 6 and w_manifold = 0)."""
    w_phase: float = 5.0
    """Positive-power-flow reward weight, the paper's w_p (Table II)."""
    w_waste: float = 0.3
    """Wasted-power penalty weight [1/W], the paper's w_cost (0.1 in Table II) on P_waste = P_elec - P_mech of
    eq. (11). At 0.1, hovering at z_tgt costs 0.71 per step against the manifold's 6 and is as good as hopping
    (docs/TRAINING.md). Runs before the rename call it ``w_eff``; their config.json loads with a one-line note
    (``RENAMED_FIELDS``)."""
    w_vel_track: float = 3.0
    """Planar-velocity tracking weight (the paper uses such a term but gives no formula or weight). Half of
    w_manifold. At 6 with sigma_v = 0.35, hop_forward flew at 18.7 W after 24M env-steps; at 3 / 0.5 it still
    flies at most commands after 27.5M (docs/TRAINING.md): neither makes it hop at speed within the budget."""
    w_vel_err: float = 0.0
    """Weight of the linear speed-error cost -|v_x - v_x_cmd| [s/m] (off by default; an option beyond the paper for
    the recipe search, docs/TRAINING.md). The Gaussian kernel's slope vanishes at the command, so any power saved
    by running a little slow outweighs its loss; this term's slope is w_vel_err at every error, so it pays to close
    the last 0.1 m/s whenever that costs less than w_vel_err per m/s in waste-weighted power."""
    w_vel_stride: float = 0.0
    """Weight of the stride-averaged tracking term (off by default; an option beyond the paper for the recipe search,
    docs/TRAINING.md). A stride runs from one touchdown to the next (or ``stride_max_s`` without one); when it ends,
    the term pays n exp(-e_bar^2 / sigma_v^2) for its n steps and their mean speed error e_bar, so over time it pays
    what a per-step kernel of the mean error would. The per-step kernel ``vel_track`` is best where most steps are
    on the command: the stance's dip in speed then pulls the mean 0.05-0.07 m/s below it (the committed
    hop_forward at 1.5 and 2 m/s, docs/TRAINING.md); this term is best where the mean is on the command, which is
    what evaluation judges. Like legged_gym's air-time reward it is paid at touchdown, right after the actions that
    made the stride."""
    stride_max_s: float = 1.0
    """The longest stride [s]: a window with no touchdown closes after this long (a policy that flies or hovers is
    judged on 1-s means)."""
    sigma_v: float = 0.5
    """Width of the velocity-tracking kernel [m/s]: the term is exp(-1) = 0.37 at 0.5 m/s error."""
    w_lat_vel: float = 1.0
    """Lateral velocity penalty [s^2/m^2]: -0.25 at 0.5 m/s sideways drift."""
    w_heading: float = 1.0
    """Heading penalty [1/rad^2]: -0.01 at 0.1 rad of yaw. The command is along world +x, and a yawed hopper
    drifts sideways when it pitches forward; the quaternion in the observation shows the yaw."""
    w_yaw_rate: float = 0.2
    """Yaw-rate penalty [s^2/rad^2]: -0.8 at 2 rad/s. At 0.05, CPU training spun the hopper at ~1.2 rad/s (an
    episode-mean omega_z^2 of 1.44 cost 0.07 per step, nothing against the manifold's 6)."""
    w_upright: float = 1.0
    """Tilt penalty: -(1 - cos tilt), mild near upright (0.034 at 15 deg of pitch), 1 at 90 deg."""
    w_action_rate: float = 0.05
    """Action-rate penalty: at most 0.2 for a full 0 -> 1 swing of all four rotors, so burst actuation
    (the behaviour the paper reports) stays cheap while chatter is discouraged."""
    w_alive: float = 0.0
    """Per-step survival bonus; off because the manifold term is already a bounded positive per-step reward."""
    w_termination: float = 5.0
    """Penalty for a failure termination (crash, tilt-over, out of bounds); timeouts are not penalized."""
    phase_stance_only: bool = True
    """Pay the phase term only while the foot is on the ground. The paper's eq. (10) has no gate, but its stated
    intent is energy injection "strictly during stance"; ungated, PPO farms ReLU(u_bar v_z) by climbing under full
    thrust with no ground contact (docs/TRAINING.md, measured). False gives the paper's exact formula."""
    phase_below_manifold_only: bool = True
    """Pay the phase term only while the specific energy is below the target (E < z_tgt): injected work is rewarded
    only where it moves the state toward the manifold, so it can never pay to overshoot it."""
    waste_by_tracking: bool = False
    """Scale the waste term by the tracking term: -P_waste * vel_track, so a policy that runs slower than its
    command saves less by cutting power and saving power cannot pay for running slow (an option beyond the paper,
    for the recipe search; docs/TRAINING.md). False: the paper's -P_waste."""
    manifold_spring_energy: bool = True
    """Add the leg spring's stored energy to the specific energy, E = z + v_z^2/(2 g) + k q^2/(2 m g) (the SLIP
    model's full mechanical energy over m g), so E stays on the manifold through a lossless stance instead of
    dipping by the compression energy. The paper's eq. (5) has no spring term (False)."""

    def __post_init__(self) -> None:
        check_numbers(self, positive=("lambda_e", "sigma_v", "stride_max_s"))

    @classmethod
    def paper(cls) -> RewardConfig:
        """The paper's reward as written: Table II weights (w_cost = 0.1, lambda_e = 10), eq. (5) without the spring
        energy, the phase term of eq. (10) ungated, no heading term. The paper defines no velocity-tracking term:
        this keeps the recipe's planar kernel (w 3, sigma 0.5), and the lateral, yaw-rate, tilt and action-rate
        penalties."""
        return cls(
            lambda_e=10.0,
            w_waste=0.1,
            w_vel_track=3.0,
            sigma_v=0.5,
            w_heading=0.0,
            phase_stance_only=False,
            phase_below_manifold_only=False,
            manifold_spring_energy=False,
        )

    def weights(self) -> dict[str, float]:
        """{term name: weight} in ``TERM_NAMES`` order."""
        return {name: float(getattr(self, f"w_{name}")) for name in TERM_NAMES}


@wp.struct
class RewardWeights:
    """RewardConfig as a kernel argument; build with ``reward_weights``."""

    w: TermVec
    """Weights in TERM_NAMES order."""
    lambda_e: wp.float32
    sigma_v: wp.float32
    f_max_n: wp.float32
    """Maximum thrust of one rotor [N] (MotorConfig.f_max_n), normalizes u_bar."""
    g: wp.float32
    """Gravity [m/s^2] of the specific energy E = z + v_z^2 / (2 g)."""
    phase_stance_only: wp.int32
    phase_below_manifold_only: wp.int32
    spring_energy_per_q2: wp.float32
    """k / (2 m g) [1/m] when RewardConfig.manifold_spring_energy, else 0."""
    waste_by_tracking: wp.int32


def spring_energy_per_q2(cfg: RewardConfig, leg_stiffness_n_m: float, mass_kg: float, g: float) -> float:
    """k / (2 m g) if the manifold counts the spring's energy, else 0."""
    return leg_stiffness_n_m / (2.0 * mass_kg * g) if cfg.manifold_spring_energy else 0.0


def reward_weights(
    cfg: RewardConfig,
    f_max_n: float,
    g: float = G,
    leg_stiffness_n_m: float = 75.0,
    mass_kg: float = 0.099,
) -> RewardWeights:
    """The ``RewardWeights`` struct for ``cfg``, one rotor's max thrust ``f_max_n`` [N] and gravity ``g`` [m/s^2];
    the leg stiffness and nominal mass enter only with ``cfg.manifold_spring_energy``."""
    if not (f_max_n > 0.0 and g > 0.0):
        raise ValueError(f"f_max_n and g must be positive, got {f_max_n!r}, {g!r}")
    rw = RewardWeights()
    rw.w = TermVec(*cfg.weights().values())
    rw.lambda_e = cfg.lambda_e
    rw.sigma_v = cfg.sigma_v
    rw.f_max_n = f_max_n
    rw.g = g
    rw.phase_stance_only = int(cfg.phase_stance_only)
    rw.phase_below_manifold_only = int(cfg.phase_below_manifold_only)
    rw.spring_energy_per_q2 = spring_energy_per_q2(cfg, leg_stiffness_n_m, mass_kg, g)
    rw.waste_by_tracking = int(cfg.waste_by_tracking)
    return rw


# ------------------------------------------------------------------------------------------------- terms


@wp.func
def specific_energy(z: wp.float32, v_z: wp.float32, g: wp.float32) -> wp.float32:
    """E = H / (m g) = z + v_z^2 / (2 g) [m], eq. (5)."""
    return z + v_z * v_z / (2.0 * g)


@wp.func
def manifold_term(energy: wp.float32, z_tgt: wp.float32, lambda_e: wp.float32) -> wp.float32:
    """exp(-lambda_e (E - z_tgt)^2) in (0, 1], eq. (9) without w_e; ``energy`` = E [m]."""
    err = energy - z_tgt
    return wp.exp(-lambda_e * err * err)


@wp.func
def naive_term(z: wp.float32, z_tgt: wp.float32, lambda_e: wp.float32) -> wp.float32:
    """exp(-lambda_e |z - z_tgt|) in (0, 1]: plain height tracking, maximal when hovering at z_tgt."""
    return wp.exp(-lambda_e * wp.abs(z - z_tgt))


@wp.func
def vertical_thrust_fraction(thrust_sum_n: wp.float32, r_zz: wp.float32, f_max_n: wp.float32) -> wp.float32:
    """u_bar = (sum_i F_i / (4 F_max)) R_zz: world-vertical component of the total thrust over the max total thrust."""
    return thrust_sum_n / (4.0 * f_max_n) * r_zz


@wp.func
def phase_term(u_bar: wp.float32, v_z: wp.float32) -> wp.float32:
    """ReLU(u_bar v_z) [m/s], eq. (10) without w_p: pays for thrust that does positive work."""
    return wp.max(u_bar * v_z, 0.0)


@wp.func
def phase_gate(
    contact: wp.int32, energy: wp.float32, z_tgt: wp.float32, stance_only: wp.int32, below_only: wp.int32
) -> wp.float32:
    """1 where the phase term is paid (see RewardConfig.phase_stance_only / phase_below_manifold_only), else 0."""
    gate = wp.float32(1.0)
    if stance_only != 0 and contact == 0:
        gate = 0.0
    if below_only != 0 and energy >= z_tgt:
        gate = 0.0
    return gate


@wp.func
def vel_track_term(v_x: wp.float32, v_y: wp.float32, v_x_cmd: wp.float32, sigma_v: wp.float32) -> wp.float32:
    """exp(-((v_x - v_x_cmd)^2 + v_y^2) / sigma_v^2) in (0, 1]: tracking of the planar velocity (v_x_cmd, 0)."""
    err = v_x - v_x_cmd
    return wp.exp(-(err * err + v_y * v_y) / (sigma_v * sigma_v))


@wp.func
def heading_term(q: wp.quat) -> wp.float32:
    """-psi^2 [rad^2], psi = atan2 of the body x axis projected on the ground plane (0 along world +x)."""
    fwd = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    psi = wp.atan2(fwd[1], fwd[0])
    return -psi * psi


@wp.func
def upright_term(r_zz: wp.float32) -> wp.float32:
    """-(1 - R_zz) = -(1 - cos tilt) in [-2, 0]."""
    return r_zz - 1.0


@wp.kernel
def reward_terms_kernel(
    pos_w: wp.array[wp.vec3],
    quat_w: wp.array[wp.quat],
    lin_vel_w: wp.array[wp.vec3],
    ang_vel_w: wp.array[wp.vec3],
    thrust_mean_n: wp.array2d[wp.float32],
    p_elec_mean_w: wp.array2d[wp.float32],
    p_mech_mean_w: wp.array2d[wp.float32],
    throttle: wp.array2d[wp.float32],
    throttle_prev: wp.array2d[wp.float32],
    v_x_cmd: wp.array[wp.float32],
    z_tgt: wp.array[wp.float32],
    terminated: wp.array[wp.int32],
    contact: wp.array[wp.int32],
    leg_q: wp.array[wp.float32],
    weights: RewardWeights,
    waste_scale: wp.array[wp.float32],
    vel_err_scale: wp.array[wp.float32],
    vel_stride: wp.array[wp.float32],
    terms_out: wp.array2d[wp.float32],
    reward_out: wp.array[wp.float32],
):
    """Per-env reward terms (N, NUM_TERMS) in TERM_NAMES order and reward (N,) = terms . weights; one thread per env.

    thrust_mean_n, p_elec_mean_w, p_mech_mean_w (N, 4): control-step means of the motor substeps [N, W, W].
    throttle, throttle_prev (N, 4): this and the previous step's sanitized actions. terminated (N,): 1 on a
    failure termination this step, 0 otherwise (also 0 on timeouts). contact (N,): foot contact flag (phase gate).
    leg_q (N,): leg compression [m] (spring energy). waste_scale (1,): the energy curriculum's factor on w_waste
    (hopnewton/env/curriculum.py; 1 without it); the terms are unweighted, so only the reward sees it.
    vel_err_scale (1,): the command curriculum's factor on w_vel_err (0 until ``vel_err_from_vx``, else 1), likewise.
    vel_stride (N,): this step's stride term (``stride_track_kernel``).
    """
    env = wp.tid()
    z = pos_w[env][2]
    v = lin_vel_w[env]
    r_zz = wp.quat_rotate(quat_w[env], wp.vec3(0.0, 0.0, 1.0))[2]

    thrust_sum = wp.float32(0.0)
    p_waste = wp.float32(0.0)
    du2 = wp.float32(0.0)
    for i in range(NUM_ROTORS):
        thrust_sum += thrust_mean_n[env, i]
        p_waste += p_elec_mean_w[env, i] - p_mech_mean_w[env, i]
        du = throttle[env, i] - throttle_prev[env, i]
        du2 += du * du
    u_bar = vertical_thrust_fraction(thrust_sum, r_zz, weights.f_max_n)
    w_z = ang_vel_w[env][2]
    q = leg_q[env]
    energy = specific_energy(z, v[2], weights.g) + weights.spring_energy_per_q2 * q * q

    track = vel_track_term(v[0], v[1], v_x_cmd[env], weights.sigma_v)
    waste = -p_waste
    if weights.waste_by_tracking != 0:
        waste = waste * track
    t = TermVec(
        manifold_term(energy, z_tgt[env], weights.lambda_e),
        naive_term(z, z_tgt[env], weights.lambda_e),
        phase_term(u_bar, v[2])
        * phase_gate(
            contact[env],
            energy,
            z_tgt[env],
            weights.phase_stance_only,
            weights.phase_below_manifold_only,
        ),
        waste,
        track,
        -wp.abs(v[0] - v_x_cmd[env]),
        vel_stride[env],
        -v[1] * v[1],
        heading_term(quat_w[env]),
        -w_z * w_z,
        upright_term(r_zz),
        -du2,
        1.0,
        -float(terminated[env]),
    )
    for k in range(NUM_TERMS):
        terms_out[env, k] = t[k]
    # the energy curriculum scales the waste weight by waste_scale[0], the command curriculum w_vel_err by
    # vel_err_scale[0]; scaling the weights (not adding a correction) keeps a closed gate's reward bit for bit that of
    # w_vel_err 0
    w = weights.w
    w[WASTE] = w[WASTE] * waste_scale[0]
    w[VEL_ERR] = w[VEL_ERR] * vel_err_scale[0]
    reward_out[env] = wp.dot(w, t)


def reward_terms(
    pos_w: wp.array,
    quat_w: wp.array,
    lin_vel_w: wp.array,
    ang_vel_w: wp.array,
    thrust_mean_n: wp.array,
    p_elec_mean_w: wp.array,
    p_mech_mean_w: wp.array,
    throttle: wp.array,
    throttle_prev: wp.array,
    v_x_cmd: wp.array,
    z_tgt: wp.array,
    terminated: wp.array,
    contact: wp.array,
    leg_q: wp.array,
    weights: RewardWeights,
    terms_out: wp.array,
    reward_out: wp.array,
    waste_scale: wp.array | None = None,
    vel_stride: wp.array | None = None,
    vel_err_scale: wp.array | None = None,
) -> None:
    """Launch ``reward_terms_kernel`` over the N envs of ``pos_w`` (``waste_scale`` and ``vel_err_scale`` None: 1;
    ``vel_stride`` None: 0)."""
    if waste_scale is None:
        waste_scale = wp.ones(1, dtype=wp.float32, device=pos_w.device)
    if vel_err_scale is None:
        vel_err_scale = wp.ones(1, dtype=wp.float32, device=pos_w.device)
    if vel_stride is None:
        vel_stride = wp.zeros(pos_w.shape[0], dtype=wp.float32, device=pos_w.device)
    wp.launch(
        reward_terms_kernel,
        dim=pos_w.shape[0],
        inputs=[
            pos_w,
            quat_w,
            lin_vel_w,
            ang_vel_w,
            thrust_mean_n,
            p_elec_mean_w,
            p_mech_mean_w,
            throttle,
            throttle_prev,
            v_x_cmd,
            z_tgt,
            terminated,
            contact,
            leg_q,
            weights,
            waste_scale,
            vel_err_scale,
            vel_stride,
        ],
        outputs=[terms_out, reward_out],
        device=pos_w.device,
    )


# ----------------------------------------------------------------------------------- float64 NumPy reference


def phase_gate_np(contact: np.ndarray, energy: np.ndarray, z_tgt: np.ndarray, cfg: RewardConfig) -> np.ndarray:
    """Reference of ``phase_gate``: 1.0 where the phase term is paid."""
    gate = np.ones_like(energy)
    if cfg.phase_stance_only:
        gate = np.where(np.asarray(contact) != 0, gate, 0.0)
    if cfg.phase_below_manifold_only:
        gate = np.where(energy < z_tgt, gate, 0.0)
    return gate


def reward_terms_np(
    pos_w: np.ndarray,
    quat_w: np.ndarray,
    lin_vel_w: np.ndarray,
    ang_vel_w: np.ndarray,
    thrust_mean_n: np.ndarray,
    p_elec_mean_w: np.ndarray,
    p_mech_mean_w: np.ndarray,
    throttle: np.ndarray,
    throttle_prev: np.ndarray,
    v_x_cmd: np.ndarray,
    z_tgt: np.ndarray,
    terminated: np.ndarray,
    contact: np.ndarray,
    leg_q: np.ndarray,
    cfg: RewardConfig,
    f_max_n: float,
    g: float = G,
    leg_stiffness_n_m: float = 75.0,
    mass_kg: float = 0.099,
    waste_scale: float = 1.0,
    vel_stride: np.ndarray | None = None,
    vel_err_scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Float64 reference of ``reward_terms_kernel``; same inputs as NumPy arrays (quat_w (N, 4) in x, y, z, w order).

    Returns (terms (N, NUM_TERMS) in TERM_NAMES order, reward (N,)).
    """
    f64 = [np.asarray(a, dtype=np.float64) for a in (pos_w, quat_w, lin_vel_w, ang_vel_w)]
    pos_w, quat_w, lin_vel_w, ang_vel_w = f64
    r_zz = quat_to_matrix(quat_w)[:, 2, 2]
    psi = euler_zyx(quat_w)[2]  # atan2(R[1, 0], R[0, 0])
    z, v_x, v_y, v_z = pos_w[:, 2], lin_vel_w[:, 0], lin_vel_w[:, 1], lin_vel_w[:, 2]
    z_tgt = np.asarray(z_tgt, dtype=np.float64)

    energy = z + v_z**2 / (2.0 * g)
    energy = energy + spring_energy_per_q2(cfg, leg_stiffness_n_m, mass_kg, g) * np.asarray(leg_q, np.float64) ** 2
    u_bar = np.sum(thrust_mean_n, axis=1, dtype=np.float64) / (4.0 * f_max_n) * r_zz
    p_waste = np.sum(np.asarray(p_elec_mean_w, np.float64) - np.asarray(p_mech_mean_w, np.float64), axis=1)
    du = np.asarray(throttle, np.float64) - np.asarray(throttle_prev, np.float64)
    by_name = {
        "manifold": np.exp(-cfg.lambda_e * (energy - z_tgt) ** 2),
        "naive": np.exp(-cfg.lambda_e * np.abs(z - z_tgt)),
        "phase": np.maximum(u_bar * v_z, 0.0) * phase_gate_np(contact, energy, z_tgt, cfg),
        "vel_track": np.exp(-((v_x - np.asarray(v_x_cmd, np.float64)) ** 2 + v_y**2) / cfg.sigma_v**2),
        "vel_err": -np.abs(v_x - np.asarray(v_x_cmd, np.float64)),
        "vel_stride": np.zeros_like(z) if vel_stride is None else np.asarray(vel_stride, np.float64),
        "lat_vel": -(v_y**2),
        "heading": -(psi**2),
        "yaw_rate": -(ang_vel_w[:, 2] ** 2),
        "upright": -(1.0 - r_zz),
        "action_rate": -np.sum(du**2, axis=1),
        "alive": np.ones_like(z),
        "termination": -np.asarray(terminated, np.float64),
    }
    by_name["waste"] = -p_waste * (by_name["vel_track"] if cfg.waste_by_tracking else 1.0)
    terms = np.stack([by_name[name] for name in TERM_NAMES], axis=1)
    weights = np.array(list(cfg.weights().values()))
    weights[WASTE] *= waste_scale
    weights[VEL_ERR] *= vel_err_scale
    return terms, terms @ weights
