"""The hopping task's configuration, ``EnvConfig`` and its ``RandomizationConfig``: plain dataclasses that a task
module builds without importing torch (tests/test_layers.py checks it)."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import ClassVar

from hopnewton.env.curriculum import CommandCurriculum
from hopnewton.env.rewards import RewardConfig
from hopnewton.physics.motor import MotorConfig
from hopnewton.physics.sim import SimConfig


def _check_range(name: str, value, low_above: float | None = None, low_at_least: float | None = None) -> None:
    """``value`` is a (low, high) pair of finite numbers with low <= high (and low > low_above / >= low_at_least)."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (low, high) pair of numbers, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} must be finite, got {tuple(value)!r}")
    if lo > hi:
        raise ValueError(f"{name}: low {lo:g} > high {hi:g}")
    if low_above is not None and not lo > low_above:
        raise ValueError(f"{name} must be above {low_above:g}, got {tuple(value)!r}")
    if low_at_least is not None and not lo >= low_at_least:
        raise ValueError(f"{name} must be >= {low_at_least:g}, got {tuple(value)!r}")


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _check_finite_fields(config, prefix: str) -> None:
    """Every float (alone or in a tuple) of the dataclass ``config`` and its nested dataclasses is finite."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            _check_finite_fields(value, f"{name}.")
        elif isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
        elif isinstance(value, tuple) and any(isinstance(v, float) and not math.isfinite(v) for v in value):
            raise ValueError(f"{name} must be finite, got {value!r}")


@dataclass
class RandomizationConfig:
    """Domain randomization of the paper's uncertain xi = [e, m] and of the motors. Ranges are (low, high)."""

    enabled: bool = True
    mass_scale: tuple[float, float] = (0.9, 1.1)
    """Body mass (and inertia) scale, sampled per env at start-up."""
    contact_dampratio: tuple[float, float] = (0.3, 1.0)
    """MuJoCo contact damping ratio of the foot (1 = plastic impact; lower = bouncier), per env at start-up.
    0.3 is a nominal restitution of 0.35 (docs/EVALUATION.md), so e in [0, 0.3] lies inside the range."""
    motor_gain: tuple[float, float] = (0.95, 1.05)
    """Per-rotor throttle gain (motor-constant spread), resampled at every reset."""

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Each range finite with low <= high; masses and contact damping positive, gains >= 0 (ValueError)."""
        _check_range("randomization.mass_scale", self.mass_scale, low_above=0.0)
        _check_range("randomization.contact_dampratio", self.contact_dampratio, low_above=0.0)
        _check_range("randomization.motor_gain", self.motor_gain, low_at_least=0.0)


@dataclass
class EnvConfig:
    """Everything that defines the hopping task except PPO."""

    ADDED_FIELDS: ClassVar[dict[str, object]] = {"curriculum": CommandCurriculum(enabled=False)}
    """{field: the value that trains as before the field existed}: a saved config (config.json) without the field
    had it (``hopnewton.util.config_tree.with_current_names``)."""

    num_envs: int = 64
    device: str = "cpu"
    seed: int = 0
    episode_length_s: float = 10.0
    vx_cmd_range: tuple[float, float] = (0.0, 2.0)
    """Forward-speed command range [m/s] (world x); ``curriculum`` widens the sampled part of it during training."""
    curriculum: CommandCurriculum = field(default_factory=CommandCurriculum)
    """The forward-speed command curriculum (hopnewton/env/curriculum.py); a no-op for a single command."""
    z_tgt_range: tuple[float, float] = (0.35, 0.65)
    """Target specific energy / apex height range [m]."""
    command_resample_s: float = 5.0
    """Resample the commands every this many seconds mid-episode (0: only at reset), so the policy learns to
    follow a command step (the paper's Fig. 3) and not only to keep the command it started with."""
    init_z_range: tuple[float, float] = (0.25, 0.5)
    init_vz_range: tuple[float, float] = (-0.5, 0.5)
    init_vx_fraction: tuple[float, float] = (0.0, 1.0)
    """Initial forward speed as a fraction of the commanded one."""
    init_tilt_rad: float = 0.1
    init_yaw_rad: float = 0.2
    """Initial heading uniform in +-this [rad], so the policy learns to turn back to world +x."""
    init_rate_rad_s: float = 0.5
    max_tilt_rad: float = 1.0
    """Terminate when the body z axis is tilted more than this from vertical."""
    min_body_height_m: float = 0.025
    """Terminate when the body COM is below this (the frame is on the ground)."""
    max_height_m: float = 2.0
    max_lateral_m: float = 5.0
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    motor: MotorConfig = field(default_factory=MotorConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    use_graph: bool = True
    """Capture the step as a Warp graph (CUDA and CPU) and replay it."""

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Every float of the config (and of its sub-configs) finite, ranges ordered, physical values positive.

        Raises ValueError naming the field. Run at construction (and so by ``dataclasses.replace`` and the
        ``key=value`` overrides) and again by :class:`HopEnv`, since callers assign fields after construction.
        """
        _check_finite_fields(self, "")
        if not _is_int(self.num_envs) or not 0 < self.num_envs < 2**31:
            raise ValueError(f"num_envs must be a positive integer below 2^31, got {self.num_envs!r}")
        if not _is_int(self.seed) or not 0 <= self.seed < 2**31:
            raise ValueError(f"seed must be an integer in [0, 2^31), got {self.seed!r}")
        _check_range("vx_cmd_range", self.vx_cmd_range)
        _check_range("z_tgt_range", self.z_tgt_range, low_above=0.0)
        _check_range("init_z_range", self.init_z_range, low_above=0.0)
        _check_range("init_vz_range", self.init_vz_range)
        _check_range("init_vx_fraction", self.init_vx_fraction)
        for name in ("command_resample_s", "init_tilt_rad", "init_yaw_rad", "init_rate_rad_s", "min_body_height_m"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0.0 < self.max_tilt_rad <= math.pi:
            raise ValueError(f"max_tilt_rad must be in (0, pi], got {self.max_tilt_rad!r}")
        if not self.max_height_m > self.min_body_height_m:
            raise ValueError(
                f"max_height_m ({self.max_height_m!r}) must exceed min_body_height_m ({self.min_body_height_m!r})"
            )
        if not self.max_lateral_m > 0.0:
            raise ValueError(f"max_lateral_m must be positive, got {self.max_lateral_m!r}")
        steps = self.episode_length_s / self.sim.control_dt_s if self.episode_length_s > 0.0 else 0.0
        if not 0.5 <= steps < 2**31 - 1:  # int32 episode counters
            raise ValueError(
                f"episode_length_s must be from one control step ({self.sim.control_dt_s:g} s) to 2^31 - 2 of them, "
                f"got {self.episode_length_s!r}"
            )
        self.randomization.validate()
        self.curriculum.validate()
        if self.curriculum.enabled and self.curriculum.vel_err_from_vx > self.vx_cmd_range[1]:
            raise ValueError(
                f"curriculum.vel_err_from_vx ({self.curriculum.vel_err_from_vx!r}) is above the top of vx_cmd_range "
                f"({self.vx_cmd_range[1]!r}): the bound never reaches it, so w_vel_err would never apply"
            )
