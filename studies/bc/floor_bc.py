"""Behaviour cloning of the power floor's hops into a ``hop_forward`` actor: issue 28's warm-start candidate.

    python -m studies.bc.floor_bc --out DIR/bc_floor.pt [--hops 1] [--epochs 2000] [--std 0.46] [--seed 0]
        [--start-from CKPT] [--table FLOOR_JSON] [--overwrite]

Data (``floor_data``): every feasible cell of the floor table (docs/optimal_floor.json, the package's copy) replayed
open loop in the main simulator (``ApexHopper``: ``HopperSim`` through the env's motor kernel at the env's 10 ms
control step) from its optimized apex state for ``hops`` periods, all cells in one batch. At each control step: the
18-D observation the env would give (``observations_np`` of the state, the throttle of the last step, the contact
and the cell's command, v_x,cmd and z_tgt = the cell's apex height) and the action that gives the hop's throttle u
(the env maps a to clip((a + 1) / 2, 0, 1), so a = 2u - 1). A cell stops recording at its first fall. The open-loop
hop drifts off its orbit after one period and falls in the second in 9 of the 14 cells (docs/OPTIMAL.md), so the
default is the first period only; later ones pair the drifted states with the orbit's phase-indexed throttles.

Clone (``clone``): the task's rsl-rl actor (``tasks.load("hop_forward")``'s PPO config) with the observation
normalizer and the critic of ``start_from`` (default ``models/hop_in_place/model_279.pt``, the CPU default's start),
its mean fitted by Adam on the mean squared action error, its std set to ``std`` (default: about ``hop_in_place``'s,
0.46). So a PPO run from the clone differs from the CPU default only in the actor's weights. The normalizer is
hop_in_place's, not the data's: the floor's hops are planar, so roll, yaw and the lateral speed never vary in the
data, and a normalizer of the data's own statistics would divide those inputs by its epsilon (1e-2), a hundredfold
gain on any lateral motion PPO meets (the first clone of s12 had that defect).

Saved as an rsl-rl checkpoint that ``scripts/train.py --init-from`` loads, with a ``config.json`` beside it (the
task's, as a training run writes it) so that ``scripts/evaluate.py --checkpoint`` runs it too
(docs/runs/recipe_sweep/s12/).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopnewton import REPO_ROOT
from hopnewton.env.observations import observations_np
from hopnewton.util.config_tree import to_jsonable

HOP_IN_PLACE = str(REPO_ROOT / "models" / "hop_in_place" / "model_279.pt")


def floor_cells(table: dict) -> list:
    """The feasible cells of a floor table as ``HopSolution``s, in the table's order."""
    from hopnewton.tools.optimal.floor_table import solution_from_record

    return [solution_from_record(c) for c in table["details"] if c.get("feasible", True)]


def floor_data(cells: list, hops: int = 1, device: str = "cpu") -> dict:
    """(obs (M, 18), actions (M, 4), cell (M,) index, phase (M,) in [0, 1), hop (M,)) of the open-loop replays of
    ``cells`` (``HopSolution``s), one env each, ``hops`` periods each; and ``fell`` (len(cells),) bools."""
    from hopnewton.tools.optimal.apex_hops import ApexHopper, _fell
    from hopnewton.tools.optimal.problem import throttles
    from hopnewton.tools.optimal.replay import apex_state
    from hopnewton.tools.optimal.tape import CONTROL_MS

    n = len(cells)
    if n == 0:
        raise ValueError("no feasible cell in the floor table")
    hopper = ApexHopper(device, num_envs=n)
    starts = [apex_state(c) for c in cells]
    hopper.reset(np.stack([s[0] for s in starts]), np.stack([s[1] for s in starts]), np.stack([s[2] for s in starts]))
    u = [throttles(c.x, c.n_ctrl, hopper.group) for c in cells]
    steps = np.array([c.n_ctrl * hops for c in cells])
    vx_cmd = np.array([c.vx_cmd_m_s for c in cells])
    z_tgt = np.array([c.z_m for c in cells])
    prev = np.stack([ui[-1] for ui in u])  # periodic: the step before the apex is the period's last
    live = np.ones(n, bool)
    fell = np.zeros(n, bool)
    out = {k: [] for k in ("obs", "actions", "cell", "phase", "hop")}
    sim = hopper.sim
    for k in range(int(steps.max())):
        live &= k < steps
        if not live.any():
            break
        obs = observations_np(
            sim.pos_w.numpy(),
            sim.quat_w.numpy(),
            sim.lin_vel_w.numpy(),
            sim.ang_vel_w.numpy(),
            prev,
            sim.contact.numpy(),
            vx_cmd,
            z_tgt,
        )
        now = np.stack([ui[k % len(ui)] for ui in u])
        idx = np.flatnonzero(live)
        out["obs"].append(obs[idx])
        out["actions"].append(2.0 * now[idx] - 1.0)
        out["cell"].append(idx)
        out["phase"].append(np.array([(k % cells[i].n_ctrl) / cells[i].n_ctrl for i in idx]))
        out["hop"].append(np.array([k // cells[i].n_ctrl for i in idx]))
        hopper.set_throttle(now)
        for _ in range(CONTROL_MS):
            hopper.advance()
            quat, pos = sim.quat_w.numpy(), sim.pos_w.numpy()
            fell |= live & np.array([_fell(quat[i], float(pos[i, 2])) for i in range(n)])
            live &= ~fell
        prev = now
    data = {k: np.concatenate(v) for k, v in out.items()}
    data["fell"] = fell
    return data


def clone(
    data: dict,
    epochs: int = 2000,
    lr: float = 1e-3,
    std: float = 0.46,
    start_from: str = HOP_IN_PLACE,
    seed: int = 0,
    log=print,
):
    """An rsl-rl runner for ``hop_forward`` whose actor imitates ``data`` (``floor_data``); returns (runner, final
    mean squared action error)."""
    import torch

    import tasks
    from hopnewton.env.env import HopEnv
    from hopnewton.rl.checkpoints import build_runner

    torch.manual_seed(seed)
    env_cfg, ppo_cfg = tasks.load("hop_forward")
    env_cfg.num_envs, env_cfg.device = 1, "cpu"
    runner = build_runner(HopEnv(env_cfg), ppo_cfg, "cpu")
    actor, critic = runner.alg.actor, runner.alg.critic
    start = torch.load(start_from, map_location="cpu", weights_only=False)
    critic.load_state_dict(start["critic_state_dict"])
    prefix = "obs_normalizer."
    actor.obs_normalizer.load_state_dict(
        {k[len(prefix) :]: v for k, v in start["actor_state_dict"].items() if k.startswith(prefix)}
    )
    with torch.no_grad():
        actor.distribution.log_std_param.fill_(float(np.log(std)))
    obs = torch.as_tensor(data["obs"], dtype=torch.float32)
    target = torch.as_tensor(data["actions"], dtype=torch.float32)
    opt = torch.optim.Adam(actor.mlp.parameters(), lr=lr)
    x = actor.obs_normalizer(obs)
    for epoch in range(epochs):
        opt.zero_grad()
        loss = torch.mean((actor.mlp(x) - target) ** 2)
        loss.backward()
        opt.step()
        if log and (epoch + 1) % max(1, epochs // 5) == 0:
            log(f"[bc] epoch {epoch + 1}/{epochs}: mean squared action error {loss.item():.4f}")
    return runner, float(loss.item())


def run_config() -> dict:
    """The ``config.json`` of a ``hop_forward`` training run (task, env, PPO), for the clone's folder."""
    import tasks
    from hopnewton.rl.train import run_config_dict

    return run_config_dict("hop_forward", 0, *tasks.load("hop_forward"))


class BCError(ValueError):
    """A bad input of ``python -m studies.bc.floor_bc``: one line, exit 2."""


@dataclass
class BCArgs:
    """What one ``python -m studies.bc.floor_bc`` call does."""

    out: Path
    """The checkpoint to write (a config.json is written beside it)."""
    table: Path | None = None
    """Floor table (default: the package's, docs/optimal_floor.json in a clone)."""
    hops: int = 1
    """Periods replayed per cell, from the optimized apex."""
    epochs: int = 2000
    """Adam steps on the whole data set."""
    std: float = 0.46
    """The actor's action std (models/hop_in_place's is about 0.46)."""
    seed: int = 0
    """Torch seed of the actor's initial weights."""
    start_from: str = HOP_IN_PLACE
    """Checkpoint whose critic and observation normalizer the clone takes (default models/hop_in_place's)."""
    overwrite: bool = False
    """Replace --out."""


def parse_args(argv: list[str] | None = None) -> BCArgs:
    """The command line as ``BCArgs``, checked (``BCError``)."""
    from hopnewton.util.cli import parse

    args = parse(BCArgs, argv, prog="python -m studies.bc.floor_bc", description=__doc__.split("\n\n")[0])
    if not 1 <= args.hops <= 10:
        raise BCError(f"--hops must be in [1, 10], got {args.hops}")
    if args.epochs < 1:
        raise BCError(f"--epochs must be >= 1, got {args.epochs}")
    if not (math.isfinite(args.std) and args.std > 0):
        raise BCError(f"--std must be a positive number, got {args.std}")
    if args.out.exists() and not args.overwrite:
        raise BCError(f"--out {args.out} exists; pass --overwrite to replace it")
    if args.out.is_dir():
        raise BCError(f"--out {args.out} is a folder, not a checkpoint path")
    for flag, path in (("--start-from", args.start_from), ("--table", args.table)):
        if path and not Path(path).is_file():
            raise BCError(f"{flag} {path}: no such file")
    return args


def build(args: BCArgs, log=print) -> None:
    """Replay the floor, clone it, write ``args.out`` and its config.json."""
    from hopnewton import FLOOR_TABLE

    try:
        table = json.loads((args.table or FLOOR_TABLE).read_text())
        cells = floor_cells(table)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise BCError(f"--table {args.table or FLOOR_TABLE}: not a floor table ({type(exc).__name__}: {exc})") from None
    data = floor_data(cells, args.hops)
    fell = [(c.vx_cmd_m_s, c.z_m) for c, f in zip(cells, data["fell"], strict=True) if f]
    log(f"[bc] {len(cells)} cells x {args.hops} hops: {len(data['obs'])} samples; cells that fell: {fell or 'none'}")
    runner, mse = clone(data, args.epochs, std=args.std, start_from=args.start_from, seed=args.seed, log=log)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    runner.save(str(args.out), {"bc": {"samples": len(data["obs"]), "mse": mse, "args": to_jsonable(args)}})
    (args.out.parent / "config.json").write_text(json.dumps(run_config(), indent=2))
    log(f"[bc] wrote {args.out} (mean squared action error {mse:.4f})")


def main(argv: list[str] | None = None) -> int:
    from hopnewton.util.cli import run_cli

    return run_cli(lambda: build(parse_args(argv)), (BCError,))


if __name__ == "__main__":
    raise SystemExit(main())
