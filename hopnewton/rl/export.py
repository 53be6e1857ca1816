"""The exported policy: observation -> throttle, with the env's action mapping inside.

The env maps a policy action a to ``throttle = clip((a + 1) / 2, 0, 1)`` (hopnewton/env/env.py,
``map_actions_kernel`` + ``sanitize_throttle_kernel``); :func:`actions_to_throttle` is the same
mapping in torch, and :class:`ThrottlePolicy` wraps an rsl-rl actor with it for export.

:func:`export_policy` writes a runner's actor (the end of every training); :func:`export_checkpoint` a saved
checkpoint (``scripts/export_policy.py``), with every input checked before anything is written.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import torch
from torch import nn

from hopnewton.env.observations import OBS_DIM, OBS_LAYOUT

ACTION_MAPPING = "throttle = clip((a + 1) / 2, 0, 1); non-finite a -> 0"


def actions_to_throttle(actions: torch.Tensor) -> torch.Tensor:
    """The env's mapping: finiteness is judged before the clamp (the env's kernel sees +inf as non-finite -> 0)."""
    raw = 0.5 * (actions + 1.0)
    return torch.where(torch.isfinite(raw), torch.clamp(raw, 0.0, 1.0), torch.zeros_like(raw))


class ThrottlePolicy(nn.Module):
    """``actor(obs)`` (deterministic mean action, normalizer included) followed by the action mapping."""

    def __init__(self, actor: nn.Module):
        super().__init__()
        self.actor = actor

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return actions_to_throttle(self.actor(obs))


def policy_metadata(task: str, env_cfg) -> dict:
    return {
        "task": task,
        "obs_dim": OBS_DIM,
        "obs_layout": [[f.name, f.columns.start, f.columns.stop, f.unit, f.frame] for f in OBS_LAYOUT],
        "action_dim": 4,
        "output": "throttle in [0, 1] per rotor, rotor order = hopnewton:rotorIndex of usd/hopper.usda",
        "action_mapping": ACTION_MAPPING,
        "control_dt_s": env_cfg.sim.control_dt_s,
        "vx_cmd_range": list(env_cfg.vx_cmd_range),
        "z_tgt_range": list(env_cfg.z_tgt_range),
    }


def export_policy(runner, out_dir: Path, task: str, env_cfg) -> dict[str, Path]:
    """TorchScript and ONNX policies: observation (.., 18) -> throttle (.., 4) in [0, 1]."""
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


def default_out_dir(checkpoint: Path) -> Path:
    """``exported_<stem>/`` beside the checkpoint."""
    return checkpoint.parent / f"exported_{checkpoint.stem}"


def export_checkpoint(
    checkpoint: str | Path, out_dir: str | Path | None = None, overwrite: bool = False
) -> dict[str, Path]:
    """``policy.pt``, ``policy.onnx`` and ``metadata.json`` of a training run's checkpoint in ``out_dir`` (default:
    :func:`default_out_dir`); returns the paths of the TorchScript ("jit") and ONNX ("onnx") files. Checked first,
    each failure one line: ``out_dir`` can be created and is empty (or ``overwrite``; OutputError), the checkpoint
    and its run's config.json fit (:func:`hopnewton.rl.checkpoints.load_run` and ``rebuild_runner``; TrainError)."""
    from hopnewton.rl.checkpoints import load_run, rebuild_runner
    from hopnewton.util.outputs import check_output_dir

    checkpoint = Path(checkpoint)
    out_dir = Path(out_dir) if out_dir is not None else default_out_dir(checkpoint)
    check_output_dir(out_dir, overwrite, "OUT_DIR")
    ckpt, config, env_cfg = load_run(checkpoint)
    runner = rebuild_runner(checkpoint, ckpt, config, env_cfg)
    return export_policy(runner, out_dir, config["task"], env_cfg)
