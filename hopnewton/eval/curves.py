"""Training curves from run directories (TensorBoard events + config.json) as one figure."""

from __future__ import annotations

import json
from pathlib import Path

from hopnewton.env.metric_names import log_key

PANELS = (
    ("Train/mean_reward", "mean episode reward"),
    (log_key("power_w"), "episode mean electrical power [W]"),
    (log_key("contact_fraction"), "contact fraction"),
    (log_key("fell"), "fraction of episodes ending in a fall"),
)


def read_run(run: Path) -> dict[str, tuple[list[float], list[float]]]:
    """{tag: (env-steps, values)} of a run dir; env-steps = iteration x num_envs x num_steps_per_env."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = json.loads((run / "config.json").read_text())
    per_iteration = cfg["env"]["num_envs"] * cfg["ppo"]["num_steps_per_env"]
    acc = EventAccumulator(str(run), size_guidance={"scalars": 0})
    acc.Reload()
    out = {}
    for tag, _ in PANELS:
        if tag in acc.Tags()["scalars"]:
            events = acc.Scalars(tag)
            out[tag] = ([(e.step + 1) * per_iteration for e in events], [e.value for e in events])
    return out


def plot_runs(runs: dict[str, Path], out: Path) -> Path:
    """One row of panels (PANELS) with a line per run (label -> run dir)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.4))
    for label, run in runs.items():
        data = read_run(run)
        for ax, (tag, _) in zip(axes, PANELS, strict=True):
            if tag in data:
                ax.plot(*data[tag], label=label, lw=1.2)
    for ax, (_, title) in zip(axes, PANELS, strict=True):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("env-steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
