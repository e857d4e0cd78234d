"""Render a recorded rollout with MuJoCo's offscreen renderer and write it as a GIF or MP4.

The frames are drawn from a ``ttjax.sim.loop.Trace`` (``record=True``) on the CPU: per frame the arm's joint
positions and the ball's position are set in the MuJoCo model of ``ttjax/scenes/scene.xml`` (the MJX scene's
``mjModel``) and ``mujoco.Renderer`` draws it; nothing is compiled beyond the rollout that recorded the trace.

Offscreen GL: headless Linux needs ``MUJOCO_GL=egl`` (or ``osmesa``) set before MuJoCo is first imported;
``ttjax render`` sets ``egl`` when neither ``MUJOCO_GL`` nor a display is set. ``gl_error`` says whether a
context can be made. GIFs are written with Pillow; MP4s need the ``render`` extra (imageio with its FFmpeg
plugin: ``pip install 'ttjax[render]'``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

__all__ = ["FIT", "default_gl", "gl_error", "camera_names", "trial_frames", "render_frames", "write_video"]

FIT = "fit"
"""Camera name of a free camera that frames the ball's whole recorded path, seen from the side (−x) and a
little above; any other name is one of the scene's cameras ("side", "behind_robot")."""


def default_gl() -> None:
    """Choose EGL for MuJoCo's offscreen rendering on headless Linux (no ``MUJOCO_GL``, no display); call it
    before MuJoCo is first imported (the command line's edge does)."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")


def gl_error() -> str | None:
    """None if MuJoCo can make an offscreen GL context here, else why not (one line)."""
    import mujoco

    try:
        model = mujoco.MjModel.from_xml_string("<mujoco/>")
        with mujoco.Renderer(model, 8, 8):
            pass
    except Exception as e:  # the GL backends raise several types (ImportError, FatalError, OpenGL errors)
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        return f"no offscreen GL context (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {first}"
    return None


def camera_names() -> tuple[str, ...]:
    """The cameras ``render_frames`` accepts: the scene's named cameras and ``FIT``."""
    import mujoco

    from ttjax.physics import scene

    model = scene.load_model()
    return (*(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)), FIT)


def trial_frames(trace, trial: int = 0, every: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The arm's joint positions (F, 7) and the ball's positions (F, 3) of one trial of a ``Trace``, every
    ``every``-th tick."""
    q = np.asarray(trace.q)[::every, trial]
    ball = np.asarray(trace.ball_pos)[::every, trial]
    return q, ball


def render_frames(
    q: np.ndarray, ball: np.ndarray, *, width: int = 320, height: int = 240, camera: str = "side"
) -> np.ndarray:
    """RGB frames (F, height, width, 3) uint8 of the scene with the arm at ``q`` (F, 7) and the ball at
    ``ball`` (F, 3), seen by the scene camera ``camera`` or, with ``FIT``, by one framing the ball's path."""
    import mujoco

    from ttjax.physics import scene

    model = scene.load_model()
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    idx = scene.scene_indices(model)
    data = mujoco.MjData(model)
    view: mujoco.MjvCamera | str = camera
    if camera == FIT:
        lo, hi = ball.min(axis=0), ball.max(axis=0)
        view = mujoco.MjvCamera()
        view.type = mujoco.mjtCamera.mjCAMERA_FREE
        view.lookat[:] = (lo + hi) / 2
        view.distance = max(1.5 * float(np.max(hi - lo)), 0.2)
        view.azimuth, view.elevation = 0.0, -15.0
    frames = np.empty((len(q), height, width, 3), np.uint8)
    with mujoco.Renderer(model, height, width) as renderer:
        for i, (qi, bi) in enumerate(zip(q, ball, strict=True)):
            data.qpos[idx.arm_qpos] = qi
            data.qpos[idx.ball_qpos : idx.ball_qpos + 7] = (*bi, 1.0, 0.0, 0.0, 0.0)
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=view)
            frames[i] = renderer.render()
    return frames


def write_video(frames: np.ndarray, path: str | Path, fps: float) -> Path:
    """Write frames (F, H, W, 3) uint8 as a looping GIF (Pillow) or an MP4 (imageio's FFmpeg plugin, the
    ``render`` extra), by the suffix of ``path``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        duration = max(int(round(1000.0 / fps)), 10)  # ms per frame; GIF's unit is 10 ms
        images[0].save(path, save_all=True, append_images=images[1:], duration=duration, loop=0)
    elif suffix == ".mp4":
        try:
            import imageio.v2 as imageio
        except ImportError:
            raise RuntimeError("writing MP4 needs imageio: pip install 'ttjax[render]'") from None
        imageio.mimwrite(path, list(frames), fps=fps, macro_block_size=1)
    else:
        raise ValueError(f"out: expected a .gif or .mp4 file, got {path.name!r}")
    return path
