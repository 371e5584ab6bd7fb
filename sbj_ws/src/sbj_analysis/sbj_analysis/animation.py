"""An animated GIF of pendulum, paddle and ball from the recording (matplotlib, Pillow)."""

from __future__ import annotations

import math
from pathlib import Path

from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from sbj_analysis.errors import AnalysisError
from sbj_analysis.topics import BallSeries, JointStates

FPS = 25


def pillow_available() -> bool:
    """Return whether Pillow (matplotlib's GIF writer) is importable."""
    try:
        import PIL  # noqa: F401
    except ImportError:
        return False
    return True


def write_animation(path: Path, states: JointStates, ball: BallSeries | None,
                    geometry: dict[str, float], start: float, seconds: float, *,
                    fps: int = FPS) -> Path:
    """Write a GIF of `seconds` from `start` [s], downsampled to `fps` frames per second."""
    if not pillow_available():
        raise AnalysisError('--animate needs Pillow (matplotlib writes GIFs with it); install '
                            'it with `pip install pillow`')
    frames = np.arange(start, min(start + seconds, float(states.t[-1])), 1.0 / fps)
    if frames.size < 2:
        raise AnalysisError('--animate: the joint states cover less than two frames after the '
                            'start; choose a shorter --animate-seconds or another start')
    phi = np.interp(frames, states.t, states.phi)
    z_p = np.interp(frames, states.t, np.nan_to_num(states.z_p))
    l1, z0, c, radius = (geometry[k] for k in ('l1', 'z0', 'c', 'paddle_radius'))
    e_r = np.stack([np.sin(phi), -np.cos(phi)], axis=1)
    normal = np.stack([-np.sin(c * phi), np.cos(c * phi)], axis=1)
    joint = l1 * e_r
    centre = joint + (z0 + z_p)[:, None] * normal
    tangent = np.stack([normal[:, 1], -normal[:, 0]], axis=1)
    ball_xy = None
    if ball is not None and ball.t.size:
        k = np.clip(np.searchsorted(ball.t, frames), 0, ball.t.size - 1)
        ball_xy = np.stack([ball.x[k], ball.y[k]], axis=1)

    fig = Figure(figsize=(4.0, 4.0))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    reach = l1 + z0 + 0.25
    ax.set_xlim(-reach, reach)
    top = 0.3 if ball_xy is None else max(0.3, float(np.nanmax(ball_xy[:, 1])) + 0.1)
    ax.set_ylim(-l1 - 0.3, top)
    ax.set_aspect('equal')
    ax.grid(alpha=0.3)
    (link,) = ax.plot([], [], color='grey', lw=3)
    (axis,) = ax.plot([], [], color='black', lw=2)
    (paddle,) = ax.plot([], [], color='tab:blue', lw=3)
    (ball_dot,) = ax.plot([], [], 'o', color='tab:red', ms=7)
    label = ax.text(0.02, 0.95, '', transform=ax.transAxes, fontsize=8, va='top')

    def draw(n: int) -> tuple[Artist, ...]:
        link.set_data([0.0, joint[n, 0]], [0.0, joint[n, 1]])
        axis.set_data([joint[n, 0], centre[n, 0]], [joint[n, 1], centre[n, 1]])
        ends = centre[n] + np.outer([-radius, radius], tangent[n])
        paddle.set_data(ends[:, 0], ends[:, 1])
        if ball_xy is not None:
            ball_dot.set_data([ball_xy[n, 0]], [ball_xy[n, 1]])
        label.set_text(f't = {frames[n] - start:5.2f} s  phi = {math.degrees(phi[n]):6.2f} deg')
        return link, axis, paddle, ball_dot, label

    animation = FuncAnimation(fig, draw, frames=frames.size, interval=1000.0 / fps, blit=False)
    animation.save(str(path), writer=PillowWriter(fps=fps), dpi=60)
    return path
