"""Reward terms: the Warp kernel against the float64 NumPy reference, on random and on edge inputs."""

import dataclasses
import math

import numpy as np
import pytest
import warp as wp

from hopnewton.env import rewards
from hopnewton.env.rewards import NUM_TERMS, TERM_NAMES, RewardConfig
from hopnewton.physics.motor import MotorConfig

DEVICE = "cpu"
G = 9.81
F_MAX = MotorConfig().f_max_n
# float32 kernel vs float64 reference on identical (float32-representable) inputs: each term is a chain of
# < 10 float32 operations with O(1) condition numbers (~20 ulp = 2.4e-6 relative); the absolute floor covers
# terms that cancel to ~0 from O(10) operands (waste = -sum(P_elec - P_mech) with P ~ 10 W: 10 x 1.2e-7 x 4).
RTOL32 = 1e-5
ATOL32 = 1e-5
# hand-derived expectations vs the reference run on float32-rounded inputs (0.2 m, sin 45 deg, ...): the
# rounding (6e-8 relative) times sensitivities up to ~10 (lambda_e) stays below 1e-6
HAND_TOL = {"rtol": 1e-6, "atol": 1e-6}
COL = {name: k for k, name in enumerate(TERM_NAMES)}


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return (q / np.linalg.norm(q, axis=1, keepdims=True)).astype(np.float32)


def random_inputs(rng, n):
    """Float32 inputs in the ranges the hopper sees; the reference gets the very same float32 values."""
    p_mech = rng.uniform(0.0, 13.0, size=(n, 4))
    return {
        "pos_w": rng.uniform([-2.0, -2.0, 0.0], [2.0, 2.0, 1.0], size=(n, 3)),
        "quat_w": random_quats(rng, n),
        "lin_vel_w": rng.uniform(-3.0, 3.0, size=(n, 3)),
        "ang_vel_w": rng.uniform(-10.0, 10.0, size=(n, 3)),
        "thrust_mean_n": rng.uniform(0.0, F_MAX, size=(n, 4)),
        "p_elec_mean_w": p_mech + rng.uniform(0.0, 6.0, size=(n, 4)),
        "p_mech_mean_w": p_mech,
        "throttle": rng.uniform(0.0, 1.0, size=(n, 4)),
        "throttle_prev": rng.uniform(0.0, 1.0, size=(n, 4)),
        "v_x_cmd": rng.uniform(0.0, 2.0, size=n),
        "z_tgt": rng.uniform(0.2, 0.6, size=n),
        "terminated": rng.integers(0, 2, size=n).astype(np.int32),
        "contact": rng.integers(0, 2, size=n).astype(np.int32),
        "leg_q": rng.uniform(0.0, 0.1, size=n),
    }


def upright_inputs(n, **overrides):
    """n hoppers at rest, upright, at z = 0.3 m, with ``overrides`` replacing whole inputs."""
    inputs = {
        "pos_w": np.tile([0.0, 0.0, 0.3], (n, 1)),
        "quat_w": np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        "lin_vel_w": np.zeros((n, 3)),
        "ang_vel_w": np.zeros((n, 3)),
        "thrust_mean_n": np.zeros((n, 4)),
        "p_elec_mean_w": np.zeros((n, 4)),
        "p_mech_mean_w": np.zeros((n, 4)),
        "throttle": np.zeros((n, 4)),
        "throttle_prev": np.zeros((n, 4)),
        "v_x_cmd": np.zeros(n),
        "z_tgt": np.full(n, 0.4),
        "terminated": np.zeros(n, dtype=np.int32),
        "contact": np.ones(n, dtype=np.int32),
        "leg_q": np.zeros(n),
    }
    inputs.update(overrides)
    return inputs


def as_float32(inputs):
    return {k: (v if v.dtype == np.int32 else np.asarray(v, dtype=np.float32)) for k, v in inputs.items()}


def run_kernel(inputs, cfg):
    inputs = as_float32(inputs)
    n = len(inputs["z_tgt"])
    dtypes = {
        "pos_w": wp.vec3,
        "quat_w": wp.quat,
        "lin_vel_w": wp.vec3,
        "ang_vel_w": wp.vec3,
        "terminated": wp.int32,
        "contact": wp.int32,
    }
    arrays = {k: wp.array(v, dtype=dtypes.get(k, wp.float32), device=DEVICE) for k, v in inputs.items()}
    terms = wp.zeros((n, NUM_TERMS), dtype=wp.float32, device=DEVICE)
    reward = wp.zeros(n, dtype=wp.float32, device=DEVICE)
    rewards.reward_terms(**arrays, weights=rewards.reward_weights(cfg, F_MAX, G), terms_out=terms, reward_out=reward)
    return terms.numpy(), reward.numpy()


def run_both(inputs, cfg=None):
    """(kernel terms, kernel reward, reference terms, reference reward), after checking they agree."""
    cfg = cfg or RewardConfig()
    terms, reward = run_kernel(inputs, cfg)
    terms_ref, reward_ref = rewards.reward_terms_np(**as_float32(inputs), cfg=cfg, f_max_n=F_MAX, g=G)
    np.testing.assert_allclose(terms, terms_ref, rtol=RTOL32, atol=ATOL32)
    # the weighted sum can cancel: bound its error by the magnitudes of the summands, not of the result
    scale = np.abs(terms_ref) @ np.abs(np.array(list(cfg.weights().values())))
    assert np.all(np.abs(reward - reward_ref) <= RTOL32 * scale + ATOL32)
    return terms, reward, terms_ref, reward_ref


# ------------------------------------------------------------------------------------------ config


def test_term_names_and_weights_are_one_list():
    assert len(set(TERM_NAMES)) == NUM_TERMS
    cfg = RewardConfig()
    assert tuple(cfg.weights()) == TERM_NAMES
    weight_fields = {f.name for f in dataclasses.fields(cfg) if f.name.startswith("w_")}
    assert weight_fields == {f"w_{name}" for name in TERM_NAMES}  # no weight without a term and vice versa


def test_defaults_keep_table_ii_where_the_recipe_does_not_deviate():
    """w_e and w_p are Table II's; lambda_e and w_cost are the recipe's documented deviations (docs/TRAINING.md)."""
    cfg = RewardConfig()
    assert (cfg.w_manifold, cfg.w_phase) == (6.0, 5.0)
    assert (cfg.lambda_e, cfg.w_waste) == (30.0, 0.3) and cfg.manifold_spring_energy
    assert cfg.w_naive == 0.0


@pytest.mark.parametrize("field", ["w_manifold", "w_waste", "w_termination", "lambda_e", "sigma_v"])
@pytest.mark.parametrize("value", [-1.0, float("nan")])
def test_invalid_weight_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        RewardConfig(**{field: value})


@pytest.mark.parametrize("field", ["lambda_e", "sigma_v"])
def test_zero_kernel_width_raises(field):
    with pytest.raises(ValueError, match=field):
        RewardConfig(**{field: 0.0})


# ------------------------------------------------------------------------------------------ kernel


@pytest.mark.parametrize("seed", [0, 1])
def test_kernel_matches_reference_on_random_inputs(seed):
    rng = np.random.default_rng(seed)
    inputs = random_inputs(rng, 64)
    cfg = RewardConfig(
        **{f"w_{name}": float(w) for name, w in zip(TERM_NAMES, rng.uniform(0.0, 5.0, NUM_TERMS), strict=True)}
    )
    terms, reward, _, _ = run_both(inputs, cfg)
    # the reward is the weighted sum of the logged terms
    weights = np.array(list(cfg.weights().values()))
    scale = np.abs(terms.astype(np.float64)) @ weights
    assert np.all(np.abs(reward - terms.astype(np.float64) @ weights) <= RTOL32 * scale + ATOL32)
    # bounded terms stay in their ranges: exp(-x) in (0, 1]. float32 rounds it to 0 beyond x ~ 103, which only the
    # planar velocity kernel reaches on these inputs (|v - v_cmd|^2 up to 34 m^2/s^2 over sigma_v^2 = 0.25)
    for name in ("manifold", "naive"):
        assert np.all((terms[:, COL[name]] > 0.0) & (terms[:, COL[name]] <= 1.0)), name
    assert np.all((terms[:, COL["vel_track"]] >= 0.0) & (terms[:, COL["vel_track"]] <= 1.0))
    assert np.all(terms[:, COL["phase"]] >= 0.0)
    assert np.all(terms[:, COL["heading"]] >= -(math.pi**2) - 1e-5)
    for name in ("waste", "lat_vel", "heading", "yaw_rate", "upright", "action_rate", "termination"):
        assert np.all(terms[:, COL[name]] <= 0.0), name


def test_manifold_rewards_the_energy_level_not_the_height():
    """E = z + v_z^2 / (2 g) = z_tgt at z = 0.2 m and |v_z| = sqrt(2 g 0.2), going up or down: manifold = 1,
    while the naive height term sees 0.2 m of error; hovering at z_tgt scores naive = 1 and manifold = 1."""
    v = math.sqrt(2.0 * G * 0.2)
    inputs = upright_inputs(
        3,
        pos_w=np.array([[0.0, 0.0, 0.2], [0.0, 0.0, 0.2], [0.0, 0.0, 0.4]]),
        lin_vel_w=np.array([[0.0, 0.0, v], [0.0, 0.0, -v], [0.0, 0.0, 0.0]]),
    )
    terms, _, terms_ref, _ = run_both(inputs)
    np.testing.assert_allclose(terms_ref[:, COL["manifold"]], [1.0, 1.0, 1.0], **HAND_TOL)
    np.testing.assert_allclose(
        terms_ref[:, COL["naive"]], np.exp(-RewardConfig().lambda_e * np.array([0.2, 0.2, 0.0])), **HAND_TOL
    )
    assert terms[0, COL["manifold"]] == pytest.approx(1.0, abs=1e-5)


def test_phase_pays_only_for_thrust_along_the_vertical_velocity():
    """The paper's ungated eq. (10): u = 0 and u = 1 on all rotors, v_z of both signs, upright and upside down."""
    f = np.full((1, 4), F_MAX)
    cases = [  # (thrust, v_z, quat, expected phase)
        (f, 2.0, [0.0, 0.0, 0.0, 1.0], 2.0),  # u_bar = 1, pushing up while moving up
        (f, -2.0, [0.0, 0.0, 0.0, 1.0], 0.0),  # thrusting against the motion earns nothing
        (0.0 * f, 2.0, [0.0, 0.0, 0.0, 1.0], 0.0),  # no thrust
        (0.5 * f, 1.0, [0.0, 0.0, 0.0, 1.0], 0.5),
        (f, -2.0, [1.0, 0.0, 0.0, 0.0], 2.0),  # upside down: thrust points down, so does v_z
        (f, 2.0, [math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)], 0.0),  # 90 deg roll: no vertical thrust
    ]
    inputs = upright_inputs(
        len(cases),
        thrust_mean_n=np.concatenate([c[0] for c in cases]),
        lin_vel_w=np.array([[0.0, 0.0, c[1]] for c in cases]),
        quat_w=np.array([c[2] for c in cases]),
    )
    paper = RewardConfig(phase_stance_only=False, phase_below_manifold_only=False)
    terms, _, terms_ref, _ = run_both(inputs, paper)
    np.testing.assert_allclose(terms_ref[:, COL["phase"]], [c[3] for c in cases], **HAND_TOL)


@pytest.mark.parametrize(
    ("stance_only", "below_only", "expected"),
    [
        (False, False, [1, 1, 1, 1]),
        (True, False, [1, 0, 1, 0]),
        (False, True, [1, 1, 0, 0]),
        (True, True, [1, 0, 0, 0]),
    ],
)
def test_phase_gate(stance_only, below_only, expected):
    """Full thrust, v_z = 1 m/s, z = 0.3 m (E = 0.351 m): contact on/off, target above/below E."""
    f = np.full((4, 4), F_MAX)
    inputs = upright_inputs(
        4,
        thrust_mean_n=f,
        lin_vel_w=np.tile([0.0, 0.0, 1.0], (4, 1)),
        contact=np.array([1, 0, 1, 0], dtype=np.int32),
        z_tgt=np.array([0.4, 0.4, 0.3, 0.3]),
    )
    cfg = RewardConfig(phase_stance_only=stance_only, phase_below_manifold_only=below_only)
    terms, _, terms_ref, _ = run_both(inputs, cfg)
    np.testing.assert_allclose(terms_ref[:, COL["phase"]], expected, **HAND_TOL)


def test_penalties_on_simple_states():
    cfg = RewardConfig()
    assert cfg.sigma_v == 0.5  # the hand values below
    inputs = upright_inputs(
        4,
        quat_w=np.array(
            [[0, 0, 0, 1], [math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)], [1, 0, 0, 0], [0, 0, 0, 1]]
        ),
        lin_vel_w=np.array([[1.5, 0.5, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        ang_vel_w=np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        p_elec_mean_w=np.array([[4.645] * 4, [0.0] * 4, [0.0] * 4, [2.0, 0.0, 0.0, 0.0]]),
        p_mech_mean_w=np.array([[2.873] * 4, [0.0] * 4, [0.0] * 4, [0.5, 0.0, 0.0, 0.0]]),
        throttle=np.array([[1.0, 0.0, 1.0, 0.0], [0.5] * 4, [0.0] * 4, [0.0] * 4]),
        throttle_prev=np.array([[0.0, 1.0, 1.0, 0.0], [0.5] * 4, [0.0] * 4, [0.0] * 4]),
        v_x_cmd=np.array([1.5, 0.0, 0.0, 1.5]),
        terminated=np.array([0, 1, 0, 0], dtype=np.int32),
    )
    terms, reward, terms_ref, reward_ref = run_both(inputs, cfg)
    t = terms_ref
    # planar tracking of (v_x_cmd, 0): env 0 is 0.5 m/s off sideways, env 3 0.5 m/s slow
    np.testing.assert_allclose(t[:, COL["vel_track"]], [math.exp(-1.0), 1.0, 1.0, math.exp(-1.0)], **HAND_TOL)
    np.testing.assert_allclose(t[:, COL["heading"]], 0.0, atol=1e-12)  # rolls about x keep the heading
    np.testing.assert_allclose(t[:, COL["lat_vel"]], [-0.25, 0.0, 0.0, 0.0], **HAND_TOL)
    np.testing.assert_allclose(t[:, COL["yaw_rate"]], [-4.0, 0.0, 0.0, 0.0], **HAND_TOL)
    np.testing.assert_allclose(t[:, COL["upright"]], [0.0, -1.0, -2.0, 0.0], **HAND_TOL)
    np.testing.assert_allclose(t[:, COL["waste"]], [-4 * (4.645 - 2.873), 0.0, 0.0, -1.5], **HAND_TOL)
    np.testing.assert_allclose(t[:, COL["action_rate"]], [-2.0, 0.0, 0.0, 0.0], **HAND_TOL)
    np.testing.assert_allclose(t[:, COL["alive"]], 1.0)
    np.testing.assert_allclose(t[:, COL["termination"]], [0.0, -1.0, 0.0, 0.0])
    # the same state with and without a termination differs by exactly w_termination
    flipped = dict(inputs, terminated=np.array([1, 0, 1, 1], dtype=np.int32))
    _, reward_flipped = run_kernel(flipped, cfg)
    expect = np.array([1.0, -1.0, 1.0, 1.0]) * cfg.w_termination
    np.testing.assert_allclose(reward - reward_flipped, expect, rtol=RTOL32, atol=ATOL32)


def test_naive_ablation_weights():
    """The hop_forward_naive setting (w_naive = 6, w_manifold = 0) scores height, not energy."""
    cfg = RewardConfig(w_manifold=0.0, w_naive=6.0)
    v = math.sqrt(2.0 * G * 0.2)
    inputs = upright_inputs(2, pos_w=np.array([[0, 0, 0.2], [0, 0, 0.4]]), lin_vel_w=np.array([[0, 0, -v], [0, 0, 0]]))
    _, reward, _, reward_ref = run_both(inputs, cfg)
    # upright, no thrust, v_x = v_x_cmd = 0: only naive (weight 6) and vel_track (= 1) contribute
    naive = np.exp(-cfg.lambda_e * np.array([0.2, 0.0]))
    np.testing.assert_allclose(reward_ref, 6.0 * naive + cfg.w_vel_track, **HAND_TOL)


def test_manifold_with_spring_energy():
    """With manifold_spring_energy, a compressed leg at rest carries E = z + k q^2 / (2 m g)."""
    q = 0.08
    inputs = upright_inputs(2, pos_w=np.tile([0.0, 0.0, 0.1], (2, 1)), leg_q=np.array([q, 0.0]))
    e_spring = 75.0 * q**2 / (2 * 0.099 * G)
    for spring, energy in ((True, [0.1 + e_spring, 0.1]), (False, [0.1, 0.1])):
        cfg = RewardConfig(manifold_spring_energy=spring)
        _, _, terms_ref, _ = run_both(inputs, cfg)
        expected = np.exp(-cfg.lambda_e * (np.array(energy) - 0.4) ** 2)
        np.testing.assert_allclose(terms_ref[:, COL["manifold"]], expected, **HAND_TOL)
    # random inputs with the spring term on: kernel matches the reference
    run_both(random_inputs(np.random.default_rng(5), 64), RewardConfig(manifold_spring_energy=True))


def test_heading_is_the_yaw_of_the_body_x_axis():
    """-psi^2 for yaws of 0.3 and -2.0 rad, with and without a pitch on top (pitch does not change the heading)."""
    yaws = np.array([0.3, -2.0, 0.3, -2.0])
    pitch = np.array([0.0, 0.0, 0.4, 0.4])
    # q = q_yaw(psi) * q_pitch(theta), x y z w
    cy, sy, cp, sp = np.cos(yaws / 2), np.sin(yaws / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    quat = np.stack([-sy * sp, cy * sp, sy * cp, cy * cp], axis=1)
    _, _, terms_ref, _ = run_both(upright_inputs(4, quat_w=quat))
    np.testing.assert_allclose(terms_ref[:, COL["heading"]], -(yaws**2), **HAND_TOL)


def test_paper_preset_is_the_paper_reward():
    """RewardConfig.paper(): Table II weights, eq. (5) without the spring, eq. (10) ungated."""
    paper = RewardConfig.paper()
    assert (paper.w_manifold, paper.lambda_e, paper.w_phase, paper.w_waste) == (6.0, 10.0, 5.0, 0.1)
    assert not (paper.manifold_spring_energy or paper.phase_stance_only or paper.phase_below_manifold_only)
    run_both(random_inputs(np.random.default_rng(11), 64), paper)


def test_a_config_saved_before_the_waste_term_was_renamed_still_loads():
    """Runs trained before the rename saved the wasted-power weight as w_eff
    (models/reference/hop_forward_two_stage/config.json)."""
    from hopnewton.env.config import EnvConfig
    from hopnewton.util.config_tree import from_jsonable, with_current_names

    assert from_jsonable(RewardConfig(), {"w_eff": 0.0, "w_phase": 2.0}) == RewardConfig(w_waste=0.0, w_phase=2.0)
    saved = {"num_envs": 8, "reward": {"w_eff": 0.1}}
    got = with_current_names(EnvConfig(), saved)
    # w_eff under its new name; the fields added since at the values such a run trained with
    assert got["num_envs"] == 8
    added = {"waste_by_tracking": False, "w_vel_err": 0.0, "w_vel_stride": 0.0, "stride_max_s": 1.0}
    assert got["reward"] == {"w_waste": 0.1, **added}
    assert got["curriculum"]["enabled"] is False  # added since: what a config without it trained with


@pytest.mark.parametrize("seed", [0, 1])
def test_waste_scaled_by_tracking(seed):
    """``waste_by_tracking``: the waste term is -P_waste times the tracking term (kernel and reference agree), so an
    env on its command pays the full waste and one far off it almost none; off, the waste term is -P_waste."""
    rng = np.random.default_rng(seed)
    inputs = random_inputs(rng, 64)
    plain, _, _, _ = run_both(inputs, RewardConfig(sigma_v=0.35))
    scaled, _, _, _ = run_both(inputs, RewardConfig(sigma_v=0.35, waste_by_tracking=True))
    p_waste = np.sum(inputs["p_elec_mean_w"] - inputs["p_mech_mean_w"], axis=1)
    np.testing.assert_allclose(plain[:, COL["waste"]], -p_waste, rtol=RTOL32, atol=ATOL32)
    track = scaled[:, COL["vel_track"]]
    np.testing.assert_allclose(scaled[:, COL["waste"]], -p_waste * track, rtol=1e-4, atol=ATOL32)
    on_command = upright_inputs(2, p_elec_mean_w=np.full((2, 4), 3.0), v_x_cmd=np.array([0.0, 2.0]))
    terms, _, _, _ = run_both(on_command, RewardConfig(sigma_v=0.35, waste_by_tracking=True))
    assert terms[0, COL["waste"]] == pytest.approx(-12.0, rel=1e-6)  # at rest, commanded rest: the full 12 W
    assert -1e-6 < terms[1, COL["waste"]] < 0.0  # 2 m/s short of a 2 m/s command: exp(-32.7) of it


def test_a_config_saved_before_waste_by_tracking_trains_as_then():
    from hopnewton.util.config_tree import from_jsonable, to_jsonable

    saved = to_jsonable(RewardConfig())
    del saved["waste_by_tracking"]
    assert from_jsonable(RewardConfig(), saved).waste_by_tracking is False


@pytest.mark.parametrize("seed", [0, 1])
def test_linear_speed_error_term(seed):
    """``vel_err`` = -|v_x - v_x_cmd| (kernel and reference agree): slope 1 at any error, where the Gaussian kernel's
    vanishes at the command; the default weight 0 leaves the reward unchanged."""
    rng = np.random.default_rng(seed)
    inputs = random_inputs(rng, 64)
    terms, reward, _, _ = run_both(inputs, RewardConfig(w_vel_err=2.0))
    err = np.abs(inputs["lin_vel_w"][:, 0] - inputs["v_x_cmd"])
    np.testing.assert_allclose(terms[:, COL["vel_err"]], -err, rtol=RTOL32, atol=ATOL32)
    _, plain, _, _ = run_both(inputs)
    np.testing.assert_allclose(reward - plain, -2.0 * err, rtol=1e-4, atol=1e-4)
    from hopnewton.util.config_tree import from_jsonable, to_jsonable

    saved = to_jsonable(RewardConfig())
    del saved["w_vel_err"]  # a run saved before the term existed trained without it
    assert from_jsonable(RewardConfig(), saved).w_vel_err == 0.0


@pytest.mark.parametrize("scale", [0.0, 0.35, 1.0])
@pytest.mark.parametrize("term", ["waste", "vel_err"])
def test_curriculum_scale_scales_only_its_weight(term, scale):
    """The curricula's factors (device arrays the captured step reads: the energy curriculum's on w_waste, the
    command curriculum's on w_vel_err) multiply their weight in the reward; the terms stay unweighted. Kernel and
    float64 reference agree."""
    inputs = random_inputs(np.random.default_rng(5), 64)
    cfg = RewardConfig(w_waste=1.0, w_vel_err=2.0)
    arrays_terms, _ = run_kernel(inputs, cfg)
    f32 = as_float32(inputs)
    dtypes = {"pos_w": wp.vec3, "quat_w": wp.quat, "lin_vel_w": wp.vec3, "ang_vel_w": wp.vec3}
    dtypes.update(terminated=wp.int32, contact=wp.int32)
    arrays = {k: wp.array(v, dtype=dtypes.get(k, wp.float32), device=DEVICE) for k, v in f32.items()}
    terms = wp.zeros((64, NUM_TERMS), dtype=wp.float32, device=DEVICE)
    reward = wp.zeros(64, dtype=wp.float32, device=DEVICE)
    factor = {f"{term}_scale": wp.array([scale], dtype=wp.float32, device=DEVICE)}
    weights = rewards.reward_weights(cfg, F_MAX, G)
    rewards.reward_terms(**arrays, weights=weights, terms_out=terms, reward_out=reward, **factor)
    np.testing.assert_array_equal(terms.numpy(), arrays_terms)
    terms_ref, reward_ref = rewards.reward_terms_np(**f32, cfg=cfg, f_max_n=F_MAX, g=G, **{f"{term}_scale": scale})
    _, reward_full = rewards.reward_terms_np(**f32, cfg=cfg, f_max_n=F_MAX, g=G)
    # only this weight changed: the difference is (scale - 1) w term, env by env
    weight = cfg.weights()[term]
    np.testing.assert_allclose(reward_ref - reward_full, (scale - 1.0) * weight * terms_ref[:, COL[term]], atol=1e-9)
    assert scale == 1.0 or np.all(np.abs(terms_ref[:, COL[term]]) > 0.0)
    w = np.array(list(cfg.weights().values()))
    w[COL[term]] *= scale
    mag = np.abs(terms_ref) @ np.abs(w)
    assert np.all(np.abs(reward.numpy() - reward_ref) <= RTOL32 * mag + ATOL32)
    if term == "vel_err" and scale == 0.0:  # a closed gate is w_vel_err 0, bit for bit (the recipe before the gate)
        off = wp.zeros(64, dtype=wp.float32, device=DEVICE)
        zero = rewards.reward_weights(dataclasses.replace(cfg, w_vel_err=0.0), F_MAX, G)
        rewards.reward_terms(**arrays, weights=zero, terms_out=terms, reward_out=off)
        np.testing.assert_array_equal(reward.numpy(), off.numpy())
