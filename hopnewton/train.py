"""Training entry point behind ``scripts/train.py``: config, run directory, rsl-rl runner, export.

Run directory ``logs/<task>/<YYYY-mm-dd_HH-MM-SS>_<run>/``: TensorBoard events, ``config.json``,
``model_<it>.pt`` checkpoints, and at the end ``exported/policy.pt`` (TorchScript) and
``exported/policy.onnx``, both mapping the 18-D observation straight to throttles in [0, 1].

Multi-GPU: under ``torchrun --nproc_per_node=N`` each rank builds its env on ``cuda:LOCAL_RANK``
with seed ``seed + RANK``; rsl-rl averages gradients over NCCL and only rank 0 logs and saves.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hopnewton import REPO_ROOT, quiet_warp
from hopnewton.config import OverrideError, apply_override, to_jsonable


class TrainError(RuntimeError):
    """A user error: printed as one line, exit status 2."""


@dataclass
class TrainArgs:
    task: str
    num_envs: int | None
    device: str | None
    max_iterations: int | None
    seed: int
    run_name: str
    resume: str | None
    logger: str
    log_root: Path
    overrides: list[str]
    time_limit_s: float | None = None
    ppo_preset: str = "task"
    reward_preset: str = "task"
    argv: tuple[str, ...] = ()


class _TimeUp(Exception):
    """Raised after the iteration that crossed ``--time-limit-s``; training then ends normally."""


def parse_args(argv: list[str] | None = None) -> TrainArgs:
    p = argparse.ArgumentParser(
        description="Train a hopping policy with rsl-rl PPO.",
        epilog="Trailing key=value pairs override config fields, e.g. env.reward.w_phase=0 "
        "ppo.algorithm.learning_rate=3e-4 (see config.json of a run for every key).",
    )
    p.add_argument("--task", default="hop_forward", help="task name (see tasks/__init__.py)")
    p.add_argument("--num-envs", type=int, default=None, help="default: the task's budget (4096 on CUDA, 64 on CPU)")
    p.add_argument("--device", default=None, help="cpu or cuda:K (default: CUDA when available)")
    p.add_argument("--max-iterations", type=int, default=None, help="PPO iterations (default: the task's budget)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--run-name", default="run")
    p.add_argument("--resume", default=None, help="checkpoint (model_*.pt) to continue from")
    p.add_argument("--logger", choices=("tensorboard", "wandb"), default="tensorboard")
    p.add_argument("--log-root", type=Path, default=REPO_ROOT / "logs")
    p.add_argument(
        "--time-limit-s", type=float, default=None, help="stop (save, export) after the iteration that crosses this"
    )
    p.add_argument(
        "--ppo-preset",
        choices=("task", "paper"),
        default="task",
        help="task: the task's PPO config (GPU-scale default); paper: Table II mapped onto rsl-rl (tasks/ppo.py)",
    )
    p.add_argument(
        "--reward-preset",
        choices=("task", "paper"),
        default="task",
        help="task: the task's reward (the recipe); paper: the paper's reward as written (RewardConfig.paper), "
        "with the task's ablation applied on top",
    )
    p.add_argument("overrides", nargs="*", metavar="key=value")
    a = p.parse_intermixed_args(argv)
    return TrainArgs(
        a.task,
        a.num_envs,
        a.device,
        a.max_iterations,
        a.seed,
        a.run_name,
        a.resume,
        a.logger,
        a.log_root,
        a.overrides,
        a.time_limit_s,
        a.ppo_preset,
        a.reward_preset,
        tuple(argv if argv is not None else sys.argv[1:]),
    )


def default_device() -> str:
    import torch
    import warp as wp

    return "cuda:0" if torch.cuda.is_available() and wp.is_cuda_available() else "cpu"


def build_configs(args: TrainArgs):
    """(EnvConfig, PPO dict) of the task with the CLI's settings and overrides applied."""
    import tasks

    try:
        env_cfg, ppo_cfg = tasks.load(args.task)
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
    env_cfg.num_envs = args.num_envs or (budget.cpu_num_envs if device == "cpu" else budget.cuda_num_envs)
    if args.ppo_preset == "paper":
        from tasks.ppo import paper_ppo

        ppo_cfg = paper_ppo(env_cfg.num_envs)
    env_cfg.device = device
    env_cfg.seed = args.seed + rank
    ppo_cfg["logger"] = args.logger
    ppo_cfg["seed"] = args.seed + rank
    ppo_cfg["run_name"] = args.run_name
    root = {"env": env_cfg, "ppo": ppo_cfg}
    for item in args.overrides:
        try:
            apply_override(root, item)
        except OverrideError as exc:
            raise TrainError(str(exc)) from None
    return root["env"], root["ppo"]


def max_iterations(args: TrainArgs) -> int:
    """--max-iterations, else the task's budget."""
    import tasks

    return args.max_iterations if args.max_iterations is not None else tasks.budget(args.task).max_iterations


def paper_reward(task: str):
    """The paper's reward (``RewardConfig.paper``) with the task's ablation (the weights it zeroes or swaps) applied."""
    import dataclasses

    import tasks
    from hopnewton.rewards import RewardConfig

    base, ablated = tasks.load("hop_forward")[0].reward, tasks.load(task)[0].reward
    changed = {f.name: getattr(ablated, f.name) for f in dataclasses.fields(ablated) if f.name.startswith("w_")}
    changed = {k: v for k, v in changed.items() if v != getattr(base, k)}
    return dataclasses.replace(RewardConfig.paper(), **changed)


def check_checkpoint(path: str) -> dict:
    """Load a checkpoint on the CPU or raise TrainError; nothing is written."""
    import torch

    p = Path(path)
    if not p.is_file():
        raise TrainError(f"checkpoint not found: {p}")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise TrainError(
            f"cannot read checkpoint {p}: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}"
        ) from None
    if not isinstance(ckpt, dict) or "actor_state_dict" not in ckpt:
        raise TrainError(f"{p} is not an rsl-rl checkpoint (no actor_state_dict)")
    return ckpt


class ProgressPrinter:
    """Replaces rsl-rl's multi-line console block with one line per iteration."""

    def __init__(self, runner, total_iterations: int, num_envs: int, steps_per_env: int, time_limit_s=None):
        self.runner = runner
        self.time_limit_s = time_limit_s
        self.total = total_iterations
        self.samples = num_envs * steps_per_env
        self.t0 = time.time()
        self.done = 0
        self.history: list[dict] = []
        self._log = runner.logger.log
        runner.logger.log = self

    def _extra(self, key: str) -> float | None:
        import torch

        vals = [e[key] for e in self.runner.logger.ep_extras if key in e]
        vals = [v.reshape(-1).float().cpu() for v in vals if isinstance(v, torch.Tensor) and v.numel()]
        return float(torch.cat(vals).mean()) if vals else None

    def __call__(self, *, it, collect_time, learn_time, **kw):
        import statistics

        power, vx_err, apex, contact, fell = (
            self._extra(k)
            for k in (
                "Metrics/power_w",
                "Metrics/vx_error",
                "Metrics/apex_error",
                "Metrics/contact_fraction",
                "Metrics/fell",
            )
        )
        rew = self.runner.logger.rewbuffer
        with contextlib.redirect_stdout(io.StringIO()):
            self._log(it=it, collect_time=collect_time, learn_time=learn_time, **kw)
        self.done += 1
        elapsed = time.time() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        mean_reward = statistics.mean(rew) if len(rew) else None
        self.history.append(
            {
                "iteration": it + 1,
                "wall_s": round(elapsed, 3),
                "env_steps": self.done * self.samples,
                "mean_reward": mean_reward,
                "power_w": power,
                "vx_error": vx_err,
                "apex_error": apex,
                "contact_fraction": contact,
                "fell": fell,
            }
        )

        def fmt(v, f):
            return "-" if v is None else format(v, f)

        print(
            f"it {it + 1:>5}/{self.total} | {self.samples / (collect_time + learn_time):>8.0f} steps/s "
            f"(learn {100 * learn_time / (collect_time + learn_time):.0f}%) | reward "
            f"{fmt(mean_reward, '8.2f')} | power {fmt(power, '.2f')} W | "
            f"vx err {fmt(vx_err, '.2f')} m/s | apex err {fmt(apex, '.3f')} m | contact {fmt(contact, '.2f')} | "
            f"ETA {eta / 60:.1f} min",
            flush=True,
        )
        if self.time_limit_s is not None and elapsed > self.time_limit_s and self.done < self.total:
            print(f"[hopnewton] time limit {self.time_limit_s:.0f} s reached after {self.done} iterations", flush=True)
            raise _TimeUp

    def write_csv(self, path: Path) -> None:
        """The per-iteration history (wall-clock, env-steps, episode metrics) as CSV."""
        import csv

        if not self.history:
            return
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(self.history[0]))
            writer.writeheader()
            writer.writerows(self.history)


def export_policy(runner, out_dir: Path, task: str, env_cfg) -> dict[str, Path]:
    """TorchScript and ONNX policies: observation (.., 18) -> throttle (.., 4) in [0, 1]."""
    import torch

    from hopnewton.policy import ThrottlePolicy, policy_metadata

    out_dir.mkdir(parents=True, exist_ok=True)
    actor = runner.alg.get_policy()
    meta = policy_metadata(task, env_cfg)
    jit_module = ThrottlePolicy(actor.as_jit()).to("cpu").eval()
    scripted = torch.jit.script(jit_module)
    jit_path = out_dir / "policy.pt"
    scripted.save(str(jit_path), _extra_files={"metadata.json": json.dumps(meta)})
    onnx_module = ThrottlePolicy(actor.as_onnx(verbose=False)).to("cpu").eval()
    onnx_path = out_dir / "policy.onnx"
    with contextlib.redirect_stdout(io.StringIO()):
        torch.onnx.export(
            onnx_module,
            (torch.zeros(1, meta["obs_dim"]),),
            str(onnx_path),
            input_names=["obs"],
            output_names=["throttle"],
            dynamic_axes={"obs": {0: "batch"}, "throttle": {0: "batch"}},
            opset_version=18,
            dynamo=False,
        )
    (out_dir / "metadata.json").write_text(json.dumps(meta, indent=2))
    return {"jit": jit_path, "onnx": onnx_path}


def export_checkpoint(checkpoint: Path, out_dir: Path | None = None) -> dict[str, Path]:
    """Export a run's ``model_*.pt`` (its run dir holds ``config.json``) as TorchScript + ONNX into ``out_dir``
    (default: ``exported_<checkpoint stem>/`` beside it)."""
    checkpoint = Path(checkpoint)
    check_checkpoint(str(checkpoint))
    config_path = checkpoint.parent / "config.json"
    if not config_path.is_file():
        raise TrainError(f"no config.json beside {checkpoint}: cannot tell its task and PPO config")
    config = json.loads(config_path.read_text())
    from rsl_rl.runners import OnPolicyRunner

    from hopnewton.config import run_env_config
    from hopnewton.env import HopEnv

    quiet_warp()
    env_cfg = run_env_config(config["task"], config["env"])
    env_cfg.num_envs, env_cfg.device = 1, "cpu"
    with contextlib.redirect_stdout(io.StringIO()):
        runner = OnPolicyRunner(HopEnv(env_cfg), config["ppo"], None, device="cpu")
        runner.load(str(checkpoint), map_location="cpu")
    return export_policy(runner, out_dir or checkpoint.parent / f"exported_{checkpoint.stem}", config["task"], env_cfg)


def git_commit() -> str:
    """$HOPNEWTON_COMMIT when set, else HEAD of the checkout (with ``-dirty`` for uncommitted changes), else unknown.
    A GPU host gets a copy of the working tree whose .git (if any) is not this checkout's: the caller names the
    commit in the variable (seen: the copy's own .git reported the session's first commit)."""
    if os.environ.get("HOPNEWTON_COMMIT"):
        return os.environ["HOPNEWTON_COMMIT"]
    try:
        head = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def device_name(device: str) -> str:
    import torch

    if device.startswith("cuda"):
        return torch.cuda.get_device_name(torch.device(device))
    return f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"


def run_record(args: TrainArgs, env_cfg, ppo_cfg, printer: ProgressPrinter, iterations: int, wall_s: float) -> dict:
    """What made a run: the command, seed, commit, device, wall-clock, env-steps and library versions."""
    import importlib.metadata as md

    versions = {}
    for pkg in ("warp-lang", "newton", "mujoco-warp", "torch", "rsl-rl-lib"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {
        "command": " ".join(["python", "scripts/train.py", *args.argv]),
        "task": args.task,
        "seed": ppo_cfg["seed"],
        "commit": git_commit(),
        "device": env_cfg.device,
        "device_name": device_name(env_cfg.device),
        "num_envs": env_cfg.num_envs,
        "iterations": iterations,
        "env_steps": iterations * env_cfg.num_envs * ppo_cfg["num_steps_per_env"],
        "wall_clock_s": round(wall_s, 1),
        "finished": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "versions": versions,
    }


def train(args: TrainArgs) -> Path | None:
    env_cfg, ppo_cfg = build_configs(args)
    iterations = max_iterations(args)
    if args.resume:
        check_checkpoint(args.resume)
    from hopnewton.model import read_asset

    read_asset(env_cfg.sim.asset)  # a missing or malformed USD fails here, before anything is written
    import torch

    quiet_warp()
    from rsl_rl.runners import OnPolicyRunner

    from hopnewton.env import HopEnv

    t_start = time.time()
    torch.manual_seed(ppo_cfg["seed"])
    rank = int(os.environ.get("RANK", "0"))
    log_dir = None
    if rank == 0:
        stamp = time.strftime("%Y-%m-%d_%H-%M-%S")
        log_dir = args.log_root / args.task / f"{stamp}_{args.run_name}"
        log_dir.mkdir(parents=True, exist_ok=False)
        config = {"task": args.task, "max_iterations": iterations, "resume": args.resume}
        config.update(env=to_jsonable(env_cfg), ppo=to_jsonable(ppo_cfg))
        (log_dir / "config.json").write_text(json.dumps(config, indent=2))
    env = HopEnv(env_cfg)
    runner = OnPolicyRunner(env, ppo_cfg, str(log_dir) if log_dir else None, device=env_cfg.device)
    if args.resume:
        runner.load(args.resume, map_location=env_cfg.device)
    if log_dir:
        print(
            f"[hopnewton] task {args.task} | {env_cfg.num_envs} envs on {env_cfg.device} | {iterations} iterations "
            f"| logs {log_dir}",
            flush=True,
        )
    printer = ProgressPrinter(runner, iterations, env_cfg.num_envs, ppo_cfg["num_steps_per_env"], args.time_limit_s)
    try:
        runner.learn(num_learning_iterations=iterations)
    except _TimeUp:
        if log_dir:
            runner.save(str(log_dir / f"model_{runner.current_learning_iteration}.pt"))
            runner.logger.stop_logging_writer()
    if log_dir:
        paths = export_policy(runner, log_dir / "exported", args.task, env_cfg)
        printer.write_csv(log_dir / "progress.csv")
        record = run_record(args, env_cfg, ppo_cfg, printer, printer.done, time.time() - t_start)
        (log_dir / "record.json").write_text(json.dumps(record, indent=2))
        print(f"[hopnewton] exported {paths['jit']} and {paths['onnx']}", flush=True)
    return log_dir


def main(argv: list[str] | None = None) -> int:
    from hopnewton.cli import run_cli
    from hopnewton.model import AssetError

    return run_cli(lambda: train(parse_args(argv)), (TrainError, AssetError))
