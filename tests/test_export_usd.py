"""scripts/export_usd.py on the CPU: the stage reopens with pxr, has the prims and time samples, and shows the sim."""

import numpy as np
import pytest

from hopnewton import DEFAULT_ASSET
from hopnewton.apps.export_usd import export, main, parse_args
from hopnewton.eval.usd import writer as ex
from hopnewton.physics.asset import read_asset

FPS = 60.0
SPACING = 0.5


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("usd") / "hover.usda"
    argv = ["--policy", "hover", "--num-envs", "2", "--duration", "0.5", "--fps", str(FPS), "--out", str(out)]
    args = parse_args([*argv, "--spacing", str(SPACING), "--seed", "3", "--no-progress"])
    frames, traj = export(args)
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
    asset = read_asset(DEFAULT_ASSET)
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
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and expected in err and len(err.splitlines()) == 1


# ------------------------------------------------------------------ --writer newton (Newton's ViewerUSD)

FPS_NEWTON = 30.0


@pytest.fixture(scope="module")
def exported_newton(tmp_path_factory):
    out = tmp_path_factory.mktemp("usd_newton") / "hover.usda"
    argv = ["--policy", "hover", "--num-envs", "2", "--duration", "0.5", "--fps", str(FPS_NEWTON), "--out", str(out)]
    args = parse_args([*argv, "--writer", "newton", "--spacing", str(SPACING), "--seed", "3", "--no-progress"])
    frames, traj = export(args)
    return out, frames, traj


def _instances(stage) -> dict[tuple[str, int], object]:
    """(asset prim, world) -> the ViewerUSD instance prim that draws it."""
    found = {}
    for prim in stage.Traverse():
        if prim.HasAttribute("hopnewton:shape"):
            key = (prim.GetAttribute("hopnewton:shape").Get(), prim.GetAttribute("hopnewton:world").Get())
            assert key not in found, key
            found[key] = prim
    return found


def test_newton_stage_has_the_time_samples_at_the_fps(exported_newton):
    from pxr import Usd, UsdGeom

    from hopnewton.physics.asset import BODY_PATH, FOOT_PATH

    path, frames, traj = exported_newton
    stage = Usd.Stage.Open(str(path))
    n_frames = int(np.floor(0.5 * FPS_NEWTON)) + 1
    assert len(frames.steps) == n_frames
    assert stage.GetTimeCodesPerSecond() == FPS_NEWTON and stage.GetFramesPerSecond() == FPS_NEWTON
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == n_frames - 1
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    root = stage.GetDefaultPrim()
    assert root.GetPath() == "/root"
    assert root.GetAttribute("hopnewton:policy").Get() == "hover" and root.GetAttribute("hopnewton:seed").Get() == 3
    assert root.GetAttribute("hopnewton:controlDt").Get() == traj.dt
    parts = [f"{BODY_PATH}/frame_collider", f"{FOOT_PATH}/foot_collider", f"{FOOT_PATH}/leg_rod"]
    parts += [f"{BODY_PATH}/rotor_{r}/disc" for r in range(4)]
    inst = _instances(stage)
    assert set(inst) == {(p, i) for p in parts for i in range(2)} | {("ground_plane", -1)}
    for (part, _), prim in inst.items():
        ops = UsdGeom.Xformable(prim).GetOrderedXformOps()
        assert [op.GetOpName() for op in ops] == ["xformOp:translate", "xformOp:orient", "xformOp:scale"], part
        for op in ops:
            assert op.GetTimeSamples() == list(range(n_frames)), part
    offsets = np.stack([np.zeros(2), (np.arange(2) - 0.5) * SPACING, np.zeros(2)], -1)  # Newton's centred row
    assert np.array_equal(frames.env_offset, offsets)  # what the still draws
    for i in range(2):
        env = stage.GetPrimAtPath(f"/root/envs/Env_{i}")
        assert np.allclose(UsdGeom.Xformable(env).GetOrderedXformOps()[0].Get(), offsets[i], atol=1e-7)
        assert env.GetAttribute("hopnewton:vxCmd").Get() == pytest.approx(traj.v_x_cmd[0, i])
        trail = UsdGeom.BasisCurves(stage.GetPrimAtPath(f"/root/envs/Env_{i}/Trail"))
        points = np.array(trail.GetPointsAttr().Get())
        assert np.allclose(points, traj.body_q[frames.steps, i, 0, :3], atol=1e-6)
    # Poses only: ViewerUSD writes no physics schema or attribute.
    for prim in stage.Traverse():
        assert not [s for s in prim.GetAppliedSchemas() if s.startswith("Physics")], prim.GetPath()
        assert not [a for a in prim.GetPropertyNames() if a.startswith(("physics:", "mjc:", "newton:"))]
    assert path.with_name("hover_still.png").read_bytes()[:4] == b"\x89PNG"


def test_newton_stage_shows_the_recorded_body_q(exported_newton):
    from pxr import Gf, Usd, UsdGeom

    from hopnewton.physics.asset import BODY_PATH, FOOT_PATH

    path, frames, traj = exported_newton
    stage = Usd.Stage.Open(str(path))
    asset = read_asset(DEFAULT_ASSET)
    inst = _instances(stage)
    cache = UsdGeom.XformCache()
    for i in range(2):
        offset = np.array([0.0, (i - 0.5) * SPACING, 0.0])
        for f in range(len(frames.steps)):
            k = frames.steps[f]
            assert k == round(f / FPS_NEWTON / traj.dt)
            cache.SetTime(Usd.TimeCode(f))
            for part, b in ((f"{BODY_PATH}/frame_collider", 0), (f"{FOOT_PATH}/foot_collider", 1)):
                m = cache.GetLocalToWorldTransform(inst[(part, i)])
                assert np.allclose(m.ExtractTranslation(), traj.body_q[k, i, b, :3] + offset, atol=1e-6), (part, f)
                q = UsdGeom.Xformable(inst[(part, i)]).GetOrderedXformOps()[1].Get(Usd.TimeCode(f))
                x, y, z, w = traj.body_q[k, i, b, 3:]
                assert np.allclose([q.GetReal(), *q.GetImaginary()], [w, x, y, z], atol=1e-6), (part, f)
            # A rotor disc sits at its authored offset in the body frame: the model's shape transform.
            disc = np.array(cache.GetLocalToWorldTransform(inst[(f"{BODY_PATH}/rotor_1/disc", i)]).ExtractTranslation())
            bx, by, bz, bw = traj.body_q[k, i, 0, 3:]
            rot = np.array(Gf.Matrix3d(Gf.Rotation(Gf.Quatd(float(bw), float(bx), float(by), float(bz)))))
            local = asset.rotor_pos_b[1] + np.array(
                [0.0, 0.0, 0.012]
            )  # rotor_1 + its disc's translate (usd/hopper.usda)
            assert np.allclose(disc, traj.body_q[k, i, 0, :3] + offset + local @ rot, atol=1e-6)


def test_bad_writer_is_a_one_line_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--policy", "zero", "--out", str(tmp_path / "x.usda"), "--writer", "blender"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "--writer" in err and len(err.splitlines()) == 1
    for argv, expected in (
        (["--fps", "0"], "--fps must be positive"),
        (["--fps", "500"], "--fps must be at most the control rate"),
        (["--spacing", "-1"], "--spacing must be a finite number >= 0"),
    ):
        assert main(["--policy", "zero", "--out", str(tmp_path / "x.usda"), "--writer", "newton", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and expected in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x.usda").exists()
