"""Checkpoint -> TorchScript + ONNX policy, behind ``scripts/export_policy.py``: the command line and ``main``, which
runs :func:`hopnewton.rl.export.export_checkpoint`.

``python scripts/export_policy.py RUN/model_N.pt [OUT_DIR] [--overwrite]`` writes ``policy.pt``, ``policy.onnx``
and ``metadata.json`` into OUT_DIR, by default ``exported_<stem>/`` beside the checkpoint. Before anything is written
it checks, each failure one line and exit status 2: OUT_DIR can be created and is empty (or ``--overwrite``); the
checkpoint is an rsl-rl checkpoint; the run's ``config.json`` is a JSON object with a known task, an env section that
fits the task's ``EnvConfig`` and a PPO section rsl-rl can build an actor from; and that actor takes the checkpoint's
weights (same layer shapes). The checks: :func:`hopnewton.rl.checkpoints.load_run` and ``rebuild_runner``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

from tyro.conf import Positional, arg


@dataclass
class ExportPolicyArgs:
    """Export a training checkpoint as TorchScript + ONNX (observation -> throttle)."""

    checkpoint: Annotated[Positional[Path], arg(metavar="CHECKPOINT")]
    """RUN/model_N.pt (its folder holds the run's config.json)."""
    out_dir: Annotated[Positional[Path | None], arg(metavar="OUT_DIR")] = None
    """Output folder (default: exported_<stem>/ beside the checkpoint)."""
    overwrite: bool = False
    """Write into OUT_DIR even if it is not empty."""


def main(argv: list[str] | None = None) -> int:
    from hopnewton.physics.asset import AssetError
    from hopnewton.rl.checkpoints import TrainError
    from hopnewton.util.cli import parse, run_cli
    from hopnewton.util.outputs import OutputError

    a = parse(ExportPolicyArgs, argv)

    def body():
        from hopnewton.rl.export import export_checkpoint

        paths = export_checkpoint(a.checkpoint, a.out_dir, a.overwrite)
        print(f"wrote {paths['jit']} and {paths['onnx']}")

    return run_cli(body, (TrainError, OutputError, AssetError))
