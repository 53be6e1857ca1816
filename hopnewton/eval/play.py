"""Play a policy live in one of Newton's viewers and steer its commands, or record it: ``scripts/play.py``.

Live (``--viewer gl``, the default): Newton's OpenGL viewer in a window, the env stepped at the control rate in
real time, the camera following env 0. Keys (see ``KEYS``): up / down change v_x,cmd by 0.1 m/s, right / left
z_tgt by 0.05 m (both kept inside the policy's training range), r resets every env, f toggles the camera follow;
space pauses (the viewer's own key), W A S D and the mouse move the camera. The commands, the speed, the height
and the electrical power of env 0 are plotted live (``log_scalar``) and printed once a second. ``--viewer rerun``
streams to a Rerun web viewer instead; ``--viewer null`` runs without drawing (for a quick check).

Recorded (``--record out.mp4`` or ``.gif``): the rollout is :func:`hopnewton.eval.evaluate.evaluate` with
``--record`` (a fixed command, ``--duration`` seconds), rendered offscreen by :mod:`hopnewton.eval.render`.

The policy is a checkpoint, a run directory, an exported TorchScript ``policy.pt`` or an ONNX ``policy.onnx``
(:func:`hopnewton.eval.evaluate.resolve_policy`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from tyro.conf import arg

from hopnewton import REPO_ROOT
from hopnewton.eval.settings import EvalArgs, EvalError, RolloutArgs

Viewer = Literal["gl", "rerun", "null"]
KEYS = "up/down: v_x,cmd +-0.1 m/s | right/left: z_tgt +-0.05 m | r: reset | f: camera follow | space: pause"
VX_STEP, Z_STEP = 0.1, 0.05
LIVE_EPISODE_S = 3600.0  # a live run has no timeouts within an hour (r resets)
LIVE_SIZE, RECORD_SIZE = (1280, 720), (640, 360)  # window and video pixels unless --width / --height


@dataclass(kw_only=True)
class PlayArgs(RolloutArgs):
    """What one ``scripts/play.py`` call does."""

    checkpoint: Annotated[str, arg(metavar="PATH")]
    """model_*.pt, exported policy.pt / .onnx, or a run directory."""
    num_envs: int = 1
    """Hoppers side by side."""
    viewer: Viewer = "gl"
    """Live viewer: gl (a window), rerun (a Rerun web viewer) or null (no drawing, for a quick check)."""
    duration_s: Annotated[float | None, arg(name="duration", metavar="S")] = None
    """Live: stop after this long [s] (None: until the window is closed; --viewer null needs it). Recorded: the clip
    length (default 10 s)."""
    record: Path | None = None
    """Render offscreen into this .mp4 or .gif instead of a live viewer."""
    fps: float = 30.0
    """Video frame rate (30: real time)."""
    width: int | None = None
    """Pixels (default 1280 live, 640 recorded)."""
    height: int | None = None
    """Pixels (default 720 live, 360 recorded)."""
    overwrite: bool = False
    """Replace an existing --record file."""


def _eval_args(args: PlayArgs, out: Path, **settings) -> EvalArgs:
    """The evaluation behind a live or recorded play: no figures, no progress bar, output in ``out``."""
    return args.eval_args(checkpoint=args.checkpoint, out=out, figures=False, progress=False, **settings)


def record(args: PlayArgs) -> tuple[dict, Path]:
    """The recorded mode: evaluate's rollout with ``--record``; returns its metrics and the folder of its
    metrics.json (a new ``out/play/<time>/``)."""
    from hopnewton.eval import evaluate as ev
    from hopnewton.util.outputs import fresh_dir

    out = fresh_dir(REPO_ROOT / "out" / "play")
    duration = 10.0 if args.duration_s is None else args.duration_s
    size = (args.width or RECORD_SIZE[0], args.height or RECORD_SIZE[1])
    eargs = _eval_args(
        args,
        out,
        duration_s=duration,
        record=args.record,
        record_fps=args.fps,
        record_size=size,
        overwrite=args.overwrite,
    )
    return ev.evaluate(eargs), out


def make_viewer(args: PlayArgs, num_frames: int | None):
    """The live viewer; RenderError (one line) when its package or display is missing."""
    import newton

    from hopnewton.eval.render import RenderError, open_viewer

    if args.viewer == "gl":
        return open_viewer(args.width or LIVE_SIZE[0], args.height or LIVE_SIZE[1], headless=False)
    if args.viewer == "rerun":
        try:
            return newton.viewer.ViewerRerun()
        except ImportError:
            raise RenderError("--viewer rerun needs the Rerun SDK: pip install rerun-sdk") from None
    return newton.viewer.ViewerNull(num_frames=num_frames)


class KeyEdges:
    """Key presses as events (``is_key_down`` is a level: one press would repeat every frame)."""

    def __init__(self, viewer):
        self.viewer, self.down = viewer, set()

    def pressed(self, key: str) -> bool:
        now = bool(self.viewer.is_key_down(key))
        was = key in self.down
        (self.down.add if now else self.down.discard)(key)
        return now and not was


def live(args: PlayArgs) -> dict:
    """Step the env in the viewer until it closes (or ``duration_s``); returns what env 0 did."""
    import torch

    from hopnewton.eval import evaluate as ev
    from hopnewton.eval.render import follow_camera
    from hopnewton.eval.rollout import PinnedCommands
    from hopnewton.eval.settings import control_steps

    if args.viewer == "null" and args.duration_s is None:
        raise EvalError("--viewer null needs --duration")
    eargs = _eval_args(args, REPO_ROOT / "out" / "play", duration_s=args.duration_s or LIVE_EPISODE_S)
    source, vx, z = ev.single_command(eargs, args.checkpoint)
    vx_range = source.vx_range or (-math.inf, math.inf)
    z_range = source.z_range or (0.0, math.inf)
    env_vx, env_z = source.vx_range or (vx, vx), source.z_range or (z, z)
    env_cfg, _, env, policy = ev.prepare(eargs, source, args.num_envs, env_vx, env_z, record_body_q=None)
    dt = env_cfg.sim.control_dt_s
    max_steps = None if args.duration_s is None else control_steps(args.duration_s, dt)
    viewer = make_viewer(args, max_steps)
    keys = KeyEdges(viewer) if args.viewer == "gl" else None
    commands = PinnedCommands(env, vx, z)
    print(f"[hopnewton] playing {source.label} on {args.viewer}: {KEYS}", flush=True)
    s = env.sim
    viewer.set_model(s.model)
    if args.num_envs > 1:
        viewer.set_world_offsets((0.0, 1.0, 0.0))
    obs = commands.policy_obs(env.get_observations())
    follow, k, t_wall, power_sum = True, 0, time.time(), 0.0
    try:
        while viewer.is_running() and (max_steps is None or k < max_steps):
            if keys is not None:
                follow = follow ^ keys.pressed("f")
                changed = _steer(keys, commands, vx_range, z_range)
                if keys.pressed("r"):
                    env.episode_length_buf = torch.full_like(env.episode_length_buf, env.max_episode_length - 1)
                    changed = True
            else:
                changed = False
            if not viewer.is_paused():
                throttle = policy.act(obs)
                obs_td, _, dones, _ = env.step(2.0 * throttle - 1.0)
                done = dones.bool()
                if bool(done.any()):
                    policy.reset(done)
                    changed = True
                if changed:
                    commands.pin()
                obs = commands.policy_obs(obs_td)
                k += 1
            pos, vel = s.pos_w.numpy()[0], s.lin_vel_w.numpy()[0]
            power = float(env.p_elec_mean.numpy()[0].sum())
            power_sum += power
            if follow and args.viewer == "gl":
                follow_camera(viewer, pos)
            viewer.begin_frame(k * dt)
            viewer.log_state(s.state)
            for name, value in (("v_x,cmd", commands.vx[0]), ("v_x", vel[0]), ("z_tgt", commands.z[0]), ("z", pos[2])):
                viewer.log_scalar(name, float(value))
            viewer.log_scalar("power [W]", power)
            viewer.end_frame()
            if k % int(round(1.0 / dt)) == 0 and not viewer.is_paused():
                print(
                    f"t {k * dt:6.1f} s | v_x,cmd {commands.vx[0]:.2f} m/s, v_x {vel[0]:.2f} m/s | z_tgt "
                    f"{commands.z[0]:.2f} m, z {pos[2]:.2f} m | power {power:.1f} W",
                    flush=True,
                )
            if args.viewer == "gl":  # real time: one control step per dt of wall-clock
                t_wall += dt
                time.sleep(max(0.0, t_wall - time.time()))
    finally:
        viewer.close()
    return {"steps": k, "mean_power_w": power_sum / max(k, 1)}


def _steer(keys: KeyEdges, commands, vx_range, z_range) -> bool:
    """Apply the arrow keys to every env's commands, inside the training ranges; True when they changed."""
    dvx = VX_STEP * (keys.pressed("up") - keys.pressed("down"))
    dz = Z_STEP * (keys.pressed("right") - keys.pressed("left"))
    if not (dvx or dz):
        return False
    commands.vx[:] = np.clip(commands.vx + dvx, *vx_range)
    commands.z[:] = np.clip(commands.z + dz, *z_range)
    print(f"[hopnewton] command: v_x,cmd {commands.vx[0]:.2f} m/s, z_tgt {commands.z[0]:.2f} m", flush=True)
    return True
