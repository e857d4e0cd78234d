"""Rendering a recorded rollout (``ttjax.sim.render``, ``ttjax render``): MuJoCo's offscreen renderer, GIF/MP4."""

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from ttjax.sim import render


def _env() -> dict:
    """The environment of a fresh process: headless GL chosen before MuJoCo is imported there (this process
    may have imported MuJoCo already, with whatever backend it found), no compilation cache."""
    env = {**os.environ, "TTJAX_NO_CACHE": "1"}
    if sys.platform.startswith("linux") and not env.get("DISPLAY"):
        env.setdefault("MUJOCO_GL", "egl")
    return env


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def gl():
    """Skip unless MuJoCo can make an offscreen GL context (EGL or OSMesa on a headless machine)."""
    probe = _python("from ttjax.sim.render import gl_error; print(gl_error() or '')")
    if probe.returncode != 0:
        pytest.skip(f"GL probe failed: {(probe.stderr.strip().splitlines() or ['?'])[-1]}")
    if probe.stdout.strip():
        pytest.skip(probe.stdout.strip())


def test_render_command_writes_a_gif_of_a_kinematic_rollout(gl, tmp_path):
    """`ttjax render`: 3 frames (every 3rd of 9 ticks, a kinematic rollout of the "hold" player), 32×32 px,
    framed on the ball's path: a valid looping GIF whose frames differ (the ball moves)."""
    out = tmp_path / "rollout.gif"
    args = "--player hold --ticks 9 --every 3 --width 32 --height 32 --camera fit --fps 10"
    cli = f"import sys; from ttjax.cli import main; sys.argv = ['ttjax', 'render', *{args.split()!r}, '--out', {str(out)!r}]; main()"
    run = _python(cli)
    assert run.returncode == 0, run.stderr
    assert "3 frames" in run.stdout
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.n_frames == 3 and gif.size == (32, 32)
        frames = []
        for i in range(gif.n_frames):
            gif.seek(i)
            frames.append(np.asarray(gif.convert("RGB"), dtype=int))
    assert all(np.any(a != b) for a, b in zip(frames, frames[1:], strict=False))
    assert all(f.std() > 0 for f in frames)  # a scene, not a blank frame


def test_trial_frames_take_every_nth_tick():
    class Trace:
        q = np.arange(10 * 2 * 7, dtype=float).reshape(10, 2, 7)
        ball_pos = np.arange(10 * 2 * 3, dtype=float).reshape(10, 2, 3)

    q, ball = render.trial_frames(Trace, trial=1, every=4)
    np.testing.assert_array_equal(q, Trace.q[[0, 4, 8], 1])
    np.testing.assert_array_equal(ball, Trace.ball_pos[[0, 4, 8], 1])


def test_write_video_gif_and_mp4(tmp_path):
    frames = np.zeros((3, 16, 16, 3), np.uint8)
    frames[1, 4:8] = 255
    frames[2, 8:12] = 128
    with Image.open(render.write_video(frames, tmp_path / "a.gif", fps=20)) as gif:
        assert gif.n_frames == 3 and gif.info["duration"] == 50
    with pytest.raises(ValueError, match="out"):
        render.write_video(frames, tmp_path / "a.png", fps=20)
    pytest.importorskip("imageio_ffmpeg", reason="MP4 needs the 'render' extra (imageio, imageio-ffmpeg)")
    path = render.write_video(frames, tmp_path / "a.mp4", fps=20)
    assert path.stat().st_size > 0 and path.read_bytes()[4:8] == b"ftyp"


BAD = [
    (["--out", "x.png"], "--out"),
    (["--out", "x.gif", "--every", "0"], "--every"),
    (["--out", "x.gif", "--width", "0"], "--width"),
    (["--out", "x.gif", "--ticks", "0"], "--ticks"),
    (["--out", "x.gif", "--player", "smash"], "--player"),
    (["--out", "x.gif", "--gun", "up"], "--gun"),
    (["--out", "x.gif", "--posture", "sideways"], "--posture"),
    (["--out", "x.gif", "--estimator", "kalman"], "--estimator"),
    (["--out", "x.gif", "--duration", "-1"], "--duration"),
    (["--out", "x.gif", "--camera", "top"], "--camera"),
]


@pytest.mark.parametrize(("argv", "named"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_render_command_bad_option_is_one_named_line_and_exit_2(argv, named, monkeypatch, tmp_path):
    from typer.testing import CliRunner

    from ttjax.cli import app, register_commands

    def no_jax(*a, **k):
        raise AssertionError("JAX was configured before the options were checked")

    register_commands()
    monkeypatch.setattr("ttjax.cli.render.configure_jax", no_jax)
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(app, ["render", *argv])
    assert r.exit_code == 2, r.output
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and named in lines[0], r.stderr
