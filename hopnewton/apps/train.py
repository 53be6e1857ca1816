"""``scripts/train.py``: ``main`` trains (:func:`hopnewton.rl.train.train`) from the command line
(:func:`parse_args`) and ends the run with a short evaluation of its final policy (:func:`final_summary`)."""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
from pathlib import Path

from hopnewton.eval.settings import MIN_HOP_HZ, EvalArgs
from hopnewton.rl.checkpoints import TrainError, final_checkpoint
from hopnewton.rl.train import train
from hopnewton.rl.train_args import TrainArgs
from hopnewton.util.cli import ArgumentParser


def parse_args(argv: list[str] | None = None) -> TrainArgs:
    d = TrainArgs
    p = ArgumentParser(
        description="Train a hopping policy with rsl-rl PPO.",
        epilog="Trailing key=value pairs override config fields, e.g. env.reward.w_phase=0 "
        "ppo.algorithm.learning_rate=3e-4 (see config.json of a run for every key).",
        argument_default=argparse.SUPPRESS,
    )
    p.add_argument("--task", help=f"task name (see tasks/__init__.py; default {d.task})")
    p.add_argument("--num-envs", type=int, help="default: the task's budget (4096 on CUDA, 64 on CPU)")
    p.add_argument("--device", help="cpu or cuda:K (default: CUDA when available)")
    p.add_argument(
        "--max-iterations",
        type=int,
        help="PPO iterations of the whole training, which --resume continues to (default: the task's budget)",
    )
    p.add_argument("--seed", type=int, help=f"default {d.seed}")
    p.add_argument("--run-name", help=f"suffix of the run folder (default {d.run_name})")
    p.add_argument("--resume", help="continue the training of this checkpoint (model_*.pt) to its budget")
    p.add_argument(
        "--init-from",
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
    p.add_argument("--logger", choices=("tensorboard", "wandb"), help=f"default {d.logger}")
    p.add_argument("--log-root", type=Path, help="where the run folders go (default: logs/)")
    p.add_argument("--time-limit-s", type=float, help="stop (save, export) after the iteration that crosses this")
    p.add_argument(
        "--ppo-preset",
        choices=("task", "paper"),
        help="task (default): the task's PPO config (GPU scale); paper: Table II mapped onto rsl-rl (tasks/ppo.py)",
    )
    p.add_argument(
        "--reward-preset",
        choices=("task", "paper"),
        help="task (default): the task's reward (the recipe); paper: the paper's reward as written "
        "(RewardConfig.paper), with the task's ablation applied on top",
    )
    p.add_argument(
        "--no-final-eval",
        dest="final_eval",
        action="store_false",
        help="skip the short evaluation of the final policy and its summary line",
    )
    p.add_argument("overrides", nargs="*", metavar="key=value")
    given = vars(p.parse_intermixed_args(argv))
    return TrainArgs(**given, argv=tuple(argv if argv is not None else sys.argv[1:]))


# The short evaluation at the end of every run: envs and seconds (the command: 1 m/s and 0.4 m, clamped into the
# task's ranges); a policy hops at MIN_HOP_HZ or more, with no falls.
FINAL_EVAL_ENVS, FINAL_EVAL_S = 4, 5.0


def final_summary(log_dir: Path, task: str, env_cfg) -> dict:
    """Evaluate the run's final policy briefly (FINAL_EVAL_ENVS envs x FINAL_EVAL_S s on the training device) and
    print one line: power, v_x against the command, apex error, hops per second, falls, whether it hops; then
    the commands to evaluate and export it."""
    from hopnewton.eval.evaluate import evaluate

    vx = min(max(1.0, env_cfg.vx_cmd_range[0]), env_cfg.vx_cmd_range[1])
    z = min(max(0.4, env_cfg.z_tgt_range[0]), env_cfg.z_tgt_range[1])
    ckpt = final_checkpoint(log_dir)
    out = log_dir / "final_eval"
    # the command at the precision the printed commands below carry (%g), as the evaluation always ran it
    eval_args = EvalArgs(
        checkpoint=str(ckpt),
        vx=float(f"{vx:g}"),
        z=float(f"{z:g}"),
        num_envs=FINAL_EVAL_ENVS,
        duration_s=float(f"{FINAL_EVAL_S:g}"),
        device=env_cfg.device,
        figures=False,
        progress=False,
        out=out,
    )
    with contextlib.redirect_stdout(io.StringIO()):
        metrics = evaluate(eval_args)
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
    from hopnewton.physics.asset import AssetError
    from hopnewton.util.cli import run_cli

    return run_cli(lambda: train(parse_args(argv), final_eval=final_summary), (TrainError, AssetError))
