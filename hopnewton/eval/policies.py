"""What can be evaluated: the built-in baselines, rsl-rl checkpoints, run directories and exported TorchScript /
ONNX policies (:func:`resolve_policy`), and the callable that acts in the env (:func:`make_policy`)."""

from __future__ import annotations

import contextlib
import io
import json
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import get_args

import numpy as np

from hopnewton.eval.settings import BuiltinPolicy, EvalError
from hopnewton.rl.checkpoints import build_runner, latest
from hopnewton.util.cli import first_line

BUILTIN_POLICIES = get_args(BuiltinPolicy)


@dataclass
class PolicySource:
    """A resolved policy, before the env exists: what to load and which task and ranges it belongs to."""

    kind: str  # "zero" | "hover" | "checkpoint" | "torchscript"
    label: str
    task: str
    path: Path | None = None
    vx_range: tuple[float, float] | None = None
    z_range: tuple[float, float] | None = None
    run_config: dict | None = None  # config.json of the training run


def _task_ranges(task: str) -> tuple[tuple[float, float], tuple[float, float]]:
    import tasks

    try:
        cfg, _ = tasks.load(task)
    except tasks.UnknownTaskError as exc:
        raise EvalError(str(exc)) from None
    return tuple(cfg.vx_cmd_range), tuple(cfg.z_tgt_range)


def _run_config(directory: Path) -> dict | None:
    path = directory / "config.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise EvalError(f"cannot read {path}: {first_line(exc)}") from None


def _check_task(task: str | None, wanted: str | None, what: Path) -> str:
    import tasks

    if task is None and wanted is None:
        raise EvalError(f"cannot tell the task of {what} (no config.json or metadata); pass --task")
    if task is not None and wanted is not None and task != wanted:
        raise EvalError(f"{what} was trained on task '{task}', not '{wanted}'")
    task = task or wanted
    if task not in tasks.TASKS:
        raise EvalError(f"{what}: unknown task '{task}'; available tasks: {', '.join(tasks.TASKS)}")
    return task


def _run_name(run_dir: Path) -> str:
    """A run directory's name without train.py's timestamp prefix (``2026-01-02_03-04-05_name`` -> ``name``)."""
    return re.sub(r"^\d{4}-\d\d-\d\d_\d\d-\d\d-\d\d_", "", run_dir.name) or run_dir.name


def resolve_policy(spec: str, task: str | None = None) -> PolicySource:
    """``zero`` / ``hover`` / a checkpoint, exported policy or run directory -> :class:`PolicySource`.

    Raises EvalError with one line for a missing file, an unreadable one, a wrong observation size or a
    task mismatch.
    """
    import torch

    from hopnewton.env.observations import OBS_DIM

    if spec in BUILTIN_POLICIES:
        task = _check_task(None, task or "hop_forward", Path(spec))
        return PolicySource(spec, spec, task, None, None, None)
    path = Path(spec)
    if path.is_dir():
        exported = path / "exported" / "policy.pt"
        model = latest(path)
        if model is not None:
            path = model
        elif exported.is_file():
            path = exported
        else:
            raise EvalError(f"no model_*.pt or exported/policy.pt in {spec}")
    if not path.is_file():
        raise EvalError(f"checkpoint not found: {path}")
    if path.suffix.lower() == ".onnx":
        return _onnx_source(path, task)

    try:  # an exported TorchScript policy
        extra = {"metadata.json": ""}
        with warnings.catch_warnings():  # torch 2.13 deprecates torch.jit.load; train.py still exports TorchScript
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
        meta = json.loads(extra["metadata.json"]) if extra["metadata.json"] else None
        if meta is None and (path.parent / "metadata.json").is_file():
            meta = json.loads((path.parent / "metadata.json").read_text())
        meta = meta or {}
        obs_dim = meta.get("obs_dim")
        if obs_dim is not None and int(obs_dim) != OBS_DIM:
            raise EvalError(f"{path} expects {obs_dim} observations, this env gives {OBS_DIM}")
        run_cfg = _run_config(path.parent.parent)
        meta_task = meta.get("task") or (run_cfg or {}).get("task")
        task = _check_task(meta_task, task, path)
        vx_range, z_range = _task_ranges(task)
        if "vx_cmd_range" in meta:
            vx_range, z_range = tuple(meta["vx_cmd_range"]), tuple(meta["z_tgt_range"])
        label = f"{task}:{_run_name(path.parent.parent)}/exported" if run_cfg else f"{task}:{path.stem}"
        return PolicySource("torchscript", label, task, path, vx_range, z_range, run_cfg)
    except EvalError:
        raise
    except Exception:  # not TorchScript: try an rsl-rl checkpoint
        pass

    from hopnewton.rl.checkpoints import TrainError, check_checkpoint

    try:
        ckpt = check_checkpoint(str(path))
    except TrainError as exc:
        raise EvalError(f"{exc} (and not an exported TorchScript policy either)") from None
    sd = ckpt["actor_state_dict"]
    first = sd.get("mlp.0.weight")
    obs_dim = int(first.shape[1]) if first is not None else None
    if "obs_normalizer._mean" in sd:
        obs_dim = int(sd["obs_normalizer._mean"].shape[-1])
    if obs_dim is not None and obs_dim != OBS_DIM:
        raise EvalError(f"{path} expects {obs_dim} observations, this env gives {OBS_DIM}")
    run_cfg = _run_config(path.parent)
    task = _check_task((run_cfg or {}).get("task"), task, path)
    vx_range, z_range = _task_ranges(task)
    if run_cfg and "env" in run_cfg:
        vx_range = tuple(run_cfg["env"].get("vx_cmd_range", vx_range))
        z_range = tuple(run_cfg["env"].get("z_tgt_range", z_range))
    label = f"{task}:{_run_name(path.parent)}/{path.stem}"
    return PolicySource("checkpoint", label, task, path, vx_range, z_range, run_cfg)


def _onnx_source(path: Path, task: str | None) -> PolicySource:
    """An exported ONNX policy (``exported/policy.onnx``); its task and ranges come from the metadata.json beside it."""
    from hopnewton.env.observations import OBS_DIM

    try:
        import onnx

        model = onnx.load(str(path))
    except Exception as exc:
        raise EvalError(f"{path} is not a readable ONNX model: {first_line(exc)}") from None
    dims = model.graph.input[0].type.tensor_type.shape.dim if model.graph.input else []
    if len(dims) != 2 or dims[1].dim_value != OBS_DIM:
        raise EvalError(f"{path} does not take (N, {OBS_DIM}) observations")
    meta_path = path.parent / "metadata.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    run_cfg = _run_config(path.parent.parent)
    task = _check_task(meta.get("task") or (run_cfg or {}).get("task"), task, path)
    vx_range, z_range = _task_ranges(task)
    if "vx_cmd_range" in meta:
        vx_range, z_range = tuple(meta["vx_cmd_range"]), tuple(meta["z_tgt_range"])
    label = f"{task}:{_run_name(path.parent.parent)}/onnx" if run_cfg else f"{task}:{path.stem}"
    return PolicySource("onnx", label, task, path, vx_range, z_range, run_cfg)


@dataclass
class Policy:
    """``act(obs (N, 18)) -> throttle (N, 4)``; ``reset(done (N,) bool)`` after envs restarted."""

    source: PolicySource
    act: Callable
    reset: Callable = lambda done: None


def make_policy(source: PolicySource, env) -> Policy:
    """Instantiate ``source`` for ``env`` (the hover controller and rebuilt actors need the env)."""
    import torch

    from hopnewton.eval.baselines import HoverController, ZeroController
    from hopnewton.rl.export import ThrottlePolicy

    if source.kind == "zero":
        ctl = ZeroController(env.num_envs, env.device)
        return Policy(source, ctl, ctl.reset)
    if source.kind == "hover":
        ctl = HoverController.for_env(env)
        return Policy(source, ctl, ctl.reset)
    if source.kind == "onnx":
        try:
            import onnxruntime
        except ImportError:
            raise EvalError(
                f"{source.path}: running an ONNX policy needs onnxruntime (pip install onnxruntime)"
            ) from None
        session = onnxruntime.InferenceSession(str(source.path), providers=["CPUExecutionProvider"])
        name = session.get_inputs()[0].name

        def act_onnx(obs):
            out = session.run(None, {name: obs.detach().cpu().numpy().astype(np.float32)})[0]
            return torch.as_tensor(out, device=obs.device)

        return Policy(source, act_onnx)
    if source.kind == "torchscript":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            module = torch.jit.load(str(source.path), map_location=env.device).eval()
    else:
        import tasks

        _, ppo_cfg = tasks.load(source.task, saved=source.run_config)  # the run's PPO config, else the task's
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # the runner prints its model summary
                runner = build_runner(env, ppo_cfg, env.device)
                runner.load(str(source.path), map_location=env.device)
        except Exception as exc:
            raise EvalError(f"cannot rebuild the actor of {source.path}: {first_line(exc)}") from None
        module = ThrottlePolicy(runner.alg.get_policy().as_jit()).to(env.device).eval()

    @torch.no_grad()
    def act(obs):
        return module(obs)

    return Policy(source, act)
