"""Paper-style figures and videos from a recorded :class:`~stt_apps.evaluation.EpisodeResult`.

``snapshot_figure`` draws up to 4 panels at chosen instants with the
trajectories so far, the tubes (when recorded), obstacles and targets, like
the paper's Fig. 2d / 3d. ``write_video`` renders every k-th step to MP4 (when
ffmpeg is available to matplotlib) or GIF (Pillow, always available).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from stt_env.render import draw_scene_2d, draw_scene_3d, scene_limits, social_color


def _scene_at(result, step: int) -> dict:
    snap = dict(result.snapshot0)
    snap["t"] = float(result.times[step])
    snap["pos"] = result.positions[step]
    snap["obstacle_pos"] = result.obstacle_positions[step]
    snap["overlays"] = {}
    if result.tube_centres is not None:
        k = min(step, result.tube_centres.shape[0] - 1)
        snap["overlays"]["tubes"] = {"centres": result.tube_centres[k],
                                     "radii": result.tube_radii[k], "color": None}
    return snap


def _limits(result) -> np.ndarray:
    snap = dict(result.snapshot0)
    snap["pos"] = result.positions.reshape(-1, result.positions.shape[-1])
    return scene_limits(snap)


def _draw(ax, result, step: int, limits) -> None:
    snap = _scene_at(result, step)
    dim = result.positions.shape[-1]
    (draw_scene_3d if dim == 3 else draw_scene_2d)(ax, snap, limits)
    colors = social_color(snap["social"])
    traj = result.positions[: step + 1]
    for k in range(traj.shape[1]):
        ax.plot(*traj[:, k].T, color=colors[k], lw=1.0)
    ax.set_title(f"t = {snap['t']:.1f} s", fontsize=10)


def default_instants(result, count: int = 4) -> list[int]:
    """Steps at evenly spaced times from start to end of the episode."""
    last = result.positions.shape[0] - 1
    return sorted({int(round(x)) for x in np.linspace(0, last, count)})


def snapshot_figure(result, path: str | Path | None = None, instants: list[int] | None = None):
    """Paper-style panels at ``instants`` (steps; default 4 evenly spaced)."""
    steps = default_instants(result) if instants is None else list(instants)
    dim = result.positions.shape[-1]
    fig = Figure(figsize=(4.0 * len(steps), 4.2), dpi=100)
    FigureCanvasAgg(fig)
    lim = _limits(result)
    for i, step in enumerate(steps):
        ax = fig.add_subplot(1, len(steps), i + 1, projection="3d" if dim == 3 else None)
        _draw(ax, result, step, lim)
    fig.suptitle(f"{result.scenario} — {result.policy}", fontsize=11)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path)
    return fig


def _ffmpeg_available() -> bool:
    """ffmpeg on the PATH, or the binary shipped by the optional imageio-ffmpeg wheel."""
    import matplotlib
    from matplotlib import animation

    if animation.FFMpegWriter.isAvailable():
        return True
    try:
        import imageio_ffmpeg
    except ImportError:
        return False
    matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    return animation.FFMpegWriter.isAvailable()


def write_video(result, path: str | Path, fps: int = 20, every: int | None = None,
                max_frames: int = 150) -> Path:
    """Render the episode to ``path``; the suffix picks MP4 (needs ffmpeg) or GIF.

    Falls back to GIF when MP4 is asked for and ffmpeg is missing; returns the
    path actually written."""
    from matplotlib import animation

    path = Path(path)
    dt = result.dt
    if every is None:  # about `fps` frames per simulated second, at most max_frames
        every = max(1, int(round(1.0 / (fps * dt))), int(np.ceil(result.positions.shape[0] / max_frames)))
    frames = list(range(0, result.positions.shape[0], every))
    if path.suffix == ".mp4" and not _ffmpeg_available():
        path = path.with_suffix(".gif")
    writer = animation.FFMpegWriter(fps=fps) if path.suffix == ".mp4" else animation.PillowWriter(fps=fps)
    dim = result.positions.shape[-1]
    fig = Figure(figsize=(5, 5), dpi=80)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111, projection="3d" if dim == 3 else None)
    lim = _limits(result)
    with writer.saving(fig, str(path), dpi=80):
        for step in frames:
            ax.clear()
            _draw(ax, result, step, lim)
            writer.grab_frame()
    return path
