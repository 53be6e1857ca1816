"""Time-sampled USD of a rollout, plus a matplotlib still of it (the command line: :mod:`hopnewton.apps.export_usd`).

Two writers share the sampling (``sample_frames``), trail, metadata and still: ``--writer hopnewton`` (default,
below) and ``--writer newton`` (:mod:`hopnewton.eval.usd.newton_writer`: Newton's ViewerUSD writes the hopper; its
docstring says what stays by hand and why this writer stays the default).

Default stage layout (Z up, metres, ``timeCodesPerSecond = framesPerSecond = fps``, time codes 0 .. F - 1)::

    /World                              defaultPrim; hopnewton:* attributes say what was rolled out
      Ground                            Mesh, a grey quad under all trajectories
      Env_<i>                           Xform, translate (0, i * spacing, 0); hopnewton:vxCmd, hopnewton:zTgt
        Hopper/body                     copy of usd/hopper.usda's body (frame + rotor_0..3 discs), time-sampled
        Hopper/foot                     copy of the foot (sphere + leg rod), time-sampled
        Trail                           BasisCurves (linear) of the body COM, per-vertex displayColor by speed

``body`` and ``foot`` carry ``xformOp:translate`` (double3) and ``xformOp:orient`` (quatf) with one time
sample per frame, taken from Newton's ``body_q`` (so the leg visibly compresses: the foot moves relative to
the body); values are in the env's frame (``Env_<i>``'s translate shifts them sideways). Frame f at
t = f / fps shows the control-step state nearest in time (100 Hz recording, no interpolation).

The asset's prims are copied (``Sdf.CopySpec``) rather than referenced, without their physics schemas and
attributes (rigid bodies, colliders, MuJoCo/Newton parameters, physics material bindings): the result is a
self-contained animation that a physics-enabled viewer plays back instead of re-simulating, and that keeps
no dangling relationship to the asset's /World/Looks material.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hopnewton import DEFAULT_ASSET
from hopnewton.eval.rollout import Trajectory
from hopnewton.eval.settings import EvalError
from hopnewton.physics.rotations import quat_rotate

_PHYSICS_PREFIXES = ("physics:", "mjc:", "newton:", "material:binding")
TRAIL_WIDTH_M = 0.004
SPEED_CMAP = "turbo"
STILL_SUFFIXES = (".png", ".jpg", ".jpeg", ".pdf", ".svg")  # what matplotlib's Agg backend writes
Writer = Literal["hopnewton", "newton"]  # who writes the stage: this module, or Newton's ViewerUSD (newton_writer)


@dataclass
class SampledFrames:
    """What was written to the stage, frame by frame (F frames, N envs); the still is drawn from it."""

    fps: float
    times_s: np.ndarray  # (F,) t = f / fps
    steps: np.ndarray  # (F,) index of the recorded state shown in frame f
    body_pos: np.ndarray  # (F, N, 3) env frame [m]
    body_quat_xyzw: np.ndarray  # (F, N, 4)
    foot_pos: np.ndarray  # (F, N, 3)
    foot_quat_xyzw: np.ndarray  # (F, N, 4)
    speed_m_s: np.ndarray  # (F, N) |v| of the body COM
    segment_start: np.ndarray  # (F, N) bool: a reset happened before frame f (a new trail segment starts)
    env_offset: np.ndarray  # (N, 3) translate of Env_<i>
    speed_range: tuple[float, float]


def sample_frames(traj: Trajectory, fps: float, spacing_m: float) -> SampledFrames:
    """Pick the recorded state nearest to each frame time t_f = f / fps, f = 0 .. floor(duration fps)."""
    if traj.body_q is None:
        raise ValueError("the trajectory has no body_q (roll out with record_body_q=True)")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    steps = traj.frame_steps(fps)
    times = np.arange(len(steps)) / fps
    bq = traj.body_q[steps]  # (F, N, 2, 7)
    speed = np.linalg.norm(traj.lin_vel_w[steps], axis=-1)
    done_cum = np.concatenate([np.zeros((1, traj.num_envs), int), np.cumsum(traj.done, axis=0)])  # (K+1, N)
    resets = done_cum[steps]
    seg_start = np.zeros_like(resets, bool)
    seg_start[1:] = resets[1:] != resets[:-1]
    n = traj.num_envs
    vmax = float(np.max(speed)) if speed.size else 1.0
    return SampledFrames(
        fps=float(fps),
        times_s=times,
        steps=steps,
        body_pos=bq[:, :, 0, :3].astype(np.float64),
        body_quat_xyzw=bq[:, :, 0, 3:].astype(np.float64),
        foot_pos=bq[:, :, 1, :3].astype(np.float64),
        foot_quat_xyzw=bq[:, :, 1, 3:].astype(np.float64),
        speed_m_s=speed,
        segment_start=seg_start,
        env_offset=np.stack([np.zeros(n), np.arange(n) * spacing_m, np.zeros(n)], -1),
        speed_range=(0.0, max(vmax, 1e-3)),
    )


def speed_colors(speed: np.ndarray, speed_range: tuple[float, float]) -> np.ndarray:
    """(..., 3) RGB of ``speed`` on the ``turbo`` colour map over ``speed_range``."""
    import matplotlib

    cmap = matplotlib.colormaps[SPEED_CMAP]
    lo, hi = speed_range
    return np.asarray(cmap(np.clip((speed - lo) / max(hi - lo, 1e-9), 0.0, 1.0)))[..., :3]


def _strip_physics(prim_spec) -> None:
    """Remove physics API schemas and physics/MuJoCo/Newton properties from a prim spec and its children."""
    if prim_spec.HasInfo("apiSchemas"):
        prim_spec.ClearInfo("apiSchemas")
    for prop in list(prim_spec.properties):
        if prop.name.startswith(_PHYSICS_PREFIXES):
            prim_spec.RemoveProperty(prop)
    for child in list(prim_spec.nameChildren):
        _strip_physics(child)


def _copy_asset_prim(asset_layer, src: str, dst_layer, dst: str) -> None:
    from pxr import Sdf

    if not Sdf.CopySpec(asset_layer, Sdf.Path(src), dst_layer, Sdf.Path(dst)):
        raise EvalError(f"cannot copy {src} from {asset_layer.identifier}")
    _strip_physics(dst_layer.GetPrimAtPath(dst))


def write_info(prim, info: dict | None, traj: Trajectory, frames: SampledFrames) -> None:
    """The hopnewton:* attributes of the stage's root prim: ``info`` (numbers as double, else string), the control
    step and the trail's speed range."""
    from pxr import Gf, Sdf

    for key, value in (info or {}).items():
        if isinstance(value, int | float) and not isinstance(value, bool):
            prim.CreateAttribute(f"hopnewton:{key}", Sdf.ValueTypeNames.Double, custom=True).Set(float(value))
        else:
            prim.CreateAttribute(f"hopnewton:{key}", Sdf.ValueTypeNames.String, custom=True).Set(str(value))
    prim.CreateAttribute("hopnewton:controlDt", Sdf.ValueTypeNames.Double, custom=True).Set(traj.dt)
    prim.CreateAttribute("hopnewton:speedRange", Sdf.ValueTypeNames.Double2, custom=True).Set(
        Gf.Vec2d(*frames.speed_range)
    )


def write_stage(
    frames: SampledFrames, traj: Trajectory, path: Path, asset_path: Path = DEFAULT_ASSET, info=None
) -> None:
    """Author the stage described in the module docstring at ``path`` (.usda text, .usdc/.usd binary)."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    from hopnewton.physics.asset import BODY_PATH, FOOT_PATH

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    asset_stage = Usd.Stage.Open(str(asset_path))
    if asset_stage is None:
        raise EvalError(f"cannot open the hopper asset {asset_path}")
    asset_layer = asset_stage.GetRootLayer()
    stage = Usd.Stage.CreateNew(str(path))
    if stage is None:
        raise EvalError(f"cannot create {path}")
    layer = stage.GetRootLayer()
    n_frames, n = frames.body_pos.shape[:2]
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(frames.fps)
    stage.SetFramesPerSecond(frames.fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(n_frames - 1)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    layer.documentation = "Generated by hopnewton/eval/usd/writer.py from a Newton rollout; see docs/EVALUATION.md."
    write_info(world.GetPrim(), info, traj, frames)

    # Ground quad under everything.
    world_xy = frames.body_pos[..., :2] + frames.env_offset[None, :, :2]
    lo = world_xy.reshape(-1, 2).min(0) - 0.5
    hi = world_xy.reshape(-1, 2).max(0) + 0.5
    ground = UsdGeom.Mesh.Define(stage, "/World/Ground")
    ground.CreatePointsAttr(
        Vt.Vec3fArray(
            [Gf.Vec3f(lo[0], lo[1], 0), Gf.Vec3f(hi[0], lo[1], 0), Gf.Vec3f(hi[0], hi[1], 0), Gf.Vec3f(lo[0], hi[1], 0)]
        )
    )
    ground.CreateFaceVertexCountsAttr([4])
    ground.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    ground.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(lo[0], lo[1], 0), Gf.Vec3f(hi[0], hi[1], 0)]))
    ground.CreateDisplayColorAttr([Gf.Vec3f(0.55, 0.55, 0.55)])

    for i in range(n):
        env_path = f"/World/Env_{i}"
        write_env(stage, env_path, frames, traj, i)
        UsdGeom.Xform.Define(stage, f"{env_path}/Hopper")
        for name, src, pos, quat in (
            ("body", BODY_PATH, frames.body_pos, frames.body_quat_xyzw),
            ("foot", FOOT_PATH, frames.foot_pos, frames.foot_quat_xyzw),
        ):
            dst = f"{env_path}/Hopper/{name}"
            _copy_asset_prim(asset_layer, src, layer, dst)
            prim = stage.GetPrimAtPath(dst)
            for prop in ("xformOp:translate", "xformOp:orient", "xformOpOrder"):
                if prim.HasProperty(prop):
                    prim.RemoveProperty(prop)
            xf = UsdGeom.Xformable(prim)
            t_path = xf.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).GetAttr().GetPath()
            o_path = xf.AddOrientOp(UsdGeom.XformOp.PrecisionFloat).GetAttr().GetPath()
            with Sdf.ChangeBlock():  # plain Sdf writes, batched: one notice instead of one per sample
                for f in range(n_frames):
                    layer.SetTimeSample(t_path, float(f), Gf.Vec3d(*pos[f, i]))
                    x, y, z, w = (float(c) for c in quat[f, i])
                    layer.SetTimeSample(o_path, float(f), Gf.Quatf(w, x, y, z))
        write_trail(stage, f"{env_path}/Trail", frames, i)
    layer.Save()


def write_env(stage, env_path: str, frames: SampledFrames, traj: Trajectory, env: int) -> None:
    """Env ``env``'s Xform at its side-by-side offset, with its commands as ``hopnewton:*`` attributes."""
    from pxr import Gf, Sdf, UsdGeom

    prim = UsdGeom.Xform.Define(stage, env_path)
    prim.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*frames.env_offset[env]))
    prim = prim.GetPrim()
    prim.CreateAttribute("hopnewton:vxCmd", Sdf.ValueTypeNames.Double, custom=True).Set(float(traj.v_x_cmd[0, env]))
    prim.CreateAttribute("hopnewton:zTgt", Sdf.ValueTypeNames.Double, custom=True).Set(float(traj.z_tgt[0, env]))


def write_trail(stage, prim_path: str, frames: SampledFrames, env: int) -> None:
    """Linear BasisCurves through the body COM, one curve per segment between resets, coloured by speed."""
    from pxr import Gf, Sdf, UsdGeom, Vt

    pts = frames.body_pos[:, env]
    seg_id = np.cumsum(frames.segment_start[:, env])
    counts = np.bincount(seg_id)
    keep = counts[seg_id] >= 2  # a linear curve needs two vertices
    pts, seg_id, speed = pts[keep], seg_id[keep], frames.speed_m_s[keep, env]
    counts = [int(c) for c in np.bincount(seg_id) if c >= 2]
    curves = UsdGeom.BasisCurves.Define(stage, prim_path)
    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    curves.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
    curves.CreateCurveVertexCountsAttr(Vt.IntArray(counts))
    curves.CreateWidthsAttr(Vt.FloatArray([TRAIL_WIDTH_M]))
    curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    colors = speed_colors(speed, frames.speed_range).astype(np.float32)
    color = curves.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
    color.Set(Vt.Vec3fArray.FromNumpy(colors))
    pv = UsdGeom.PrimvarsAPI(curves).CreatePrimvar("speed", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
    pv.Set(Vt.FloatArray.FromNumpy(speed.astype(np.float32)))
    if len(pts):
        curves.CreateExtentAttr(
            Vt.Vec3fArray([Gf.Vec3f(*(pts.min(0) - TRAIL_WIDTH_M)), Gf.Vec3f(*(pts.max(0) + TRAIL_WIDTH_M))])
        )


# ------------------------------------------------------------------------------------------------ still


def still_window(frames: SampledFrames, env: int = 0, max_travel_m: float = 1.4, max_s: float = 2.0) -> np.ndarray:
    """Frame indices of the close-up: the end of env ``env``'s longest reset-free stretch, at most
    ``max_travel_m`` of x travel and ``max_s`` seconds long."""
    seg = np.cumsum(frames.segment_start[:, env])
    longest = np.argmax(np.bincount(seg))
    frames_in = np.flatnonzero(seg == longest)
    x, t = frames.body_pos[frames_in, env, 0], frames.times_s[frames_in]
    first = len(frames_in) - 1
    while first > 0 and abs(x[-1] - x[first - 1]) <= max_travel_m and t[-1] - t[first - 1] <= max_s:
        first -= 1
    return frames_in[first:]


def render_still(frames: SampledFrames, asset_path: Path, path: Path, title: str, snapshots: int = 8) -> None:
    """The README still, drawn from the frames written to the stage.

    Top: close-up side view (x-z, true aspect) of Env_0 over its last ~1.4 m, the robot at ``snapshots``
    instants (frame, rotor discs, leg, foot) over its speed-coloured trail. Middle: the whole side trail
    (stretched). Bottom: top view of every env's trail, side by side as in the stage.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from hopnewton.physics.asset import read_asset

    asset = read_asset(asset_path)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = frames.body_pos.shape[1]
    cmap = matplotlib.colormaps[SPEED_CMAP]
    norm = matplotlib.colors.Normalize(*frames.speed_range)
    fig, (ax, side, top) = plt.subplots(
        3, 1, figsize=(10, 9), gridspec_kw={"height_ratios": [1.5, 0.7, 0.9]}, layout="constrained"
    )

    def trail(axis, xy: np.ndarray, env: int, sel: np.ndarray | None = None, lw: float = 2.0):
        sel = np.arange(len(xy)) if sel is None else sel
        seg = np.stack([xy[sel][:-1], xy[sel][1:]], 1)
        keep = ~frames.segment_start[sel[1:], env]
        lc = LineCollection(seg[keep], cmap=cmap, norm=norm, lw=lw)
        lc.set_array(frames.speed_m_s[sel[1:], env][keep])
        axis.add_collection(lc)
        return lc

    win = still_window(frames)
    pos0 = frames.body_pos[:, 0]
    lc = trail(ax, pos0[:, [0, 2]], 0, win, lw=2.5)
    half_x, half_z = 0.025, 0.015  # the frame cube: 5 x 5 x 3 cm (usd/hopper.usda)
    box = np.array([[-half_x, 0, -half_z], [half_x, 0, -half_z], [half_x, 0, half_z], [-half_x, 0, half_z]])
    picks = win[np.linspace(0, len(win) - 1, snapshots).round().astype(int)]
    for j, f in enumerate(picks):
        alpha = 0.35 + 0.65 * j / max(snapshots - 1, 1)
        bp, bq = frames.body_pos[f, 0], frames.body_quat_xyzw[f, 0]
        fp = frames.foot_pos[f, 0]
        corners = np.array([bp + quat_rotate(bq, c) for c in box])
        ax.fill(corners[:, 0], corners[:, 2], color="0.2", alpha=alpha, lw=0)
        for r in asset.rotor_pos_b[[0, 1]]:  # rotors 0 and 1 hide 3 and 2 in the side view
            c = bp + quat_rotate(bq, r + np.array([0, 0, 0.012]))
            d = quat_rotate(bq, np.array([0.0225, 0, 0]))
            ax.plot([c[0] - d[0], c[0] + d[0]], [c[2] - d[2], c[2] + d[2]], color="tab:orange", lw=2, alpha=alpha)
        ax.plot([bp[0], fp[0]], [bp[2], fp[2]], color="0.5", lw=1.5, alpha=alpha)
        ax.add_patch(plt.Circle((fp[0], fp[2]), asset.foot_radius_m, color="k", alpha=alpha))
        ax.text(bp[0], bp[2] + 0.045, f"{frames.times_s[f]:.2f} s", ha="center", fontsize=7)
    ax.axhline(0, color="0.4", lw=1)
    xs = np.concatenate([frames.body_pos[win, 0, 0], frames.foot_pos[win, 0, 0]])
    half_span = max(0.5 * (xs.max() - xs.min()) + 0.08, 0.6)
    ax.set_xlim(0.5 * (xs.max() + xs.min()) - half_span, 0.5 * (xs.max() + xs.min()) + half_span)
    ax.set_ylim(-0.02, max(0.5, frames.body_pos[win, 0, 2].max() + 0.08))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(
        f"{title}\nclose-up of Env_0, {frames.times_s[win[0]]:.2f}-{frames.times_s[win[-1]]:.2f} s", fontsize=10
    )
    fig.colorbar(lc, ax=ax, label="COM speed [m/s] (all panels)", pad=0.01)

    trail(side, pos0[:, [0, 2]], 0)
    side.axhline(0, color="0.4", lw=1)
    side.axvspan(frames.body_pos[win[0], 0, 0], frames.body_pos[win[-1], 0, 0], color="0.9", zorder=0)
    side.set_xlim(min(pos0[:, 0].min() - 0.1, ax.get_xlim()[0]), max(pos0[:, 0].max() + 0.1, ax.get_xlim()[1]))
    side.set_ylim(-0.02, pos0[:, 2].max() + 0.05)
    side.set_xlabel("x [m]")
    side.set_ylabel("z [m]")
    side.set_title("whole trail of Env_0 (stretched; shaded: the close-up)", fontsize=9)

    allxy = frames.body_pos[..., :2] + frames.env_offset[None, :, :2]
    for i in range(n):
        xy = allxy[:, i]
        trail(top, xy, i)
        top.plot(*xy[-1], "ko", ms=3)
        top.text(xy[0, 0] - 0.05, xy[0, 1], f"Env_{i}", ha="right", va="center", fontsize=7)
    top.set_xlim(allxy[..., 0].min() - 0.4, allxy[..., 0].max() + 0.1)
    top.set_ylim(allxy[..., 1].min() - 0.25, allxy[..., 1].max() + 0.25)
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_title("top view, all envs side by side as in the stage (dot: last frame)", fontsize=9)
    fig.savefig(path, dpi=120)
    plt.close(fig)
