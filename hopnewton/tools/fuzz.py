"""Fuzz benchmark of the env, behind ``scripts/fuzz.py``: hostile inputs at scale, nothing non-finite may leak.

One run builds a :class:`hopnewton.env.env.HopEnv` of the task with widened domain randomization (body mass x0.5-2,
contact damping ratio 0.05-1, motor gains 0-1.5, tilted, spinning and falling initial states) and steps it
``steps`` times. Before every step it draws, per action entry, a uniform action in [-1, 1), or with probability
``p_extreme`` an extreme one (+-1e6, +-3e38 or uniform in +-[2, 1e6]), or with probability ``p_nonfinite`` NaN or
+-inf; and per env, with probability ``p_command``, a new command written into the env's command arrays (as
``scripts/evaluate.py`` pins them): v_x,cmd and z_tgt uniform in +-1e6 or in the plausible [-5, 5] / [0, 3].
Every ``state_every`` steps, ``p_state`` of the envs get a NaN joint state (a diverged solver), which the env
must catch, reset and count.

It reports the resets by cause (``Termination/*`` of the env, and timeouts), the non-finite states the env
caught (``Health/nonfinite_resets``), the action counters it logged (``Health/clipped_actions`` and
``Health/nonfinite_actions``, which must equal what was injected) and every non-finite number that reached the
policy or critic observation, the reward, the episode log or the throttle handed to the physics. Those leaks
must be zero: the exit status is 1 otherwise. Counts stay on the device until the end (no host sync per step).

    python scripts/fuzz.py                                   # CPU, 64 envs x 200 steps
    python scripts/fuzz.py --device cuda:0 --num-envs 4096 --steps 2000
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from hopnewton.util.cli import parse

NONFINITE = (math.nan, math.inf, -math.inf)
EXTREME = (1.0e6, -1.0e6, 3.0e38, -3.0e38)
LEAK_KEYS = ("obs_policy", "obs_critic", "reward", "episode_log", "throttle")


class FuzzError(ValueError):
    """A user error (bad option): printed as one line, exit status 2."""


@dataclass
class FuzzConfig:
    """What one fuzz run does. Probabilities are per action entry, per env and step, or per env."""

    task: str = "hop_forward"
    """Task whose env is fuzzed."""
    device: str = "cpu"
    """cpu or cuda:K."""
    num_envs: int = 64
    """Parallel envs."""
    steps: int = 200
    """Control steps; env-steps = num_envs x steps."""
    seed: int = 0
    """Seed of the hostile inputs and of the envs, in [0, 2^31)."""
    p_extreme: float = 0.05
    """Probability of an extreme finite action entry (clipped by the env)."""
    p_nonfinite: float = 0.05
    """Probability of a NaN / +-inf action entry (throttle 0 in the env)."""
    p_command: float = 0.05
    """Probability per env and step of a new random command, half of them extreme (+-1e6)."""
    p_state: float = 0.02
    """Fraction of envs given a NaN joint state every ``state_every`` steps."""
    state_every: int = 10
    """Steps between NaN-state injections."""

    def validate(self) -> None:
        import tasks

        if self.task not in tasks.TASKS:
            raise FuzzError(f"unknown task '{self.task}'; available tasks: {', '.join(tasks.TASKS)}")
        if self.steps <= 0 or self.state_every <= 0:
            raise FuzzError(f"--steps and --state-every must be positive, got {self.steps}, {self.state_every}")
        for name in ("p_extreme", "p_nonfinite", "p_command", "p_state"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise FuzzError(f"--{name.replace('_', '-')} must be in [0, 1], got {value}")
        if self.p_extreme + self.p_nonfinite > 1.0:
            raise FuzzError("--p-extreme + --p-nonfinite must be at most 1")
        if not 0 <= self.seed < 2**31:
            raise FuzzError(f"--seed must be in [0, 2^31), got {self.seed}")
        from hopnewton.util.limits import ResourceError, check_num_envs

        try:
            check_num_envs(self.num_envs, self.device)
        except ResourceError as exc:
            raise FuzzError(str(exc)) from None


def fuzz_env_config(cfg: FuzzConfig):
    """The task's env config with the fuzz's size, device, seed and widened randomization."""
    import tasks
    from hopnewton.env.config import RandomizationConfig

    env_cfg, _ = tasks.load(cfg.task)
    return replace(
        env_cfg,
        num_envs=cfg.num_envs,
        device=cfg.device,
        seed=cfg.seed,
        init_z_range=(0.05, 1.5),
        init_vz_range=(-3.0, 3.0),
        init_tilt_rad=0.8,
        init_rate_rad_s=5.0,
        randomization=RandomizationConfig(
            enabled=True, mass_scale=(0.5, 2.0), contact_dampratio=(0.05, 1.0), motor_gain=(0.0, 1.5)
        ),
    )


def _pick(values: tuple[float, ...], shape, gen, device):
    import torch

    table = torch.tensor(values, device=device)
    return table[torch.randint(len(values), shape, generator=gen, device=device)]


def run_fuzz(cfg: FuzzConfig, log=print) -> dict:
    """Run the fuzz of ``cfg``; returns the report (see the module docstring)."""
    import torch
    import warp as wp

    from hopnewton.env.env import HopEnv
    from hopnewton.env.kernels import TERMINATION_CAUSES

    cfg.validate()
    env = HopEnv(fuzz_env_config(cfg))
    dev = torch.device(env.device)
    n, steps = env.num_envs, cfg.steps
    gen = torch.Generator(device=dev).manual_seed(cfg.seed)
    vx_cmd, z_tgt = wp.to_torch(env.v_x_cmd), wp.to_torch(env.z_tgt)
    throttle = wp.to_torch(env.throttle)
    entries = n * env.num_actions

    def zero():
        return torch.zeros((), dtype=torch.int64, device=dev)

    injected = {"extreme_actions": zero(), "nonfinite_actions": zero(), "commands": zero(), "nonfinite_states": 0}
    logged = {"clipped_actions": zero(), "nonfinite_actions": zero()}
    leaks = {k: zero() for k in LEAK_KEYS}
    resets = {name: zero() for name in ("timeout", *TERMINATION_CAUSES[1:])}
    caught0 = int(env._nonfinite_t.sum())
    nan_q = wp.array(torch.full((n, 8), math.nan).numpy(), dtype=float, device=env.wp_device)
    nan_qd = wp.array(torch.full((n, 7), math.nan).numpy(), dtype=float, device=env.wp_device)

    def nonfinite(t: torch.Tensor) -> torch.Tensor:
        return (~torch.isfinite(t)).sum()

    t0 = time.perf_counter()
    for k in range(steps):
        actions = 2.0 * torch.rand((n, 4), generator=gen, device=dev) - 1.0
        u = torch.rand((n, 4), generator=gen, device=dev)
        extreme = u < cfg.p_extreme
        bad = (u >= cfg.p_extreme) & (u < cfg.p_extreme + cfg.p_nonfinite)
        sign = torch.where(torch.rand((n, 4), generator=gen, device=dev) < 0.5, -1.0, 1.0)
        spread = sign * (2.0 + (1.0e6 - 2.0) * torch.rand((n, 4), generator=gen, device=dev))
        fixed = _pick(EXTREME, (n, 4), gen, dev)
        actions = torch.where(extreme, torch.where(u < cfg.p_extreme / 2, fixed, spread), actions)
        actions = torch.where(bad, _pick(NONFINITE, (n, 4), gen, dev), actions)
        injected["extreme_actions"] += extreme.sum()
        injected["nonfinite_actions"] += bad.sum()

        new_cmd = torch.rand(n, generator=gen, device=dev) < cfg.p_command
        huge = torch.rand(n, generator=gen, device=dev) < 0.5
        vx = torch.where(huge, 2.0e6, 10.0) * (torch.rand(n, generator=gen, device=dev) - 0.5)
        zt = torch.where(
            huge,
            2.0e6 * (torch.rand(n, generator=gen, device=dev) - 0.5),
            3.0 * torch.rand(n, generator=gen, device=dev),
        )
        vx_cmd.copy_(torch.where(new_cmd, vx, vx_cmd))
        z_tgt.copy_(torch.where(new_cmd, zt, z_tgt))
        injected["commands"] += new_cmd.sum()

        if cfg.p_state > 0 and k % cfg.state_every == cfg.state_every - 1:
            mask = torch.rand(n, generator=gen, device=dev) < cfg.p_state
            count = int(mask.sum())  # one host sync every state_every steps
            if count:
                env.sim.reset(wp.from_torch(mask), nan_q, nan_qd)
                injected["nonfinite_states"] += count

        obs, rew, dones, extras = env.step(actions)
        leaks["obs_policy"] += nonfinite(obs["policy"])
        leaks["obs_critic"] += nonfinite(obs["critic"])
        leaks["reward"] += nonfinite(rew)
        leaks["throttle"] += nonfinite(throttle)
        log_values = extras["log"]
        for value in log_values.values():
            leaks["episode_log"] += nonfinite(value)
        logged["clipped_actions"] += torch.round(log_values["Health/clipped_actions"] * entries).to(torch.int64)
        logged["nonfinite_actions"] += torch.round(log_values["Health/nonfinite_actions"] * entries).to(torch.int64)
        done = dones.bool()
        time_out = extras["time_outs"]
        resets["timeout"] += (done & time_out).sum()
        for c, name in enumerate(TERMINATION_CAUSES[1:], start=1):
            resets[name] += (done & ~time_out & (env._cause_t == c)).sum()
    wp.synchronize_device(env.wp_device)
    wall = time.perf_counter() - t0

    def ints(d: dict) -> dict:
        return {k: int(v) for k, v in d.items()}

    injected, logged, leaks, resets = ints(injected), ints(logged), ints(leaks), ints(resets)
    caught = int(env._nonfinite_t.sum()) - caught0
    mismatch = {
        "clipped_actions": logged["clipped_actions"] - injected["extreme_actions"],
        "nonfinite_actions": logged["nonfinite_actions"] - injected["nonfinite_actions"],
        "nonfinite_states": min(0, caught - injected["nonfinite_states"]),  # more caught is fine (the solver's own)
    }
    report = {
        "settings": asdict(cfg),
        "device_name": str(env.wp_device.name),
        "env_steps": n * steps,
        "wall_s": wall,
        "env_steps_per_s": n * steps / wall if wall > 0 else None,
        "injected": injected,
        "logged": logged,
        "resets": resets,
        "nonfinite_states_caught": caught,
        "leaks": leaks,
        "counter_mismatch": mismatch,
        "ok": not any(leaks.values()) and not any(mismatch.values()),
    }
    log(summary(report))
    return report


def summary(report: dict) -> str:
    """The report as a few lines of text."""
    s, inj = report["settings"], report["injected"]
    resets = ", ".join(f"{k} {v}" for k, v in report["resets"].items())
    leaks = ", ".join(f"{k} {v}" for k, v in report["leaks"].items())
    mism = ", ".join(f"{k} {v}" for k, v in report["counter_mismatch"].items())
    rate = report["env_steps_per_s"] or 0.0
    return "\n".join(
        [
            f"[fuzz] {s['task']} on {s['device']} ({report['device_name']}): {s['num_envs']} envs x {s['steps']} "
            f"steps = {report['env_steps']} env-steps in {report['wall_s']:.1f} s ({rate:.3g} env-steps/s)",
            f"[fuzz] injected: {inj['extreme_actions']} extreme and {inj['nonfinite_actions']} non-finite action "
            f"entries, {inj['commands']} commands, {inj['nonfinite_states']} NaN states",
            f"[fuzz] resets: {resets}; non-finite states caught: {report['nonfinite_states_caught']}",
            f"[fuzz] logged: clipped {report['logged']['clipped_actions']}, non-finite "
            f"{report['logged']['nonfinite_actions']} (mismatch vs injected: {mism})",
            f"[fuzz] non-finite leaks: {leaks} -> {'OK' if report['ok'] else 'FAILED'}",
        ]
    )


@dataclass
class FuzzArgs(FuzzConfig):
    """Fuzz the env with hostile actions, commands and states: ``scripts/fuzz.py``'s options."""

    json: Path | None = None
    """Also write the report here."""
    overwrite: bool = False
    """Replace --json if it exists."""


def parse_args(argv: list[str] | None = None) -> tuple[FuzzConfig, Path | None, bool]:
    """The command line as (the run's ``FuzzConfig``, --json, --overwrite)."""
    a = parse(FuzzArgs, argv)
    cfg = FuzzConfig(**{f.name: getattr(a, f.name) for f in fields(FuzzConfig)})
    return cfg, a.json, a.overwrite


def main(argv: list[str] | None = None) -> int:
    """Exit status 0 when nothing leaked and the counters match, 1 otherwise, 2 for a bad option."""
    from hopnewton import quiet_warp
    from hopnewton.util.cli import run_cli
    from hopnewton.util.outputs import OutputError, check_output_file

    ok = [True]

    def body() -> None:
        cfg, json_path, overwrite = parse_args(argv)
        cfg.validate()
        if json_path is not None:
            check_output_file(json_path, overwrite, "--json")
        quiet_warp()
        report = run_fuzz(cfg)
        if json_path is not None:
            json_path.parent.mkdir(parents=True, exist_ok=True)
            json_path.write_text(json.dumps(report, indent=1) + "\n")
            print(f"[fuzz] wrote {json_path}")
        ok[0] = report["ok"]

    status = run_cli(body, (FuzzError, OutputError))
    return status or (0 if ok[0] else 1)


if __name__ == "__main__":
    sys.exit(main())
