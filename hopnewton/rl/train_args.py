"""``scripts/train.py``'s options and everything checked before a run starts: the configs it builds (task
defaults, presets, ``key=value`` overrides), PPO numbers, sizes, the log root. The parser is
:func:`hopnewton.apps.train.parse_args`."""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

from tyro.conf import Positional, Suppress, arg

from hopnewton import REPO_ROOT
from hopnewton.rl.checkpoints import TrainError, final_checkpoint
from hopnewton.util.config_tree import OverrideError


@dataclass
class TrainArgs:
    """``scripts/train.py``'s options (the flags, one field each, with their help and defaults)."""

    task: str = "hop_forward"
    """Task name (tasks/__init__.py)."""
    num_envs: int | None = None
    """Parallel envs; None: the task's budget (4096 on CUDA, 64 on a CPU)."""
    device: str | None = None
    """cpu or cuda:K; None: CUDA when available."""
    max_iterations: int | None = None
    """PPO iterations of the whole training, which --resume continues to; None: the task's budget."""
    seed: int = 0
    """Seed of the envs and of PPO, in [0, 2^31)."""
    run_name: str = "run"
    """Suffix of the run folder (logs/<task>/<time>_<run_name>)."""
    resume: str | None = None
    """Continue the training of this checkpoint (model_*.pt) to its budget."""
    init_from: Annotated[str | None, arg(metavar="CKPT")] = None
    """Start from this checkpoint's actor and critic weights (normalizers included) with a fresh optimizer and
    iteration 0, e.g. a committed models/<task>/model_*.pt (excludes --resume)."""
    from_scratch: bool = False
    """On a CPU, start from random weights instead of the task's committed starting policy (tasks/: cpu_init_from);
    a GPU run always starts from scratch."""
    logger: Literal["tensorboard", "wandb"] = "tensorboard"
    """Where the training curves go."""
    log_root: Path = REPO_ROOT / "logs"
    """Where the run folders go."""
    time_limit_s: float | None = None
    """Stop (save, export) after the iteration that crosses this many seconds."""
    ppo_preset: Literal["task", "paper"] = "task"
    """task: the task's PPO config (GPU scale); paper: Table II mapped onto rsl-rl (tasks/ppo.py)."""
    reward_preset: Literal["task", "paper"] = "task"
    """task: the task's reward (the recipe); paper: the paper's reward as written (RewardConfig.paper),
    with the task's ablation applied on top."""
    final_eval: bool = True
    """End with a short evaluation of the final policy and its summary line; --no-final-eval skips it."""
    overrides: Annotated[list[str], Positional, arg(metavar="key=value")] = field(default_factory=list)
    """Config fields to override, anywhere on the line, e.g. env.reward.w_phase=0 ppo.algorithm.learning_rate=3e-4
    (a run's config.json lists every key)."""
    argv: Suppress[tuple[str, ...]] = ()
    """The command line as given (record.json)."""


def default_device() -> str:
    import torch
    import warp as wp

    return "cuda:0" if torch.cuda.is_available() and wp.is_cuda_available() else "cpu"


def build_configs(args: TrainArgs):
    """(EnvConfig, PPO dict) of the task with the CLI's settings and then its ``key=value`` overrides applied
    (``tasks.load``)."""
    import tasks

    try:
        env_cfg, ppo_cfg = tasks.default_config(args.task)
        budget = tasks.budget(args.task)
    except tasks.UnknownTaskError as exc:
        raise TrainError(str(exc)) from None
    if args.reward_preset == "paper":
        env_cfg.reward = paper_reward(args.task)
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    rank = int(os.environ.get("RANK", "0"))
    device = args.device or default_device()
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        device = f"cuda:{local_rank}"
    if args.num_envs is not None and args.num_envs <= 0:
        raise TrainError(f"--num-envs must be positive, got {args.num_envs}")
    if args.max_iterations is not None and args.max_iterations <= 0:
        raise TrainError(f"--max-iterations must be positive, got {args.max_iterations}")
    if args.resume and args.init_from:
        raise TrainError("--resume and --init-from exclude each other: continue a run, or start one from weights")
    if not args.run_name or any(c in args.run_name for c in "/\\\0") or args.run_name in (".", ".."):
        raise TrainError(f"--run-name must be a plain folder-name suffix (no '/'), got {args.run_name!r}")
    if not 0 <= args.seed < 2**31:
        raise TrainError(f"--seed must be in [0, 2^31), got {args.seed}")
    if args.time_limit_s is not None and not (0 < args.time_limit_s < math.inf):
        raise TrainError(f"--time-limit-s must be a positive finite number of seconds, got {args.time_limit_s}")
    env_cfg.num_envs = args.num_envs or (budget.cpu_num_envs if device == "cpu" else budget.cuda_num_envs)
    if args.ppo_preset == "paper":
        from tasks.ppo import paper_ppo

        ppo_cfg = paper_ppo(env_cfg.num_envs)
    env_cfg.device = device
    env_cfg.seed = args.seed + rank
    ppo_cfg["logger"] = args.logger
    ppo_cfg["seed"] = args.seed + rank
    ppo_cfg["run_name"] = args.run_name
    try:  # the overrides last, over the settings above
        env_cfg, ppo_cfg = tasks.load(args.task, args.overrides, config=(env_cfg, ppo_cfg))
    except OverrideError as exc:
        raise TrainError(str(exc)) from None
    check_ppo(ppo_cfg, env_cfg.num_envs)
    return env_cfg, ppo_cfg


# (key path, lower bound, bound included, upper bound, bound included) of every number PPO takes.
_PPO_RANGES = (
    (("num_steps_per_env",), 1, True, math.inf, False),
    (("save_interval",), 1, True, math.inf, False),
    (("algorithm", "learning_rate"), 0.0, False, math.inf, False),
    (("algorithm", "desired_kl"), 0.0, False, math.inf, False),
    (("algorithm", "num_learning_epochs"), 1, True, math.inf, False),
    (("algorithm", "num_mini_batches"), 1, True, math.inf, False),
    (("algorithm", "clip_param"), 0.0, False, math.inf, False),
    (("algorithm", "value_loss_coef"), 0.0, True, math.inf, False),
    (("algorithm", "entropy_coef"), 0.0, True, math.inf, False),
    (("algorithm", "gamma"), 0.0, False, 1.0, True),
    (("algorithm", "lam"), 0.0, True, 1.0, True),
    (("algorithm", "max_grad_norm"), 0.0, False, math.inf, False),
    (("actor", "distribution_cfg", "init_std"), 0.0, False, math.inf, False),
)


def check_ppo(ppo: dict, num_envs: int) -> None:
    """Every number of the PPO config finite and in its range, and the minibatches no larger than the batch."""
    for path, lo, lo_in, hi, hi_in in _PPO_RANGES:
        node = ppo
        for key in path:
            node = node.get(key) if isinstance(node, dict) else None
        if node is None:
            continue
        name = "ppo." + ".".join(path)
        ok = isinstance(node, int | float) and not isinstance(node, bool) and math.isfinite(node)
        ok = ok and (node >= lo if lo_in else node > lo) and (node <= hi if hi_in else node < hi)
        if not ok:
            left, right = "[" if lo_in else "(", "]" if hi_in else ")"
            raise TrainError(f"{name} must be a finite number in {left}{lo}, {hi}{right}, got {node!r}")
    batch = num_envs * ppo["num_steps_per_env"]
    if ppo["algorithm"]["num_mini_batches"] > batch:
        raise TrainError(
            f"ppo.algorithm.num_mini_batches = {ppo['algorithm']['num_mini_batches']} exceeds the batch of "
            f"{batch} samples (num_envs x num_steps_per_env)"
        )


def check_size(num_envs: int, device: str, steps_per_env: int) -> None:
    """The device exists (cpu, or a cuda:K that torch and Warp see) and the env and PPO's rollout storage fit its
    memory (``hopnewton.util.limits``); else TrainError."""
    from hopnewton.util.limits import PPO_BYTES_PER_ENV_STEP, ResourceError, check_num_envs

    try:
        check_num_envs(num_envs, device, extra_bytes=num_envs * steps_per_env * PPO_BYTES_PER_ENV_STEP)
    except ResourceError as exc:
        raise TrainError(str(exc)) from None


def make_log_dir(root: Path, task: str, run_name: str) -> Path:
    """``root/task/<time>_<run_name>``, made now; a second run in the same second gets ``_2``, ``_3``, ..."""
    stamp = time.strftime("%Y-%m-%d_%H-%M-%S")
    parent = root / task
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TrainError(f"cannot make the log directory {parent}: {exc.strerror or exc}") from None
    if not os.access(parent, os.W_OK):
        raise TrainError(f"log directory {parent} is not writable")
    for k in range(1, 1000):
        log_dir = parent / (f"{stamp}_{run_name}" if k == 1 else f"{stamp}_{run_name}_{k}")
        try:
            log_dir.mkdir()
            return log_dir
        except FileExistsError:
            continue
    raise TrainError(f"cannot find a free run directory name under {parent}")


def check_log_root(root: Path) -> None:
    """The log root can be made and written (checked before the env is built; nothing is made here)."""
    probe = root
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK):
        raise TrainError(f"cannot make the log directory {root}: {probe} is not a writable directory")


def default_init(args: TrainArgs, device: str) -> str | None:
    """``--init-from``, else on a CPU the task's committed starting policy (``TrainBudget.cpu_init_from``) unless
    ``--from-scratch`` or ``--resume``; None on a GPU."""
    import tasks

    if args.init_from or args.resume or args.from_scratch or device != "cpu":
        return args.init_from
    task = tasks.budget(args.task).cpu_init_from
    if task is None:
        return None
    from hopnewton import MODELS_DIR

    return str(final_checkpoint(MODELS_DIR / task))


def max_iterations(args: TrainArgs, device: str = "cuda") -> int:
    """--max-iterations, else the task's budget: ``TrainBudget.cpu_max_iterations`` for a CPU run that starts from
    the committed policy (``default_init``), ``max_iterations`` otherwise (a GPU, or a CPU run from scratch)."""
    import tasks

    if args.max_iterations is not None:
        return args.max_iterations
    budget = tasks.budget(args.task)
    committed_start = default_init(args, device) is not None and not args.init_from
    if device == "cpu" and committed_start and budget.cpu_max_iterations is not None:
        return budget.cpu_max_iterations
    return budget.max_iterations


def paper_reward(task: str):
    """The paper's reward (``RewardConfig.paper``) with the task's ablation (the weights it zeroes or swaps) applied."""
    import dataclasses

    import tasks
    from hopnewton.env.rewards import RewardConfig

    base, ablated = tasks.load("hop_forward")[0].reward, tasks.load(task)[0].reward
    changed = {f.name: getattr(ablated, f.name) for f in dataclasses.fields(ablated) if f.name.startswith("w_")}
    changed = {k: v for k, v in changed.items() if v != getattr(base, k)}
    return dataclasses.replace(RewardConfig.paper(), **changed)
