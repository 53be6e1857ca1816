"""Offscreen rendering through Newton's ViewerGL (EGL, Mesa's software renderer on the CPU), videos, and play."""

import subprocess
import sys

import numpy as np
import pytest

from hopnewton import DEFAULT_ASSET, REPO_ROOT
from hopnewton.eval.render import OffscreenRenderer

UPRIGHT = np.array([0.0, 0.0, 0.0, 1.0])


def _pose(x: float, z: float = 0.3) -> np.ndarray:
    """body and foot (2, 7) of an upright hopper at (x, 0, z), the foot 0.12 m below the body."""
    return np.array([[x, 0.0, z, *UPRIGHT], [x, 0.0, z - 0.12, *UPRIGHT]])


@pytest.fixture(scope="module")
def renderer():
    r = OffscreenRenderer(DEFAULT_ASSET, size=(320, 180))
    yield r
    r.close()


def _hopper_columns(frame: np.ndarray, background: np.ndarray) -> np.ndarray:
    changed = np.abs(frame.astype(int) - background.astype(int)).sum(axis=2) > 40
    return np.nonzero(changed)[1]


def test_frame_shows_the_hopper_where_the_state_puts_it(renderer):
    background = renderer.frame(_pose(50.0), camera_x=0.0)  # the hopper far out of view
    left = renderer.frame(_pose(-0.15), camera_x=0.0)
    right = renderer.frame(_pose(0.15), camera_x=0.0)
    assert left.shape == (180, 320, 3) and left.dtype == np.uint8
    assert background.std() > 5.0  # sky and ground, not a blank image
    cols_left, cols_right = _hopper_columns(left, background), _hopper_columns(right, background)
    assert cols_left.size > 20 and cols_right.size > 20  # the hopper is drawn
    # seen from world -y, +x is to the right: 0.3 m of travel moves its pixels right by a good part of the image
    assert np.median(cols_right) - np.median(cols_left) > 30


def test_camera_follows_the_hopper(renderer):
    a = renderer.frame(_pose(0.0))
    b = renderer.frame(_pose(3.0))  # the camera moves with it: the hopper stays where it was in the image
    bg = renderer.frame(_pose(50.0), camera_x=0.0)
    assert abs(np.median(_hopper_columns(a, bg)) - np.median(_hopper_columns(b, renderer.frame(_pose(60.0), 3.0)))) < 5


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_evaluate_records_its_rollout(tmp_path, suffix):
    from hopnewton.apps.evaluate import parse_args
    from hopnewton.eval import evaluate as ev

    video = tmp_path / f"clip{suffix}"
    args = parse_args(
        ["--policy", "hover", "--num-envs", "2", "--duration", "0.5", "--no-figures", "--no-progress"]
        + ["--out", str(tmp_path / "eval"), "--record", str(video), "--record-fps", "20", "--record-env", "1"]
    )
    m = ev.evaluate(args)
    assert m["video"] == {"path": str(video), "frames": 11, "fps": 20.0, "env": 1}
    assert video.stat().st_size > 1000
    if suffix == ".gif":
        from PIL import Image

        with Image.open(video) as im:
            assert im.n_frames == 11 and im.size == (640, 360)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--record", "clip.avi"], "must end in .mp4 or .gif"),
        (["--record", "clip.gif", "--record-fps", "500"], "--record-fps must be in (0, 100]"),
        (["--record", "clip.gif", "--record-env", "3"], "--record-env must be in [0, 2)"),
    ],
)
def test_bad_record_options_are_one_line(tmp_path, capsys, extra, message):
    from hopnewton.apps.evaluate import main

    extra = [str(tmp_path / e) if e.startswith("clip") else e for e in extra]
    argv = ["--policy", "hover", "--num-envs", "2", "--duration", "0.2", "--out", str(tmp_path / "o"), *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not list(tmp_path.glob("clip*"))


def test_window_without_a_display_is_one_line_naming_the_way_out(tmp_path):
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "OMP_NUM_THREADS": "1"}  # no DISPLAY
    ckpt = REPO_ROOT / "models" / "hop_in_place" / "model_279.pt"
    proc = subprocess.run(
        [sys.executable, str(REPO_ROOT / "scripts" / "play.py"), "--checkpoint", str(ckpt), "--duration", "1"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "display" in lines[0] and "--record" in lines[0] and "Traceback" not in proc.stderr


def test_play_headless_runs_its_steps_at_the_command():
    from hopnewton.apps.play import parse_args
    from hopnewton.eval.play import live

    ckpt = str(REPO_ROOT / "models" / "hop_in_place" / "model_279.pt")
    done = live(parse_args(["--checkpoint", ckpt, "--viewer", "null", "--duration", "0.5", "--vx", "0"]))
    assert done["steps"] == 50 and 0.0 < done["mean_power_w"] < 30.0


class _Keys:
    def __init__(self):
        self.held = set()

    def is_key_down(self, key):
        return key in self.held


def test_arrow_keys_steer_once_per_press_inside_the_range():
    from hopnewton.eval.play import KeyEdges, _steer

    class Commands:
        vx = np.array([1.95], np.float32)
        z = np.array([0.4], np.float32)

    viewer = _Keys()
    keys = KeyEdges(viewer)
    viewer.held = {"up"}
    assert _steer(keys, Commands, (0.0, 2.0), (0.35, 0.65))
    assert Commands.vx[0] == pytest.approx(2.0)  # clamped to the training range
    assert not _steer(keys, Commands, (0.0, 2.0), (0.35, 0.65))  # still held: no second step
    viewer.held = {"left"}
    assert _steer(keys, Commands, (0.0, 2.0), (0.35, 0.65))
    assert Commands.z[0] == pytest.approx(0.35)


def test_exported_onnx_and_torchscript_play_as_the_checkpoint():
    from hopnewton.apps.play import parse_args
    from hopnewton.eval.play import live

    exported = REPO_ROOT / "models" / "hop_in_place" / "exported"
    runs = {}
    for name in ("policy.onnx", "policy.pt", "../model_279.pt"):
        args = ["--checkpoint", str(exported / name), "--viewer", "null", "--duration", "0.3", "--vx", "0"]
        runs[name] = live(parse_args(args))["mean_power_w"]
    assert runs["policy.onnx"] == pytest.approx(runs["../model_279.pt"], rel=1e-3)
    assert runs["policy.pt"] == pytest.approx(runs["../model_279.pt"], rel=1e-3)
