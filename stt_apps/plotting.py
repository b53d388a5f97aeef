"""Figures and videos: paper-style panels of a recorded
:class:`~stt_apps.evaluation.EpisodeResult` and the comparison's plots.

``snapshot_figure`` draws up to 4 panels at the instants that tell the episode
(start, closest approach, arrival, end; :func:`key_instants`) with the
trajectories so far, the tubes (when recorded), obstacles and targets, like the
paper's Fig. 2d / 3d, with a legend and axis labels. ``write_video`` renders the
episode to MP4 (when ffmpeg is available to matplotlib) or GIF (Pillow, always
available), reusing one set of artists for every frame of a 2D episode.
``success_rate_figure`` and ``time_per_step_figure`` draw the comparison with one
fixed colour per method (:func:`method_style`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from stt_env.render import draw_scene_2d, draw_scene_3d, scene_limits, social_color

# --- one colour per method -----------------------------------------------------
# STT is the one red; each baseline has its hue and its "_literal" variant a lighter
# shade of it (hatched bars, dashed lines); the lower bound is grey.
METHOD_COLORS = {
    "stt": "#d62728", "sbc": "#1f77b4", "ra_cbf": "#2ca02c", "wbvc": "#9467bd", "orca": "#ff7f0e",
    "nominal": "#7f7f7f", "ppo": "#8c564b", "random": "#bcbd22",
}
_SPARE_COLORS = ("#e377c2", "#17becf", "#393b79", "#637939")
LITERAL_SUFFIX = "_literal"


def _lighter(color, amount: float = 0.5):
    rgb = np.array(to_rgb(color))
    return tuple(rgb + (1.0 - rgb) * amount)


def method_style(method: str) -> dict:
    """``color``, ``edgecolor``, ``hatch`` and ``linestyle`` of a method in every
    comparison figure; the same method always gets the same style."""
    literal = method.endswith(LITERAL_SUFFIX)
    base = method[: -len(LITERAL_SUFFIX)] if literal else method
    color = METHOD_COLORS.get(base)
    if color is None:  # a method the table does not know: a stable spare colour
        color = _SPARE_COLORS[sum(map(ord, base)) % len(_SPARE_COLORS)]
    if literal:
        return {"color": _lighter(color), "edgecolor": color, "hatch": "///", "linestyle": "--"}
    return {"color": color, "edgecolor": color, "hatch": None, "linestyle": "-"}


def _legend_outside(fig, handles, ncol: int | None = None) -> None:
    """One legend for the figure, to the right of every panel."""
    fig.legend(handles=handles, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8,
               frameon=False, ncol=ncol or 1)


def _method_handles(methods, kind: str, markers=("o",)):
    """Legend entries: bars, or lines with the q-th method's marker ``markers[q % len]``."""
    handles = []
    for q, m in enumerate(methods):
        st = method_style(m)
        if kind == "bar":
            handles.append(Patch(facecolor=st["color"], edgecolor=st["edgecolor"], hatch=st["hatch"],
                                 label=m))
        else:
            handles.append(Line2D([], [], color=st["edgecolor"], ls=st["linestyle"],
                                  marker=markers[q % len(markers)], mfc=st["color"], label=m))
    return handles


ZERO_STUB = 4.0  # percentage points below 0 every bar starts at, so that 0 % shows


def success_rate_figure(rows: list[dict], plan, path: str | Path, metric: str = "success_rate"):
    """Bars of ``metric`` (a rate) per condition and method: one panel per
    (dim, obstacles) row and n column. Every bar that ran starts ``ZERO_STUB``
    below the zero line, so 0 % is a visible stub and a missing bar means not run."""
    by = {(r["method"], r["dim"], r["n"], r.get("obstacles", 0), r["condition"]): r for r in rows}
    obstacles = list(getattr(plan, "obstacles", (0,)))
    panel_rows = [(d, k) for d in plan.dims for k in obstacles]
    methods = [m for m in plan.methods if any(key[0] == m for key in by)]
    nrows, ncols = len(panel_rows), len(plan.ns)
    panel_w = min(7.0, max(3.5, 0.13 * len(methods) * len(plan.conditions)))
    fig = Figure(figsize=(panel_w * ncols, 2.9 * nrows + 0.5), dpi=100)
    FigureCanvasAgg(fig)
    width = 0.84 / max(len(methods), 1)
    x = np.arange(len(plan.conditions))
    for i, (d, k) in enumerate(panel_rows):
        for j, n in enumerate(plan.ns):
            ax = fig.add_subplot(nrows, ncols, i * ncols + j + 1)
            for q, m in enumerate(methods):
                vals = np.array([by.get((m, d, n, k, c), {}).get(metric, np.nan) for c in plan.conditions],
                                float)
                st = method_style(m)
                ran = np.isfinite(vals)
                ax.bar((x + (q - (len(methods) - 1) / 2) * width)[ran], 100 * vals[ran] + ZERO_STUB, width,
                       bottom=-ZERO_STUB, color=st["color"], edgecolor=st["edgecolor"], hatch=st["hatch"],
                       linewidth=0.6)
            ax.axhline(0.0, color="k", lw=0.8)
            # two-line labels ("unknown / dynamics"): long names overlap in narrow panels
            ax.set_xticks(x, [c.replace("_", "\n") for c in plan.conditions], fontsize=8)
            ax.set_ylim(-ZERO_STUB, 104)
            ax.set_yticks([0, 25, 50, 75, 100])
            ax.grid(axis="y", alpha=0.3)
            ax.set_title(f"{d}D, n = {n}, {k} obstacles", fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{metric.replace('_rate', '').replace('_', ' ')} (%)")
    fig.suptitle(f"{getattr(plan, 'scenario', 'random_swap')}: strict TRAS success per cell "
                 "(bars start below 0, so 0 % shows; no bar: not run)", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.4 / (2.9 * nrows + 0.5)))   # room for the title
    _legend_outside(fig, _method_handles(methods, "bar"))
    fig.savefig(path, bbox_inches="tight")
    return fig


def time_per_step_figure(rows: list[dict], plan, path: str | Path):
    """Policy time per step (log scale): over n (log) when the plan has several n,
    bars per method when it has one; one panel per dim, the first obstacle count
    and the nominal condition (or the plan's first)."""
    by = {(r["method"], r["dim"], r["n"], r.get("obstacles", 0), r["condition"]): r for r in rows}
    cond = "nominal" if "nominal" in plan.conditions else plan.conditions[0]
    k = list(getattr(plan, "obstacles", (0,)))[0]
    methods = [m for m in plan.methods if any(key[0] == m for key in by)]
    fig = Figure(figsize=(4.6 * len(plan.dims) + 1.0, 3.8), dpi=100)
    FigureCanvasAgg(fig)
    for i, d in enumerate(plan.dims):
        ax = fig.add_subplot(1, len(plan.dims), i + 1)
        ms = {m: np.array([(by.get((m, d, n, k, cond)) or {}).get("act_ms_mean") or np.nan
                           for n in plan.ns], float) for m in methods}
        if len(plan.ns) > 1:
            for m in methods:
                st = method_style(m)
                ax.plot(plan.ns, ms[m], marker="o", color=st["edgecolor"], ls=st["linestyle"],
                        mfc=st["color"])
            ax.set_xscale("log")
            ax.set_xticks(plan.ns, [str(n) for n in plan.ns])
            ax.minorticks_off()
            ax.set_xlabel("agents n (log scale)")
            ax.set_yscale("log")
            ax.set_ylabel("policy time per step, all agents (ms)")
        else:
            ys = np.arange(len(methods))[::-1]
            for y, m in zip(ys, methods):
                st = method_style(m)
                if np.isfinite(ms[m][0]):
                    ax.barh(y, ms[m][0], color=st["color"], edgecolor=st["edgecolor"], hatch=st["hatch"])
            ax.set_yticks(ys, methods, fontsize=8)
            ax.set_xscale("log")
            ax.set_xlabel(f"policy time per step, all agents (ms), n = {plan.ns[0]}")
        ax.grid(True, which="major", alpha=0.3)
        ax.set_title(f"{d}D, {cond}, {k} obstacles", fontsize=9)
    fig.tight_layout()
    if len(plan.ns) > 1:
        _legend_outside(fig, _method_handles(methods, "line"))
    fig.savefig(path, bbox_inches="tight")
    return fig


# --- episodes --------------------------------------------------------------------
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


def _label_axes(ax, dim: int) -> None:
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    if dim == 3:
        ax.set_zlabel("z (m)", fontsize=8)
        ax.set_box_aspect(None, zoom=0.85)  # room for the z label inside the panel
    ax.tick_params(labelsize=7)


def _draw(ax, result, step: int, limits) -> None:
    snap = _scene_at(result, step)
    dim = result.positions.shape[-1]
    (draw_scene_3d if dim == 3 else draw_scene_2d)(ax, snap, limits)
    colors = social_color(snap["social"])
    traj = result.positions[: step + 1]
    for k in range(traj.shape[1]):
        ax.plot(*traj[:, k].T, color=colors[k], lw=1.0)
    ax.set_title(f"t = {snap['t']:.1f} s", fontsize=10)
    _label_axes(ax, dim)


def scene_legend_handles(result) -> list:
    """Proxy artists for the scene's elements (as :mod:`stt_env.render` draws them)."""
    social = np.asarray(result.snapshot0["social"], float)
    lo, hi = float(social.min()), float(social.max())
    handles = [Line2D([], [], marker="o", ls="", mfc=social_color(lo), mec="k", ms=7,
                      label=f"robot, social index {lo:.2g}" + (" (egoistic)" if hi > lo else ""))]
    if hi > lo:
        handles.append(Line2D([], [], marker="o", ls="", mfc=social_color(hi), mec="k", ms=7,
                              label=f"robot, social index {hi:.2g} (altruistic)"))
    handles.append(Line2D([], [], color=social_color(lo), lw=1.0, label="trajectory so far"))
    if result.positions.shape[-1] == 2:
        handles.append(Line2D([], [], marker="o", ls="", mfc="none", mec=social_color(lo), ms=10,
                              markeredgewidth=1.0, label="target ball (dashed)"))
    else:
        handles.append(Line2D([], [], marker="x", ls="", color=social_color(lo), label="target"))
    if result.tube_centres is not None:
        handles.append(Patch(facecolor=social_color(lo), alpha=0.25, label="STT tube"))
    if len(result.snapshot0["obstacle_radius"]):
        handles.append(Patch(facecolor="0.45", edgecolor="0.2", label="obstacle"))
    return handles


def _surface_gaps(a, ra, b, rb, cutoff: float, unique: bool) -> float:
    """Smallest surface gap between balls of ``a`` and ``b`` closer than ``cutoff``
    (centre distance); ``inf`` when none are."""
    from stt_env.spatial import pairs_within

    if not len(a) or not len(b):
        return np.inf
    rows, idx, dist = pairs_within(np.ascontiguousarray(a), np.ascontiguousarray(b), cutoff, unique=unique)
    return float((dist - ra[rows] - rb[idx]).min()) if idx.size else np.inf


def key_instants(result, count: int = 4) -> list[tuple[int, str]]:
    """``(step, label)`` of the instants that tell an episode: the start, the
    closest approach (smallest body-body or body-obstacle gap), the arrival (the
    last agent entering its target for good) and the end; events that fall on
    the same panel are shown once, and evenly spaced instants fill up to
    ``count`` panels."""
    last = result.positions.shape[0] - 1
    picks = {0: "start"}
    snap = result.snapshot0
    rho = np.asarray(snap["body_radius"], float)
    orad = np.asarray(snap["obstacle_radius"], float)
    cutoff = 2.0 * float(rho.max()) + 1.0
    stride = max(1, last // 400)
    best, best_step = np.inf, None
    for step in range(stride, last + 1, stride):
        p = result.positions[step]
        gap = min(_surface_gaps(p, rho, p, rho, cutoff, True),
                  _surface_gaps(p, rho, result.obstacle_positions[step], orad,
                                cutoff + (float(orad.max()) if orad.size else 0.0), False))
        if gap < best:
            best, best_step = gap, step
    reach = np.asarray(result.summary.get("reach_time", []), float)
    arrival = None
    if reach.size and np.isfinite(reach).all():
        arrival = int(np.searchsorted(result.times, reach.max() - 1e-9))
    events = [(best_step, f"closest approach, gap {best:.2f} m" if best_step is not None else ""),
              (arrival, "all arrived"), (last, "end")]
    min_apart = max(1, int(0.04 * last))
    for step, label in events:
        if step is None or any(abs(step - s) < min_apart for s in picks):
            continue
        picks[min(step, last)] = label
    for frac in np.linspace(0, 1, count + 2)[1:-1]:  # fill the widest gaps
        if len(picks) >= count:
            break
        steps = sorted(picks)
        widest = int(np.argmax(np.diff(steps))) if len(steps) > 1 else 0
        if len(steps) > 1 and steps[widest + 1] - steps[widest] >= 2 * min_apart:
            picks[(steps[widest] + steps[widest + 1]) // 2] = ""
    return sorted(picks.items())[:count]


def default_instants(result, count: int = 4) -> list[int]:
    """The steps of :func:`key_instants`."""
    return [step for step, _ in key_instants(result, count)]


def snapshot_figure(result, path: str | Path | None = None, instants: list[int] | None = None):
    """Paper-style panels at ``instants`` (steps; default :func:`key_instants`),
    with axis labels and a legend below the panels."""
    labelled = key_instants(result) if instants is None else [(int(s), "") for s in instants]
    dim = result.positions.shape[-1]
    fig = Figure(figsize=(4.0 * len(labelled), 4.8), dpi=100)
    FigureCanvasAgg(fig)
    lim = _limits(result)
    for i, (step, label) in enumerate(labelled):
        ax = fig.add_subplot(1, len(labelled), i + 1, projection="3d" if dim == 3 else None)
        _draw(ax, result, step, lim)
        if label:
            ax.set_title(f"t = {result.times[step]:.1f} s: {label}", fontsize=9)
    fig.suptitle(f"{result.scenario} — {result.policy} (seed {result.seed})", fontsize=11)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    handles = scene_legend_handles(result)
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    if path is not None:
        fig.savefig(path)
    return fig


def _ffmpeg_exe() -> str | None:
    """ffmpeg on the PATH (or matplotlib's ``animation.ffmpeg_path``), else the
    binary shipped by the optional imageio-ffmpeg wheel (the ``video`` extra)."""
    import shutil

    import matplotlib

    exe = shutil.which(matplotlib.rcParams["animation.ffmpeg_path"])
    if exe:
        return exe
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    return imageio_ffmpeg.get_ffmpeg_exe()


class _Frames2D:
    """The moving artists of a 2D episode (what :func:`stt_env.render.draw_scene_2d`
    draws, plus the trajectories), drawn over a background rendered once: each
    frame restores the background and draws only these (blitting). Redrawing the
    whole axes for every frame cost about 0.1-0.3 s a frame."""

    def __init__(self, fig, ax, result, limits):
        self.result, self.fig, self.ax = result, fig, ax
        snap = _scene_at(result, 0)
        draw_scene_2d(ax, {**snap, "obstacle_pos": np.zeros((0, 2)), "overlays": {},
                           "pos": np.zeros((0, 2))}, limits)  # static: targets, walls, limits
        _label_axes(ax, 2)
        colors = social_color(snap["social"])
        moving = [Circle(o, r, fc="0.45", ec="0.2")
                  for o, r in zip(snap["obstacle_pos"], snap["obstacle_radius"])]
        self.obstacles = moving[:]
        self.tubes = []
        if result.tube_centres is not None:
            self.tubes = [Circle(c, r, fc=col, ec=col, alpha=0.18, lw=1.0)
                          for c, r, col in zip(result.tube_centres[0], result.tube_radii[0], colors)]
        self.bodies = [Circle(p, r, fc=col, ec="k", lw=0.6)
                       for p, r, col in zip(snap["pos"], snap["body_radius"], colors)]
        for patch in self.obstacles + self.tubes + self.bodies:
            ax.add_patch(patch)
        self.trails = [ax.plot([], [], color=col, lw=1.0)[0] for col in colors]
        self.title = ax.set_title("t = 0.0 s", fontsize=10)
        # draw order as draw_scene_2d: obstacles, tubes, trajectories, bodies, then the time
        self.artists = self.obstacles + self.tubes + self.trails + self.bodies + [self.title]
        for a in self.artists:
            a.set_animated(True)
        fig.canvas.draw()
        self.background = fig.canvas.copy_from_bbox(fig.bbox)

    def frame(self, step: int) -> np.ndarray:
        res = self.result
        for patch, o in zip(self.obstacles, res.obstacle_positions[step]):
            patch.set_center(o)
        if self.tubes:
            k = min(step, res.tube_centres.shape[0] - 1)
            for patch, c, r in zip(self.tubes, res.tube_centres[k], res.tube_radii[k]):
                patch.set_center(c)
                patch.set_radius(r)
        for k, (line, body) in enumerate(zip(self.trails, self.bodies)):
            line.set_data(res.positions[: step + 1, k, 0], res.positions[: step + 1, k, 1])
            body.set_center(res.positions[step, k])
        self.title.set_text(f"t = {res.times[step]:.1f} s")
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        for a in self.artists:
            self.ax.draw_artist(a)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _episode_frames(result, steps, size_px: int = 400):
    """RGB frames ``(size_px, size_px, 3)`` of the episode at ``steps``."""
    dim = result.positions.shape[-1]
    fig = Figure(figsize=(size_px / 80, size_px / 80), dpi=80)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111, projection="3d" if dim == 3 else None)
    lim = _limits(result)
    if dim == 2:
        fig.subplots_adjust(left=0.16, right=0.96, bottom=0.12, top=0.92)
        scene = _Frames2D(fig, ax, result, lim)
        for step in steps:
            yield scene.frame(step)
        return
    for step in steps:  # 3D: the projection changes the whole axes; redraw it
        ax.clear()
        _draw(ax, result, step, lim)
        fig.canvas.draw()
        yield np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def _write_mp4(frames, path: Path, fps: int, exe: str) -> None:
    import subprocess

    proc = None
    try:
        for frame in frames:
            if proc is None:
                h, w = frame.shape[:2]
                proc = subprocess.Popen(
                    [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                     "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-an", "-vcodec", "h264",
                     "-pix_fmt", "yuv420p", str(path)], stdin=subprocess.PIPE, stderr=subprocess.PIPE)
            proc.stdin.write(frame.tobytes())
    finally:
        if proc is not None:
            _, err = proc.communicate()
            if proc.returncode:
                raise RuntimeError(f"ffmpeg could not write {path}: {err.decode(errors='replace')[-300:]}")


def _write_gif(frames, path: Path, fps: int) -> None:
    from PIL import Image

    images = [Image.fromarray(f).quantize(colors=128) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)


def write_video(result, path: str | Path, fps: int = 20, every: int | None = None,
                max_frames: int = 150) -> Path:
    """Render the episode to ``path``; the suffix picks MP4 (needs ffmpeg) or GIF.

    About ``fps`` frames per simulated second (real time), at most ``max_frames``
    (longer episodes play faster). Falls back to GIF when MP4 is asked for and
    ffmpeg is missing; returns the path actually written."""
    path = Path(path)
    dt = result.dt
    if every is None:  # about `fps` frames per simulated second, at most max_frames
        every = max(1, int(round(1.0 / (fps * dt))), int(np.ceil(result.positions.shape[0] / max_frames)))
    steps = list(range(0, result.positions.shape[0], every))
    exe = _ffmpeg_exe() if path.suffix == ".mp4" else None
    if path.suffix == ".mp4" and exe is None:
        path = path.with_suffix(".gif")
    if path.suffix == ".mp4":
        _write_mp4(_episode_frames(result, steps), path, fps, exe)
    else:
        _write_gif(_episode_frames(result, steps), path, fps)
    return path


TIGHTNESS_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
TIGHTNESS_METRICS = (("success_rate", "strict success"), ("collision_free_rate", "collision-free"),
                     ("late_rate", "late (some agent)"))


def tightness_figure(rows: list[dict], plan, path: str | Path):
    """Rates against the tightness k = t_c / t_opt(A): one column per (dim,
    condition), one row per metric of ``TIGHTNESS_METRICS``, one line per method;
    the dotted vertical line is STT's feasibility boundary (the median k from
    which ``policies.stt.feasibility`` accepts the cell's tasks)."""
    cols = [(d, c) for d in plan.dims for c in plan.conditions]
    methods = [m for m in plan.methods if any(r["method"] == m for r in rows)]
    fig = Figure(figsize=(3.6 * len(cols), 2.6 * len(TIGHTNESS_METRICS) + 0.6), dpi=100)
    FigureCanvasAgg(fig)
    for j, (d, c) in enumerate(cols):
        cell = [r for r in rows if r["dim"] == d and r["condition"] == c and r["tightness"] is not None]
        bound = [r["stt_tightness_min"] for r in cell if np.isfinite(r["stt_tightness_min"])]
        for i, (metric, label) in enumerate(TIGHTNESS_METRICS):
            ax = fig.add_subplot(len(TIGHTNESS_METRICS), len(cols), i * len(cols) + j + 1)
            for q, m in enumerate(methods):
                pts = sorted((r["tightness"], r[metric]) for r in cell if r["method"] == m)
                if not pts:
                    continue
                k, v = np.array(pts, float).T
                st = method_style(m)
                # methods with equal rates would hide each other: each is dodged a little
                # along k (log axis) and has its own marker
                dodge = 1.0 + 0.025 * (q - (len(methods) - 1) / 2)
                ax.plot(k * dodge, 100 * v, color=st["edgecolor"], ls=st["linestyle"],
                        marker=TIGHTNESS_MARKERS[q % len(TIGHTNESS_MARKERS)], ms=4.5, mfc=st["color"],
                        lw=1.6 if m == "stt" else 1.0, zorder=3 if m == "stt" else 2, alpha=0.9)
            if bound:
                ax.axvline(float(np.median(bound)), color=method_style("stt")["edgecolor"], ls=":", lw=1.2)
            ax.set_xscale("log")
            ticks = sorted({r["tightness"] for r in cell})
            ax.set_xticks(ticks, [f"{t:g}" for t in ticks], fontsize=7)
            ax.minorticks_off()
            ax.set_ylim(-4, 104)
            ax.set_yticks([0, 50, 100])
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(f"{d}D, {c.replace('_', ' ')}", fontsize=9)
            if i == len(TIGHTNESS_METRICS) - 1:
                ax.set_xlabel("k = t_c / t_opt(A)", fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{label} (%)", fontsize=8)
    n = ", ".join(str(x) for x in plan.ns)
    fig.suptitle(f"{getattr(plan, 'scenario', 'random_swap')}, n = {n}: rates against the\nprescribed "
                 "time's tightness (dotted: STT's feasibility boundary)", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.6 / (2.6 * len(TIGHTNESS_METRICS) + 0.6)))
    handles = _method_handles(methods, "line", TIGHTNESS_MARKERS)
    handles.append(Line2D([], [], color=method_style("stt")["edgecolor"], ls=":", label="STT feasible from"))
    _legend_outside(fig, handles)
    fig.savefig(path, bbox_inches="tight")
    return fig


def social_share_figure(columns: dict, plan, path: str | Path, bins: int = 8):
    """Measured lateral share against phi, one panel per method: every encounter a
    faint dot, the binned mean a line, the paper's phi the diagonal and the
    method's stated rule grey crosses (``columns``: per method the arrays of
    ``compare._encounter_columns``)."""
    methods = list(columns)
    ncols = min(4, max(len(methods), 1))
    nrows = -(-max(len(methods), 1) // ncols)
    fig = Figure(figsize=(3.2 * ncols, 3.5 * nrows + 0.6), dpi=100)
    FigureCanvasAgg(fig)
    edges = np.linspace(0.0, 1.0, bins + 1)
    for q, m in enumerate(methods):
        c = columns[m]
        ax = fig.add_subplot(nrows, ncols, q + 1)
        phi = c["s_k"] / (c["s_k"] + c["s_l"])
        ok = np.isfinite(c["lateral"])
        st = method_style(m)
        ax.plot([0, 1], [0, 1], color="k", ls=":", lw=0.8)
        if np.isfinite(c["rule"]).any():
            ax.plot(phi, c["rule"], "x", color="0.55", ms=3, alpha=0.5, zorder=1)
        ax.plot(phi[ok], c["lateral"][ok], "o", color=st["color"], ms=2.5, alpha=0.45, mew=0, zorder=2)
        which = np.clip(np.digitize(phi[ok], edges) - 1, 0, bins - 1)
        centres, means = [], []
        for b in range(bins):
            sel = which == b
            if sel.sum() >= 5:
                centres.append(0.5 * (edges[b] + edges[b + 1]))
                means.append(float(np.mean(c["lateral"][ok][sel])))
        ax.plot(centres, means, marker="o", color=st["edgecolor"], ls=st["linestyle"], ms=4, lw=1.6, zorder=3)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_title(f"{m} ({int(ok.sum())} encounters)", fontsize=9)
        ax.set_xlabel("phi_kl = s_k / (s_k + s_l)", fontsize=8)
        if q % ncols == 0:
            ax.set_ylabel("k's share of the lateral offsets", fontsize=8)
    fig.suptitle(f"{getattr(plan, 'scenario', 'random_swap')}: who gives way, measured on the bodies\n"
                 "(dots: encounters; line: binned mean; dotted: phi; grey x: the method's stated rule)",
                 fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.7 / (3.5 * nrows + 0.6)), h_pad=1.5)
    fig.savefig(path, bbox_inches="tight")
    return fig
