"""The forward-speed command curriculum: widen v_x_cmd's range as the policy masters the top of it.

legged_gym widens its command ranges when the tracking reward of finished episodes is high. Here the upper bound
``vx_cmd_max`` of the sampled command starts at ``start_vx`` and rises by ``step_vx`` when, over the settled steps
of the envs commanded in the top band ``[vx_cmd_max - step_vx / 2, vx_cmd_max]``, the policy

- tracks: the mean of v_x - v_x_cmd within ``max_vx_bias`` (as evaluation judges the mean speed), and the mean of
  |v_x - v_x_cmd|, which also holds the speed's swing within each hop, at most ``max_vx_error``;
- hops: the foot on the ground in at least ``min_contact_fraction`` of those steps (a policy that flies to the
  commanded speed is not promoted);
- stays up: failure terminations per env-second, over all envs, at most ``max_falls_per_s``.

Without it, hop_forward learned to hop only at low commands and flew at the high ones (docs/TRAINING.md): flying
reaches a high command sooner than a hop that has not yet learned to travel.

The energy curriculum rides on it (speed first, then efficiency): with ``waste_start_scale`` below 1 the reward's
waste weight is scaled by that factor until the bound comes within ``waste_ramp_margin_vx`` of the top of the
command range, then ramped linearly to the full weight over ``waste_ramp_steps`` control steps.

The bound lives in a one-element device array that the reset and resample kernels read (so the captured step graph
sees every change); the tracker accumulates its statistics on the device and decides every ``check_every_steps``
steps, with one host sync.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hopnewton.util.fields import check_numbers


@dataclass
class CommandCurriculum:
    """When and how far to widen the forward-speed command range (``EnvConfig.curriculum``)."""

    ADDED_FIELDS: ClassVar[dict[str, object]] = {
        "min_hop_hz": 0.0,
        "waste_start_scale": 1.0,
        "waste_ramp_margin_vx": 0.0,
        "waste_ramp_steps": 4800,
        "vel_err_from_vx": 0.0,
    }
    """{field: the value that trains as before the field existed}: a saved config without the field has it."""

    enabled: bool = False
    """Off in ``EnvConfig``; ``hop_forward`` turns it on (from 0.5 m/s in steps of 0.5 m/s, docs/TRAINING.md, sweep
    s2). Off, commands span the whole ``vx_cmd_range`` from the start (the paper's setting), exactly as before the
    curriculum existed."""
    start_vx: float = 0.25
    """Initial upper bound of v_x_cmd [m/s] (clamped into ``vx_cmd_range``)."""
    step_vx: float = 0.25
    """Widening step [m/s]. The promotion is judged on the top half of the last step, where a policy that still runs
    at the previous bound is off by step_vx / 2 to step_vx."""
    settle_s: float = 1.0
    """Steps within this long after a reset or a command change are not judged (the tracking transient)."""
    min_samples: int = 4096
    """Settled top-band env-steps needed before a decision."""
    check_every_steps: int = 24
    """Control steps between decisions (one host sync each)."""
    max_vx_bias: float = 0.1
    """Promote only if the top band's mean v_x - v_x_cmd is within +-this [m/s] (a policy still at the previous
    bound is 0.125-0.25 m/s slow there) ..."""
    max_vx_error: float = 0.3
    """... and its mean |v_x - v_x_cmd| at most this [m/s] ..."""
    min_contact_fraction: float = 0.08
    """... and its foot is on the ground in at least this fraction of its steps (hop_in_place: 0.14; the flying
    hop_forward policy of the committed run without a curriculum: 0.05) ..."""
    min_hop_hz: float = 1.0
    """... and it touches down at least this often per top-band env-second [Hz]: without this test the H200 run of
    docs/runs/gpu_recipe_h200/ was promoted to 1.25 m/s at a training contact fraction of 0.09-0.10 while flying,
    0.16-0.73 hops/s at 1-1.5 m/s (it hops at 1.1-1.9 Hz at 0-0.5 m/s). Runs made before this field existed were
    promoted without it (``ADDED_FIELDS``) ..."""
    max_falls_per_s: float = 0.05
    """... and all envs together end in a failure at most this often per env-second (one per 20 s; a policy that has
    not learned to stay up falls within 1-3 s, 0.3-1 per env-second; the committed hop_in_place policy falls about
    0.006 times per env-second in training, under the contact and mass randomization)."""

    waste_start_scale: float = 1.0
    """The energy curriculum: the waste weight is scaled by this in [0, 1] until the bound nears the top of the range
    (1: no energy curriculum, the default). Speed first, then efficiency: the waste term cannot pay for running slow
    while the policy learns to track the commands (an option beyond the paper, docs/TRAINING.md)."""
    waste_ramp_margin_vx: float = 0.0
    """The ramp starts once the bound is within this of the top of ``vx_cmd_range`` [m/s] (0: at the top)."""
    waste_ramp_steps: int = 4800
    """Control steps of the linear ramp from ``waste_start_scale`` to 1 (4800: 200 iterations of 24 steps)."""
    vel_err_from_vx: float = 0.0
    """The linear speed-error cost (``reward.w_vel_err``) is off until the bound first reaches this [m/s]; 0: on from
    the start. From scratch on a GPU, ``w_vel_err`` 2 from the start held both seeds of sweep s15 in the falling mode
    every run passes through early (every episode ended on the tilt limit within 0.3 s for all 1,200 iterations, the
    bound never left 0.5 m/s), while from a policy that hops it met more grid cells (s14). With the bound's first
    step (1.0 m/s) as the threshold, the cost starts once the policy hops and tracks 0.5 m/s (an option beyond the
    paper, docs/TRAINING.md)."""

    def validate(self) -> None:
        check_numbers(
            self, positive=("step_vx", "min_samples", "check_every_steps", "waste_ramp_steps"), prefix="curriculum"
        )
        if not 0.0 <= self.waste_start_scale <= 1.0:  # (check_numbers has refused negative and non-finite values)
            raise ValueError(f"curriculum.waste_start_scale must be in [0, 1], got {self.waste_start_scale!r}")
        for name in ("min_samples", "check_every_steps", "waste_ramp_steps"):
            if isinstance(getattr(self, name), bool) or int(getattr(self, name)) != getattr(self, name):
                raise ValueError(f"curriculum.{name} must be an integer, got {getattr(self, name)!r}")


def initial_bound(cfg: CommandCurriculum, vx_range: tuple[float, float]) -> float:
    """The first upper bound of the sampled command: ``start_vx`` clamped into the range (its top when disabled)."""
    lo, hi = vx_range
    return min(max(cfg.start_vx, lo), hi) if cfg.enabled else hi


class CurriculumTracker:
    """Device-side statistics of the top band and the promotion decision (torch; the env calls :meth:`update`
    after every step).

    ``bound``, ``waste_scale`` and ``vel_err_scale`` are one-element float32 torch views of the device arrays the env's
    kernels read (the command bound, the energy curriculum's factor on the waste weight and the 0-or-1 factor on the
    linear speed-error cost's weight).
    """

    def __init__(
        self,
        cfg: CommandCurriculum,
        vx_range,
        control_dt: float,
        resample_steps: int,
        bound,
        waste_scale=None,
        vel_err_scale=None,
    ):
        import torch

        self.cfg = cfg
        self.lo, self.hi = float(vx_range[0]), float(vx_range[1])
        self.active = cfg.enabled and self.hi > self.lo
        self.control_dt = control_dt
        self.resample_steps = resample_steps
        self.settle_steps = int(round(cfg.settle_s / control_dt))
        self.bound = bound
        self.bound.fill_(initial_bound(cfg, vx_range))
        self.waste_scale = torch.ones_like(bound) if waste_scale is None else waste_scale
        self.vel_err_scale = torch.ones_like(bound) if vel_err_scale is None else vel_err_scale
        self.top_steps = 0  # control steps since the bound came within waste_ramp_margin_vx of the top
        self._set_waste_scale()
        self._set_vel_err_scale()
        # settled top-band steps, their summed |v_x error| and v_x error, their steps in contact; all env-steps and
        # their failures
        self._stats = torch.zeros(7, dtype=torch.float64, device=bound.device)
        self._prev_contact = None  # each env's foot contact of the previous step (touchdowns: 0 -> 1)
        self._steps = 0
        self.promotions = 0
        self.judged: dict[str, float] = {}
        """What the last decision saw: the top band's mean |v_x error|, v_x error, contact fraction and touchdowns per
        env-second, and the falls per env-second."""

    @property
    def ramps_waste(self) -> bool:
        """Whether the energy curriculum runs: the command curriculum is on and scales the waste weight below 1."""
        return self.active and self.cfg.waste_start_scale < 1.0

    @property
    def gates_vel_err(self) -> bool:
        """Whether the linear speed-error cost waits for the bound (``vel_err_from_vx`` > 0, the curriculum on)."""
        return self.active and self.cfg.vel_err_from_vx > 0.0

    @property
    def vx_cmd_max(self) -> float:
        return float(self.bound[0])  # host sync

    def update(self, v_x, v_x_cmd, contact, terminated, done, episode_length) -> None:
        """Add one step: tensors (N,) on the env's device, read after the step (resets and resampling done)."""
        if not self.active:
            return
        import torch

        phase = episode_length if self.resample_steps <= 0 else torch.remainder(episode_length, self.resample_steps)
        band = (v_x_cmd >= self.bound[0] - 0.5 * self.cfg.step_vx - 1e-6) & (phase >= self.settle_steps) & ~done
        bandf = band.to(torch.float64)
        self._stats[0] += bandf.sum()
        err = (v_x - v_x_cmd).to(torch.float64)
        self._stats[1] += (bandf * err.abs()).sum()
        self._stats[2] += (bandf * err).sum()
        self._stats[3] += (bandf * (contact != 0).to(torch.float64)).sum()
        self._stats[4] += float(v_x.shape[0])
        self._stats[5] += (terminated != 0).to(torch.float64).sum()
        down = contact != 0
        if self._prev_contact is not None:
            self._stats[6] += (bandf * (down & ~self._prev_contact).to(torch.float64)).sum()
        self._prev_contact = down & ~done  # a reset env starts in flight
        self._steps += 1
        if self._steps % self.cfg.check_every_steps == 0:
            # the bound before this decision (a host sync, only with the energy curriculum)
            near_top = self.ramps_waste and self.vx_cmd_max >= self.hi - self.cfg.waste_ramp_margin_vx - 1e-6
            self._decide()
            if near_top:  # the steps since the last check ran at this bound
                self.top_steps += self.cfg.check_every_steps
                self._set_waste_scale()

    def waste_scale_now(self) -> float:
        """The factor on the waste weight: ``waste_start_scale`` ramped to 1 over ``waste_ramp_steps`` from the step
        the bound came near the top (1 when the curriculum is off, as in evaluation)."""
        if not self.ramps_waste:
            return 1.0
        start = self.cfg.waste_start_scale
        return start + (1.0 - start) * min(1.0, self.top_steps / self.cfg.waste_ramp_steps)

    def _set_waste_scale(self) -> None:
        self.waste_scale.fill_(self.waste_scale_now())

    def vel_err_scale_now(self) -> float:
        """The factor on ``w_vel_err``: 0 while the bound is below ``vel_err_from_vx``, else 1 (1 when the curriculum
        is off or the field is 0). The bound never falls, so the cost, once on, stays on."""
        if not self.gates_vel_err:
            return 1.0
        return 1.0 if self.vx_cmd_max >= self.cfg.vel_err_from_vx - 1e-6 else 0.0

    def _set_vel_err_scale(self) -> None:
        self.vel_err_scale.fill_(self.vel_err_scale_now())

    def _decide(self) -> None:
        samples, err, bias, contact, env_steps, falls, touchdowns = (float(v) for v in self._stats.cpu())
        if samples < self.cfg.min_samples:
            return
        self._stats.zero_()
        cfg = self.cfg
        self.judged = {
            "vx_error": err / samples,
            "vx_bias": bias / samples,
            "contact_fraction": contact / samples,
            "falls_per_s": falls / (env_steps * self.control_dt),
            "hop_hz": touchdowns / (samples * self.control_dt),
        }
        ok = (
            abs(self.judged["vx_bias"]) <= cfg.max_vx_bias
            and self.judged["vx_error"] <= cfg.max_vx_error
            and self.judged["contact_fraction"] >= cfg.min_contact_fraction
            and self.judged["falls_per_s"] <= cfg.max_falls_per_s
            and self.judged["hop_hz"] >= cfg.min_hop_hz
        )
        if ok and self.vx_cmd_max < self.hi:
            self.bound.fill_(min(self.vx_cmd_max + cfg.step_vx, self.hi))
            self.promotions += 1
            if self.gates_vel_err:
                self._set_vel_err_scale()

    def state_dict(self) -> dict:
        return {"vx_cmd_max": self.vx_cmd_max, "promotions": self.promotions, "top_steps": self.top_steps}

    def load_state_dict(self, state: dict) -> None:
        """Continue from a saved level (``--resume``); the statistics start empty."""
        if self.active:
            self.bound.fill_(min(max(float(state["vx_cmd_max"]), self.lo), self.hi))
            self.promotions = int(state.get("promotions", 0))
            self.top_steps = int(state.get("top_steps", 0))
            self._set_waste_scale()
            self._set_vel_err_scale()
        self._stats.zero_()
