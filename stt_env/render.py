"""Rendering of env snapshots with matplotlib (headless-safe: Agg canvas, no pyplot
unless ``"human"`` mode finds an interactive backend).

The renderer reads :meth:`NavEnv.snapshot` dicts only; it never touches the
world or steps physics. Agents are coloured by social index (egoistic yellow
to altruistic blue, as in the paper's figures), targets are dashed circles,
obstacles grey, and caller overlays (STT tubes) translucent circles/spheres.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LinearSegmentedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Circle

SOCIAL_CMAP = LinearSegmentedColormap.from_list("social", ["#f2b705", "#1f5fbf"])


def social_color(s):
    """Colour of a social index in (0, 1): yellow = egoistic, blue = altruistic."""
    return SOCIAL_CMAP(np.clip(s, 0.0, 1.0))


def scene_limits(snap: dict, margin: float = 1.0) -> np.ndarray:
    """Axis box ``(2, dim)`` that holds starts, targets, bounds and current bodies."""
    if snap.get("bounds") is not None:
        return np.asarray(snap["bounds"], float)
    pts = np.vstack([snap["start"], snap["target"], snap["pos"]])
    pad = margin + float(np.max(snap["target_radius"]))
    return np.stack([pts.min(axis=0) - pad, pts.max(axis=0) + pad])


def draw_scene_2d(ax, snap: dict, limits: np.ndarray | None = None) -> None:
    """Draw one 2D instant on a matplotlib axis."""
    lim = scene_limits(snap) if limits is None else limits
    ax.set_xlim(lim[0, 0], lim[1, 0])
    ax.set_ylim(lim[0, 1], lim[1, 1])
    ax.set_aspect("equal")
    colors = social_color(snap["social"])
    for c, r, col in zip(snap["target"], snap["target_radius"], colors):
        ax.add_patch(Circle(c, r, fill=False, ls="--", ec=col, lw=1.0))
    for o, r in zip(snap["obstacle_pos"], snap["obstacle_radius"]):
        ax.add_patch(Circle(o, r, fc="0.45", ec="0.2"))
    for ov in snap["overlays"].values():
        for k, (c, r) in enumerate(zip(ov["centres"], ov["radii"])):
            col = ov["color"] if ov["color"] is not None else colors[k % len(colors)]
            ax.add_patch(Circle(c, r, fc=col, ec=col, alpha=0.18, lw=1.0))
    for p, r, col in zip(snap["pos"], snap["body_radius"], colors):
        ax.add_patch(Circle(p, r, fc=col, ec="k", lw=0.6))
    if snap.get("bounds") is not None:
        (x0, y0), (x1, y1) = snap["bounds"]
        ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], "k-", lw=1.5)


def _sphere(ax, c, r, **kw):
    u, v = np.mgrid[0 : 2 * np.pi : 12j, 0 : np.pi : 7j]
    ax.plot_wireframe(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v),
                      c[2] + r * np.cos(v), **kw)


def draw_scene_3d(ax, snap: dict, limits: np.ndarray | None = None) -> None:
    """Draw one 3D instant on a matplotlib 3D axis."""
    lim = scene_limits(snap) if limits is None else limits
    ax.set_xlim(lim[0, 0], lim[1, 0])
    ax.set_ylim(lim[0, 1], lim[1, 1])
    ax.set_zlim(lim[0, 2], lim[1, 2])
    colors = social_color(snap["social"])
    tgt = snap["target"]
    ax.scatter(tgt[:, 0], tgt[:, 1], tgt[:, 2], marker="x", c=colors, s=30)
    for o, r in zip(snap["obstacle_pos"], snap["obstacle_radius"]):
        _sphere(ax, o, r, color="0.4", lw=0.5)
    for ov in snap["overlays"].values():
        for k, (c, r) in enumerate(zip(ov["centres"], ov["radii"])):
            col = ov["color"] if ov["color"] is not None else colors[k % len(colors)]
            _sphere(ax, c, r, color=col, lw=0.4, alpha=0.5)
    p = snap["pos"]
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=colors, s=40, edgecolors="k", depthshade=False)


def new_figure(dim: int, size_px=(480, 480), dpi: int = 80):
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(111, projection="3d" if dim == 3 else None)
    return fig, canvas, ax


class Renderer:
    """Draws snapshots to an RGB array, or to a window in ``"human"`` mode."""

    def __init__(self, mode: str, size_px, task):
        self.mode = mode
        self.dim = task.dim
        self.fig, self.canvas, self.ax = new_figure(self.dim, size_px)
        self._window = None
        if mode == "human":
            import matplotlib

            if matplotlib.get_backend().lower() in ("agg", "pdf", "svg", "ps", "cairo", "template"):
                self._window = None  # headless: nothing to show, stay silent
            else:
                import matplotlib.pyplot as plt

                self._window = plt.figure()
                self._plt = plt

    def _draw(self, snap: dict, ax) -> None:
        ax.clear()
        (draw_scene_3d if self.dim == 3 else draw_scene_2d)(ax, snap)
        ax.set_title(f"t = {snap['t']:.2f} s", fontsize=9)

    def draw(self, snap: dict):
        if self.mode == "rgb_array":
            self._draw(snap, self.ax)
            self.canvas.draw()
            return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
        if self._window is not None:
            self._window.clf()
            ax = self._window.add_subplot(111, projection="3d" if self.dim == 3 else None)
            self._draw(snap, ax)
            self._plt.pause(0.001)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._plt.close(self._window)
            self._window = None
