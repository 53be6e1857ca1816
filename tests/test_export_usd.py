"""scripts/export_usd.py on the CPU: the stage reopens with pxr, has the prims and time samples, and shows the sim."""

import numpy as np
import pytest

from hopnewton import export_usd as ex
from hopnewton.model import read_asset

FPS = 60.0
SPACING = 0.5


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("usd") / "hover.usda"
    argv = ["--policy", "hover", "--num-envs", "2", "--duration", "0.5", "--fps", str(FPS), "--out", str(out)]
    args = ex.parse_args([*argv, "--spacing", str(SPACING), "--seed", "3", "--no-progress"])
    frames, traj = ex.export(args)
    return out, frames, traj


def test_stage_has_the_prims_and_time_samples(exported):
    from pxr import Usd, UsdGeom

    path, frames, traj = exported
    stage = Usd.Stage.Open(str(path))
    n_frames = int(np.floor(0.5 * FPS)) + 1
    assert frames.body_pos.shape[:2] == (n_frames, 2)
    assert stage.GetTimeCodesPerSecond() == FPS and stage.GetFramesPerSecond() == FPS
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == n_frames - 1
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and stage.GetDefaultPrim().GetPath() == "/World"
    assert stage.GetPrimAtPath("/World/Ground").IsA(UsdGeom.Mesh)
    for i in range(2):
        env = f"/World/Env_{i}"
        for sub in ("Hopper/body/frame_collider", "Hopper/foot/foot_collider", "Hopper/foot/leg_rod"):
            assert stage.GetPrimAtPath(f"{env}/{sub}").IsA(UsdGeom.Gprim), sub
        for r in range(4):
            assert stage.GetPrimAtPath(f"{env}/Hopper/body/rotor_{r}/disc").IsA(UsdGeom.Cylinder)
        for part in ("body", "foot"):
            prim = stage.GetPrimAtPath(f"{env}/Hopper/{part}")
            ops = UsdGeom.Xformable(prim).GetOrderedXformOps()
            assert [op.GetOpName() for op in ops] == ["xformOp:translate", "xformOp:orient"]
            for op in ops:
                assert op.GetTimeSamples() == list(range(n_frames))
        trail = UsdGeom.BasisCurves(stage.GetPrimAtPath(f"{env}/Trail"))
        points = trail.GetPointsAttr().Get()
        colors = trail.GetDisplayColorPrimvar()
        assert trail.GetTypeAttr().Get() == UsdGeom.Tokens.linear
        assert sum(trail.GetCurveVertexCountsAttr().Get()) == len(points) == n_frames  # hover: no reset
        assert colors.GetInterpolation() == UsdGeom.Tokens.vertex and len(colors.Get()) == len(points)
        speed = np.array(UsdGeom.PrimvarsAPI(trail).GetPrimvar("speed").Get())
        assert np.allclose(speed, frames.speed_m_s[:, i], atol=1e-5)
        assert np.allclose(np.array(colors.Get()), ex.speed_colors(speed, frames.speed_range), atol=1e-5)
    # An animation, not a physics scene: no physics schema or attribute survived the copy.
    for prim in stage.Traverse():
        assert not prim.GetAppliedSchemas(), prim.GetPath()
        assert not [a for a in prim.GetPropertyNames() if a.startswith(("physics:", "mjc:", "newton:"))]
    assert path.with_name("hover_still.png").read_bytes()[:4] == b"\x89PNG"


def test_body_heights_and_leg_are_the_simulated_ones(exported):
    from pxr import Usd, UsdGeom

    path, frames, traj = exported
    stage = Usd.Stage.Open(str(path))
    asset = read_asset(ex.DEFAULT_ASSET)
    cache = UsdGeom.XformCache()
    for i in range(2):
        body = stage.GetPrimAtPath(f"/World/Env_{i}/Hopper/body")
        foot = stage.GetPrimAtPath(f"/World/Env_{i}/Hopper/foot")
        for f in range(0, len(frames.times_s), 7):
            k = frames.steps[f]
            assert k == round(f / FPS / traj.dt)
            cache.SetTime(Usd.TimeCode(f))
            p_body = np.array(cache.GetLocalToWorldTransform(body).ExtractTranslation())
            p_foot = np.array(cache.GetLocalToWorldTransform(foot).ExtractTranslation())
            # The env's readout pos_w (its own array, not body_q) at the frame's control step.
            assert p_body[2] == pytest.approx(traj.pos_w[k, i, 2], abs=1e-6)
            assert p_body[0] == pytest.approx(traj.pos_w[k, i, 0], abs=1e-6)
            assert p_body[1] == pytest.approx(traj.pos_w[k, i, 1] + i * SPACING, abs=1e-6)  # side by side
            # The leg: body-to-foot distance is the rest length minus the simulated compression.
            leg = np.linalg.norm(p_body - p_foot)
            assert leg == pytest.approx(asset.leg_rest_length_m - traj.leg_q[k, i], abs=1e-4)
            q = UsdGeom.Xformable(body).GetOrderedXformOps()[1].Get(Usd.TimeCode(f))
            x, y, z, w = traj.quat_w[k, i]
            assert np.allclose([q.GetReal(), *q.GetImaginary()], [w, x, y, z], atol=1e-6)


def test_binary_stage_and_bad_arguments(exported, tmp_path, capsys):
    from pxr import Usd

    _, frames, traj = exported
    ex.write_stage(frames, traj, tmp_path / "same.usdc")
    stage = Usd.Stage.Open(str(tmp_path / "same.usdc"))
    assert stage.GetPrimAtPath("/World/Env_1/Hopper/body").IsValid() and stage.GetEndTimeCode() == len(frames.steps) - 1
    for argv, expected in (
        (["--policy", "zero", "--out", str(tmp_path / "x.obj")], "must end in .usd"),
        (["--policy", "zero", "--out", str(tmp_path / "x.usda"), "--fps", "0"], "--fps must be positive"),
        (["--checkpoint", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "x.usda")], "checkpoint not found"),
    ):
        assert ex.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and expected in err and len(err.splitlines()) == 1
