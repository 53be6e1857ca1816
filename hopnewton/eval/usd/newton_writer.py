"""``scripts/export_usd.py --writer newton``: Newton's ``ViewerUSD`` writes the animated hopper, this module adds
only what ViewerUSD does not write.

Stage layout (Z up, metres, ``timeCodesPerSecond = framesPerSecond = fps``, time codes 0 .. F - 1)::

    /root                                   defaultPrim (ViewerUSD's); hopnewton:* attributes say what was rolled out
      geometry/<type>_<k>                   ViewerUSD: one Gprim prototype per distinct shape of the Newton model
      model/shapes/shape_<b>/instance_<j>   ViewerUSD: one prim per shape and world, referencing its prototype,
                                            translate/orient/scale time-sampled in world coordinates (the world
                                            offset included); hopnewton:shape (the asset prim) and hopnewton:world
                                            are added here
      model/com, joints, inertia_boxes      ViewerUSD's debug instancers (hidden or empty)
      Materials/mat_*                       ViewerUSD: one UsdPreviewSurface per shape colour
      envs/Env_<i>                          hopnewton: Xform at Newton's world offset; hopnewton:vxCmd, hopnewton:zTgt
        Trail                               hopnewton: the BasisCurves trail of ``export_usd`` (per-vertex speed colour)

The hopper is replayed, not re-simulated: the model is ``hopnewton.physics.asset.build_model`` of the same asset
(N worlds on a ground plane, as the rollout used), and frame f gets the recorded ``body_q`` of step
``Trajectory.frame_steps``[f] through ``begin_frame(f / fps)``, ``log_state``, ``end_frame``; ViewerUSD turns it
into every shape's world pose.
Worlds are laid side by side along y with ``set_world_offsets((0, spacing, 0))`` (a centred row).

By hand, because ViewerUSD does not write them (Newton 1.8): the trail (its ``log_lines`` is a PointInstancer of
capsules, one colour per segment, with no curve, per-vertex colour or primvar); the hopnewton:* metadata (its
``log_scalar`` and ``log_array`` do nothing in the USD backend); one prim per env to hold them (its shapes are grouped
by geometry, not by world); and the labels naming which asset prim and world each shape instance draws.

Why ``--writer hopnewton`` stays the default: ViewerUSD's poses are the same (the tests check both writers against
the rollout), but its stage is not the same stage. It drops the asset's prim names and hierarchy (the 4 N rotor discs
are ``shape_0/instance_0 .. 4N-1``), re-authors the shapes from the model and writes ``model.shape_color``, which the
importer keeps sRGB-encoded (the authored disc colour 0.85, 0.35, 0.2 comes out 0.93, 0.63, 0.48), and it samples
every shape's translate, orient, scale, visibility, displayColor and displayOpacity at every frame instead of one
translate and orient per body: 2.7 MB against 0.39 MB for the README's command (3 envs, 5 s at 60 fps), whose
body and foot positions the two writers give alike to 3e-8 m.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from newton.viewer import ViewerUSD

from hopnewton import DEFAULT_ASSET
from hopnewton.eval.rollout import Trajectory
from hopnewton.eval.usd.writer import SampledFrames, write_env, write_info, write_trail


class HopperViewerUSD(ViewerUSD):
    """ViewerUSD with the worlds side by side along y and every shape instance labelled with its asset prim and world.

    ``close`` labels the instances (``hopnewton:shape``, ``hopnewton:world``) and then saves, as ViewerUSD does.
    """

    def __init__(self, output_path: str | Path, fps: float, num_frames: int, spacing_m: float):
        self.spacing_m = float(spacing_m)
        super().__init__(str(output_path), fps=fps, up_axis="Z", num_frames=num_frames)

    def set_model(self, model):
        super().set_model(model)
        if model is not None:
            self.set_world_offsets((0.0, self.spacing_m, 0.0))

    def instance_shapes(self) -> dict[str, int]:
        """Path of each shape instance prim -> the model's shape index.

        ViewerBase keeps its shape batches in ``_shape_instances`` (no public accessor in Newton 1.8, pinned in
        pyproject.toml); ViewerUSD writes batch ``name``'s j-th instance at ``<name>/instance_<j>``."""
        return {
            f"{self._get_path(batch.name)}/instance_{j}": int(s)
            for batch in self._shape_instances.values()
            for j, s in enumerate(batch.model_shapes)
        }

    def close(self):
        from pxr import Sdf

        labels = self.model.shape_label if self.model is not None else []
        worlds = self.model.shape_world.numpy() if self.model is not None else []
        for path, s in self.instance_shapes().items():
            prim = self.stage.GetPrimAtPath(path)
            if prim:
                prim.CreateAttribute("hopnewton:shape", Sdf.ValueTypeNames.String, custom=True).Set(labels[s])
                prim.CreateAttribute("hopnewton:world", Sdf.ValueTypeNames.Int, custom=True).Set(int(worlds[s]))
        super().close()


def write_stage_newton(
    frames: SampledFrames,
    traj: Trajectory,
    path: Path,
    asset_path: Path = DEFAULT_ASSET,
    info: dict | None = None,
    spacing_m: float = 0.5,
) -> SampledFrames:
    """Author the stage described in the module docstring at ``path`` (.usda text, .usdc/.usd binary).

    Returns ``frames`` with ``env_offset`` set to Newton's world offsets (what the stage shows; the still uses it).
    """
    import warp as wp
    from pxr import UsdGeom

    from hopnewton.physics.asset import build_model, read_asset

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n_frames, n = frames.body_pos.shape[:2]
    model = build_model(read_asset(asset_path), n, "cpu")
    state = model.state()
    viewer = HopperViewerUSD(path, frames.fps, n_frames, spacing_m)
    viewer.set_model(model)
    body_q = traj.body_q[frames.steps].reshape(n_frames, -1, 7).astype(np.float32)  # (F, N * 2, 7), world-major
    for f in range(n_frames):
        state.body_q.assign(wp.array(body_q[f], dtype=wp.transform, device="cpu"))
        viewer.begin_frame(f / frames.fps)
        viewer.log_state(state)
        viewer.end_frame()
    frames = replace(frames, env_offset=viewer.world_offsets.numpy().astype(np.float64))

    stage = viewer.stage
    stage.GetRootLayer().documentation = (
        "Written by Newton's ViewerUSD (hopnewton/eval/usd/newton_writer.py) from a replayed rollout; "
        "see its docstring."
    )
    write_info(viewer.root.GetPrim(), info, traj, frames)
    envs = UsdGeom.Scope.Define(stage, viewer.root.GetPath().AppendChild("envs")).GetPath()
    for i in range(n):
        env_path = f"{envs}/Env_{i}"
        write_env(stage, env_path, frames, traj, i)
        write_trail(stage, f"{env_path}/Trail", frames, i)
    viewer.close()
    return frames
