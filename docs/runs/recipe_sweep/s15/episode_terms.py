"""What a training's tensorboard log says about its episodes: the weighted reward per step alive, term by term, the
termination causes, the episode length and the action noise, at chosen iterations (s15's README, "Results").

    python docs/runs/recipe_sweep/s15/episode_terms.py EVENTS CONFIG [--iterations 50 150 300 480]

EVENTS is a run folder's ``events.out.tfevents.*``; CONFIG its (or a later folder's) ``config.json``, whose reward
weights weigh the ``Episode_Term/*`` sums (unweighted episode sums, hopnewton/env/env.py) before they are divided by
the episode's steps (``Episode_Term/alive``, the sum of 1 per step).
"""

import argparse
import json
import sys
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from hopnewton.env.rewards import TERM_NAMES


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("events", type=Path)
    p.add_argument("config", type=Path)
    p.add_argument("--iterations", type=int, nargs="+", default=[50, 150, 300, 480])
    args = p.parse_args(argv)
    for path in (args.events, args.config):
        if not path.is_file():
            p.error(f"{path}: no such file")
    reward = json.loads(args.config.read_text())["env"]["reward"]
    weights = {name: float(reward.get(f"w_{name}", 0.0)) for name in TERM_NAMES}
    ea = EventAccumulator(str(args.events), size_guidance={"scalars": 0})
    ea.Reload()

    def scalars(tag: str) -> dict[int, float]:
        return {e.step: e.value for e in ea.Scalars(tag)}

    alive = scalars("Episode_Term/alive")
    terms = {name: scalars(f"Episode_Term/{name}") for name in TERM_NAMES}
    tilt, std = scalars("Termination/tilt"), scalars("Policy/mean_std")
    for it in args.iterations:
        step = min(alive, key=lambda s: abs(s - it))
        n = alive[step]
        per_step = {name: weights[name] * terms[name][step] / n for name in TERM_NAMES if weights[name] != 0.0}
        alive_sum = sum(v for name, v in per_step.items() if name != "termination")
        shares = ", ".join(f"{name} {v:+.2f}" for name, v in per_step.items())
        print(
            f"iteration {step}: {n:.1f} steps per episode, tilt terminations {tilt[step]:.2f}, action std "
            f"{std[step]:.3f}; weighted reward per step alive {alive_sum:+.2f} ({shares})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
