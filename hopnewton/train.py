"""Training entry point behind ``scripts/train.py``: config, run directory, rsl-rl runner, export.

Run directory ``logs/<task>/<YYYY-mm-dd_HH-MM-SS>_<run>/``: TensorBoard events, ``config.json``,
``model_<it>.pt`` checkpoints, and at the end ``exported/policy.pt`` (TorchScript) and
``exported/policy.onnx``, both mapping the 18-D observation straight to throttles in [0, 1].

Multi-GPU: under ``torchrun --nproc_per_node=N`` each rank builds its env on ``cuda:LOCAL_RANK``
with seed ``seed + RANK``; rsl-rl averages gradients over NCCL and only rank 0 logs and saves.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hopnewton import REPO_ROOT, quiet_warp
from hopnewton.cli import ArgumentParser, first_line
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
    final_eval: bool = True
    init_from: str | None = None
    from_scratch: bool = False


def parse_args(argv: list[str] | None = None) -> TrainArgs:
    p = ArgumentParser(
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
    p.add_argument(
        "--init-from",
        default=None,
        metavar="CKPT",
        help="start from this checkpoint's actor and critic weights (normalizers included) with a fresh optimizer "
        "and iteration 0, e.g. a committed models/<task>/model_*.pt (excludes --resume)",
    )
    p.add_argument(
        "--from-scratch",
        action="store_true",
        help="on a CPU, start from random weights instead of the task's committed starting policy (tasks/: "
        "cpu_init_from); a GPU run always starts from scratch",
    )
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
    p.add_argument(
        "--no-final-eval",
        dest="final_eval",
        action="store_false",
        help="skip the short evaluation of the final policy and its summary line",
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
        a.final_eval,
        a.init_from,
        a.from_scratch,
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
    root = {"env": env_cfg, "ppo": ppo_cfg}
    for item in args.overrides:
        try:
            apply_override(root, item)
        except OverrideError as exc:
            raise TrainError(str(exc)) from None
    check_ppo(root["ppo"], root["env"].num_envs)
    return root["env"], root["ppo"]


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
    memory (``hopnewton.limits``); else TrainError."""
    from hopnewton.limits import PPO_BYTES_PER_ENV_STEP, ResourceError, check_num_envs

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
    return str(final_checkpoint(REPO_ROOT / "models" / task))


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
        raise TrainError(f"cannot read checkpoint {p}: {first_line(exc)}") from None
    if not isinstance(ckpt, dict) or "actor_state_dict" not in ckpt:
        raise TrainError(f"{p} is not an rsl-rl checkpoint (no actor_state_dict)")
    return ckpt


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


def world_size() -> int:
    return int(os.environ.get("WORLD_SIZE", "1"))


def device_name(device: str) -> str:
    import torch

    if device.startswith("cuda"):
        return torch.cuda.get_device_name(torch.device(device))
    return f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"


def run_record(
    args: TrainArgs, env_cfg, ppo_cfg, iterations: int, wall_s: float, budget: int, start: int, stopped: bool
) -> dict:
    """What made a run: the command, seed, commit, device, wall-clock, env-steps, budget and library versions.
    ``iterations`` is how many this run did (of ``budget``, from iteration ``start``); ``stopped``: the time limit
    ended it early."""
    import importlib.metadata as md
    import shlex

    versions = {}
    for pkg in ("warp-lang", "newton", "mujoco-warp", "torch", "rsl-rl-lib"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {
        "command": shlex.join(["python", "scripts/train.py", *args.argv]),
        "task": args.task,
        "seed": ppo_cfg["seed"],
        "commit": git_commit(),
        "device": env_cfg.device,
        "device_name": device_name(env_cfg.device),
        "num_envs": env_cfg.num_envs,
        "world_size": world_size(),
        "max_iterations": budget,
        "start_iteration": start,
        "iterations": iterations,
        "stopped_by_time_limit": stopped,
        "env_steps": iterations * env_cfg.num_envs * ppo_cfg["num_steps_per_env"] * world_size(),
        "wall_clock_s": round(wall_s, 1),
        "finished": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "versions": versions,
    }


def train(args: TrainArgs) -> Path | None:
    """One training run. Everything that can be checked is checked before the run directory is made."""
    env_cfg, ppo_cfg = build_configs(args)
    iterations = max_iterations(args, env_cfg.device)
    check_size(env_cfg.num_envs, env_cfg.device, ppo_cfg["num_steps_per_env"])
    check_log_root(args.log_root)
    start = 0
    if args.resume:  # rsl-rl stores the index of the last finished iteration: the run continues after it
        start = int(check_checkpoint(args.resume).get("iter", -1)) + 1
    init_from = default_init(args, env_cfg.device)
    if init_from:
        check_checkpoint(init_from)
    from hopnewton.model import read_asset

    read_asset(env_cfg.sim.asset)  # a missing or malformed USD fails here, before anything is written
    import torch

    quiet_warp()
    from rsl_rl.runners import OnPolicyRunner

    from hopnewton.env import HopEnv

    t_start = time.time()
    torch.manual_seed(ppo_cfg["seed"])
    rank = int(os.environ.get("RANK", "0"))
    env = HopEnv(env_cfg)
    weights = args.resume or init_from
    if weights and world_size() == 1:  # a checkpoint of another shape fails here, before the run dir exists
        with contextlib.redirect_stdout(io.StringIO()):
            probe = OnPolicyRunner(env, ppo_cfg, None, device=env_cfg.device)
        load_checkpoint(probe, weights, env_cfg.device)
    log_dir = None
    if rank == 0:
        log_dir = make_log_dir(args.log_root, args.task, args.run_name)
        config = {"task": args.task, "max_iterations": iterations, "resume": args.resume}
        config["init_from"] = portable_path(init_from) if init_from else None
        config.update(env=to_jsonable(env_cfg), ppo=to_jsonable(ppo_cfg))
        config["env"]["sim"]["asset"] = portable_path(env_cfg.sim.asset)
        (log_dir / "config.json").write_text(json.dumps(config, indent=2))
    from hopnewton.runner import HopRunner, TimeUp

    progress = {"total_iterations": iterations, "time_limit_s": args.time_limit_s, "start": start}
    runner = HopRunner(env, ppo_cfg, str(log_dir) if log_dir else None, env_cfg.device, progress)
    if args.resume:
        load_checkpoint(runner, args.resume, env_cfg.device)
        runner.current_learning_iteration = start
    if init_from:
        load_checkpoint(runner, init_from, env_cfg.device, weights_only=True)
    if log_dir:
        print(
            f"[hopnewton] task {args.task} | {env_cfg.num_envs} envs on {env_cfg.device} | {iterations} iterations "
            f"| logs {log_dir}",
            flush=True,
        )
        if init_from and not args.init_from:
            print(
                f"[hopnewton] starting from the committed policy {portable_path(init_from)} (the CPU default: a "
                "2-core CPU does not learn to hop from scratch in minutes); --from-scratch starts from random weights",
                flush=True,
            )
    printer = runner.logger
    stopped = False
    try:
        runner.learn(num_learning_iterations=iterations)
    except TimeUp:
        stopped = True
        if log_dir:
            runner.save(str(log_dir / f"model_{runner.current_learning_iteration}.pt"))
            runner.logger.stop_logging_writer()
    if log_dir:
        paths = export_policy(runner, log_dir / "exported", args.task, env_cfg)
        printer.write_csv(log_dir / "progress.csv")
        record = run_record(args, env_cfg, ppo_cfg, printer.done, time.time() - t_start, iterations, start, stopped)
        (log_dir / "record.json").write_text(json.dumps(record, indent=2))
        print(f"[hopnewton] exported {paths['jit']} and {paths['onnx']}", flush=True)
        if args.final_eval:
            try:
                final_summary(log_dir, args.task, env_cfg)
            except Exception as exc:  # the run is saved and exported; a failed look at it must not hide that
                print(f"[hopnewton] the final evaluation failed ({first_line(exc)})", flush=True)
    return log_dir


def final_checkpoint(run_dir: Path) -> Path:
    """The last ``model_<it>.pt`` of a run directory."""
    ckpts = sorted(run_dir.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    if not ckpts:
        raise TrainError(f"no checkpoint in {run_dir}")
    return ckpts[-1]


def load_checkpoint(runner, path: str, device: str, weights_only: bool = False) -> None:
    """``runner.load`` (everything, or with ``weights_only`` the actor and critic) or TrainError when the
    checkpoint does not fit this task's networks."""
    load_cfg = {"actor": True, "critic": True} if weights_only else None
    try:
        runner.load(path, load_cfg=load_cfg, map_location=device)
    except (RuntimeError, KeyError, ValueError) as exc:
        raise TrainError(f"checkpoint {path} does not fit this task's networks: {first_line(exc)}") from None


def portable_path(path) -> str:
    """``path`` relative to the project when it lies inside it (so another clone uses its own asset)."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(REPO_ROOT))
    except ValueError:
        return str(p)


# The short evaluation at the end of every run: envs and seconds (the command: 1 m/s and 0.4 m, clamped into the
# task's ranges), and the hop rate from which a policy counts as hopping.
FINAL_EVAL_ENVS, FINAL_EVAL_S = 4, 5.0
MIN_HOP_HZ = 1.0


def final_summary(log_dir: Path, task: str, env_cfg) -> dict:
    """Evaluate the run's final policy briefly (FINAL_EVAL_ENVS envs x FINAL_EVAL_S s on the training device) and
    print one line: power, v_x against the command, apex error, hops per second, falls, whether it hops; then
    the commands to evaluate and export it."""
    from hopnewton import evaluate

    vx = min(max(1.0, env_cfg.vx_cmd_range[0]), env_cfg.vx_cmd_range[1])
    z = min(max(0.4, env_cfg.z_tgt_range[0]), env_cfg.z_tgt_range[1])
    ckpt = final_checkpoint(log_dir)
    out = log_dir / "final_eval"
    argv = ["--checkpoint", str(ckpt), "--vx", f"{vx:g}", "--z", f"{z:g}", "--num-envs", str(FINAL_EVAL_ENVS)]
    argv += ["--duration", f"{FINAL_EVAL_S:g}", "--device", env_cfg.device, "--no-figures", "--no-progress"]
    with contextlib.redirect_stdout(io.StringIO()):
        metrics = evaluate.evaluate(evaluate.parse_args([*argv, "--out", str(out)]))
    metrics.pop("_trajectory", None)
    (out / "trajectory.npz").unlink(missing_ok=True)

    def mean(key):
        return metrics[key]["mean"]

    def fmt(v, f):
        return "-" if v is None else format(v, f)

    falls = int(sum(metrics["falls"]["per_env"]))
    hz = mean("hop_frequency_hz") or 0.0
    hops = hz >= MIN_HOP_HZ and falls == 0
    print(
        f"[hopnewton] final policy, {FINAL_EVAL_ENVS} envs x {FINAL_EVAL_S:g} s at v_x,cmd {vx:g} m/s, z_tgt {z:g} m: "
        f"power {fmt(mean('mean_power_w'), '.2f')} W | v_x {fmt(mean('vx_mean'), '.2f')} m/s (cmd {vx:g}) | "
        f"apex error {fmt(mean('apex_height_error'), '.3f')} m | {hz:.2f} hops/s | falls {falls} | "
        + ("it hops" if hops else f"it does NOT hop (needs >= {MIN_HOP_HZ:g} hops/s and no falls)"),
        flush=True,
    )
    print(
        f"[hopnewton] evaluate: python scripts/evaluate.py --checkpoint {ckpt} --vx {vx:g} --z {z:g} --num-envs 16"
        + ("" if env_cfg.device == "cpu" else f" --device {env_cfg.device}")
        + "\n"
        f"[hopnewton] USD:      python scripts/export_usd.py --checkpoint {ckpt} --out {log_dir / 'hop.usda'}\n"
        f"[hopnewton] export:   {log_dir / 'exported'} (TorchScript, ONNX); python scripts/export_policy.py {ckpt}",
        flush=True,
    )
    return {"hops": hops, "metrics": metrics}


def main(argv: list[str] | None = None) -> int:
    from hopnewton.cli import run_cli
    from hopnewton.model import AssetError

    return run_cli(lambda: train(parse_args(argv)), (TrainError, AssetError))
