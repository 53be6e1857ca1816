"""``scripts/train.py``: ``main`` trains (:func:`hopnewton.rl.train.train`) from the command line
(:func:`parse_args`) and ends the run with a short evaluation of its final policy (:func:`final_summary`)."""

from __future__ import annotations

import contextlib
import io
import sys
from dataclasses import replace
from pathlib import Path

from hopnewton.eval.settings import DEFAULT_Z, MIN_HOP_HZ, EvalArgs
from hopnewton.rl.checkpoints import TrainError, final_checkpoint
from hopnewton.rl.train import train
from hopnewton.rl.train_args import TrainArgs
from hopnewton.util.cli import parse


def parse_args(argv: list[str] | None = None) -> TrainArgs:
    """The command line as ``TrainArgs`` (its fields are the flags, their docstrings the help); the ``key=value``
    overrides may stand anywhere among the options."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse(TrainArgs, argv, description="Train a hopping policy with rsl-rl PPO.", rest_into="overrides")
    return replace(args, argv=tuple(argv))


# The short evaluation at the end of every run: envs and seconds (the command: 1 m/s and 0.4 m, clamped into the
# task's ranges); a policy hops at MIN_HOP_HZ or more, with no falls.
FINAL_EVAL_ENVS, FINAL_EVAL_S = 4, 5.0


def final_summary(log_dir: Path, task: str, env_cfg) -> dict:
    """Evaluate the run's final policy briefly (FINAL_EVAL_ENVS envs x FINAL_EVAL_S s on the training device) and
    print one line: power, v_x against the command, apex error, hops per second, falls, whether it hops; then
    the commands to evaluate and export it."""
    from hopnewton.eval.evaluate import evaluate

    vx = min(max(1.0, env_cfg.vx_cmd_range[0]), env_cfg.vx_cmd_range[1])
    z = min(max(DEFAULT_Z, env_cfg.z_tgt_range[0]), env_cfg.z_tgt_range[1])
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
