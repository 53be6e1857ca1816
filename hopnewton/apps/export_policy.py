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

from pathlib import Path

from hopnewton.util.cli import ArgumentParser


def main(argv: list[str] | None = None) -> int:
    from hopnewton.physics.asset import AssetError
    from hopnewton.rl.checkpoints import TrainError
    from hopnewton.util.cli import run_cli
    from hopnewton.util.outputs import OutputError

    p = ArgumentParser(description="Export a training checkpoint as TorchScript + ONNX (observation -> throttle).")
    p.add_argument("checkpoint", type=Path, help="RUN/model_N.pt (its folder holds the run's config.json)")
    p.add_argument(
        "out_dir", type=Path, nargs="?", help="output folder (default: exported_<stem>/ beside the checkpoint)"
    )
    p.add_argument("--overwrite", action="store_true", help="write into OUT_DIR even if it is not empty")
    a = p.parse_args(argv)

    def body():
        from hopnewton.rl.export import export_checkpoint

        paths = export_checkpoint(a.checkpoint, a.out_dir, a.overwrite)
        print(f"wrote {paths['jit']} and {paths['onnx']}")

    return run_cli(body, (TrainError, OutputError, AssetError))
