"""Video of a rollout through Newton's own OpenGL viewer (``newton.viewer.ViewerGL``), rendered offscreen.

``render_video`` replays a recorded :class:`hopnewton.eval.evaluate.Trajectory` (``body_q`` of body and foot at every
control step) into a one-world copy of the hopper's Newton model and draws it with ``ViewerGL(headless=True)``:
pyglet then opens an EGL context without a window, through the NVIDIA driver on a GPU host or Mesa's software
renderer (llvmpipe) on a CPU-only machine. The camera follows the hopper from the side (it travels along world
+x), and each frame carries a line with the time, the commands, the speed, the height and the electrical power.
``.mp4`` is written with imageio's ffmpeg (H.264), ``.gif`` with Pillow.

Frame f at t = f / fps shows the recorded control step nearest in time (the same sampling as the USD export).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

VIDEO_SUFFIXES = (".mp4", ".gif")
CAMERA_DISTANCE_M = 1.1
"""Distance of the camera from the hopper's path (world -y side)."""
CAMERA_HEIGHT_M = 0.35
CAMERA_PITCH_DEG = -6.0
GIF_COLORS = 48
"""Palette of a .gif (the scene is sky, a grey floor and a grey hopper: 48 colours keep it clean and the file small)."""
VIZ_INSTALL = "pip install -e '.[viz]'"


class RenderError(RuntimeError):
    """A video that cannot be made here (a missing package or no OpenGL context): one line for the user."""


def check_video_path(path: str | Path, overwrite: bool, flag: str = "--record") -> Path:
    """A video output path: .mp4 or .gif, absent and creatable (or ``overwrite``), its encoder importable."""
    from hopnewton.util.outputs import check_output_file

    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise RenderError(f"{flag} {path}: the video must end in .mp4 or .gif")
    check_output_file(path, overwrite, flag)
    if path.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            need = f"writing .mp4 needs imageio-ffmpeg ({VIZ_INSTALL}); .gif needs only Pillow"
            raise RenderError(f"{flag} {path}: {need}") from None
    _import_pyglet()
    return path


def _import_pyglet():
    try:
        import pyglet
    except ImportError:
        raise RenderError(f"rendering needs pyglet, Newton's OpenGL viewer's window library ({VIZ_INSTALL})") from None
    return pyglet


def open_viewer(width: int, height: int, headless: bool):
    """Newton's ViewerGL, offscreen (``headless``) or in a window; RenderError naming what is missing."""
    pyglet = _import_pyglet()
    if headless:
        pyglet.options["headless"] = True  # EGL, no window system
    import newton

    from hopnewton.util.cli import first_line

    try:
        return newton.viewer.ViewerGL(width=width, height=height, headless=headless)
    except Exception as exc:  # pyglet raises several types when no context can be made
        if headless:
            need = "EGL (Debian/Ubuntu: apt install libegl1 libgl1-mesa-dri; an NVIDIA driver brings its own)"
        else:
            need = "a display (or record offscreen with --record, or use --viewer rerun / null)"
        raise RenderError(f"no OpenGL context ({first_line(exc)}): this needs {need}") from None


class VideoWriter:
    """Frames (H, W, 3) uint8 to .mp4 (imageio-ffmpeg) or .gif (Pillow)."""

    def __init__(self, path: Path, fps: float):
        self.path, self.fps = Path(path), fps
        self._gif = self.path.suffix.lower() == ".gif"
        self._frames = []
        self._writer = None
        if not self._gif:
            import imageio_ffmpeg

            self._ffmpeg = imageio_ffmpeg

    def append(self, frame: np.ndarray) -> None:
        if self._gif:
            from PIL import Image

            self._frames.append(Image.fromarray(frame).quantize(colors=GIF_COLORS, method=Image.Quantize.MEDIANCUT))
            return
        if self._writer is None:
            h, w = frame.shape[:2]
            self._writer = self._ffmpeg.write_frames(
                str(self.path),
                (w, h),
                fps=self.fps,
                codec="libx264",
                pix_fmt_out="yuv420p",
                quality=7,
                macro_block_size=8,
            )
            self._writer.send(None)
        self._writer.send(np.ascontiguousarray(frame))

    def close(self) -> None:
        if self._gif and self._frames:
            ms = int(round(1000.0 / self.fps))
            self._frames[0].save(self.path, save_all=True, append_images=self._frames[1:], duration=ms, loop=0)
        elif self._writer is not None:
            self._writer.close()


def overlay_line(traj, step: int, env: int) -> str:
    """The state and commands of ``env`` at recorded step ``step``, as drawn on the frame (two lines)."""
    p = traj.pos_w[step, env]
    v = traj.lin_vel_w[step, env]
    power = float(traj.p_elec_w[max(step - 1, 0), env].sum()) if traj.num_steps else float("nan")
    return (
        f"t {step * traj.dt:5.2f} s   v_x,cmd {traj.v_x_cmd[step, env]:.2f}   v_x {v[0]:5.2f} m/s\n"
        f"z_tgt {traj.z_tgt[step, env]:.2f}   z {p[2]:.2f} m   power {power:5.1f} W"
    )


def draw_text(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    box = draw.multiline_textbbox((8, 6), text)
    draw.rectangle((box[0] - 4, box[1] - 3, box[2] + 4, box[3] + 3), fill=(0, 0, 0))
    draw.multiline_text((8, 6), text, fill=(255, 255, 255))
    return np.asarray(img)


def follow_camera(viewer, body_pos: np.ndarray) -> None:
    """Side view from world -y, level with the hopper's path, following its x."""
    import warp as wp

    x, y = float(body_pos[0]), float(body_pos[1])
    viewer.set_camera(wp.vec3(x, y - CAMERA_DISTANCE_M, CAMERA_HEIGHT_M), pitch=CAMERA_PITCH_DEG, yaw=90.0)


class OffscreenRenderer:
    """A one-world copy of the hopper's Newton model drawn by a headless ViewerGL, one pose at a time."""

    def __init__(self, asset_path: str | Path, size=(640, 360)):
        from hopnewton.physics.asset import build_model, read_asset

        self.model = build_model(read_asset(asset_path), 1, "cpu")
        self.state = self.model.state()
        self.viewer = open_viewer(*size, headless=True)
        self.viewer.set_model(self.model)
        self._t = 0.0

    def frame(self, body_q: np.ndarray, camera_x: float | None = None, dt: float = 1.0 / 30.0) -> np.ndarray:
        """The image (H, W, 3) uint8 of the hopper at ``body_q`` (2, 7: body, foot; position, quaternion xyzw),
        seen from the side; the camera follows the body unless ``camera_x`` pins it."""
        import warp as wp

        self.state.body_q.assign(wp.array(np.asarray(body_q, np.float32), dtype=wp.transform))
        cam = np.array(body_q[0, :3], np.float64)
        if camera_x is not None:
            cam[0] = camera_x
        follow_camera(self.viewer, cam)
        self.viewer.begin_frame(self._t)
        self.viewer.log_state(self.state)
        self.viewer.end_frame()
        self._t += dt
        return self.viewer.get_frame().numpy()

    def close(self) -> None:
        self.viewer.close()


def render_video(
    traj, asset_path: str | Path, path: str | Path, fps: float = 30.0, env: int = 0, size=(640, 360), text=True
) -> int:
    """Write env ``env`` of ``traj`` (recorded with ``body_q``) as a video; returns the number of frames."""
    if traj.body_q is None:
        raise ValueError("the trajectory was recorded without body_q (rollout(..., record_body_q=True))")
    renderer = OffscreenRenderer(asset_path, size)
    writer = VideoWriter(Path(path), fps)
    try:
        steps = traj.frame_steps(fps)
        for k in steps:
            frame = renderer.frame(traj.body_q[k, env], dt=1.0 / fps)
            writer.append(draw_text(frame, overlay_line(traj, int(k), env)) if text else frame)
    finally:
        writer.close()
        renderer.close()
    return len(steps)
