"""DIR/plots/*.png from the result arrays alone (the content of DIR/result.npz), so
`gcss plot DIR` can redraw them.

* `axis_error.png` – axis error of the baseline IK and of the optimised joints along the
  path with the threshold `verify.max_axis_error_deg` (log scale when the values span
  decades), and β (Eq. 11) below; with a stiffness schedule, Kj of every joint along the
  path (and its bounds) in a third panel.
* `joints.png` – joint angles along the path, baseline vs optimised, one panel per joint
  (paper Fig. 4), with the joint limits when they are in view.
* `ellipses_top.png` – the path in the stiffness plane (xy for space xy and xyz, x–z for
  xz, y–z for yz) with the stiffness ellipses at ~12 waypoints, baseline and optimised
  side by side, the desired direction as arrows (paper Fig. 3/6). The ellipses are
  drawn like in the recording: normalised at each waypoint so the major half-axis has a
  fixed length (here 45 % of the spacing of the drawn waypoints) and the others are
  proportional to λᵢ/λmax; for space xyz the drawn outline is the ellipsoid's shadow on
  the xy plane. Fill colour: the axis error (green within the threshold, then yellow →
  red, as in the recording).
* `controller.png` (a task with a controller stage) – per joint |q̇| and |q̈| against
  their limits and the held position error between waypoints, over the controller-rate
  samples.

Each plot is drawn in two layers: what the task fixes (the task layer: frame, titles, x
axes, target path), then what the result adds on top of it (curves, ellipses, y axes,
legends). `prepare` draws the task layers from the task alone, so that a process that
calls it while the task is solved has only the result layers left to draw; `figure`
returns a finished figure and `write_plots` writes the PNGs.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from gcss_cli import host

PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2), "xyz": (0, 1)}
N_ELLIPSES = 12
OPT_COLOR = "#1f9e4a"
BASE_COLOR = "#7f7f7f"
DESIRED_COLOR = "#3c8cff"
DPI = 120  # of the PNGs
# a fixed title height: placing titles automatically measures every tick label (half a draw)
STYLE = {"figure.facecolor": "white", "axes.spines.top": False, "axes.spines.right": False, "axes.titley": 1.0}


def _s(arrays, key, default=None):
    if key not in arrays:
        return default
    v = np.asarray(arrays[key])
    return v.item() if v.ndim == 0 else v


def _x_axis(arrays):
    n = len(np.asarray(arrays["position"]))
    if bool(_s(arrays, "timed", False)) and "t" in arrays:
        return np.asarray(arrays["t"], dtype=float), "time [s]"
    return np.arange(n), "waypoint"


def _x_limits(ax, x: np.ndarray) -> None:
    """The x range autoscaling would give the data (5 % margins), set before there is any."""
    lo, hi = float(np.min(x)), float(np.max(x))
    pad = 0.05 * (hi - lo) if hi > lo else 0.5
    ax.set_xlim(lo - pad, hi + pad)


def _title(arrays) -> str:
    parts = [str(_s(arrays, "robot", "")), f"{_s(arrays, 'mode', '')}", f"space {_s(arrays, 'space', '')}",
             f"α={float(_s(arrays, 'alpha', float('nan'))):g}", f"{len(np.asarray(arrays['position']))} waypoints"]
    return ", ".join(p for p in parts if p and p != "space ")


# The two layers of a plot (see the module docstring): `_*_task(plt, arrays, **settings)`
# makes the figure and returns it with its parts, hiding what the result layer draws;
# `_*_result(plt, parts, arrays)` adds the result's artists and returns them in z-order,
# each drawn with draw_artist on the task layer's pixels (matplotlib's blitting).

def _axis_error_task(plt, arrays, scheduled: bool):
    x, xlabel = _x_axis(arrays)
    if scheduled:
        fig, axes = plt.subplots(3, 1, figsize=(9, 8.6), sharex=True, dpi=DPI,
                                 gridspec_kw={"height_ratios": [2, 1, 1.4]})
    else:
        fig, axes = plt.subplots(2, 1, figsize=(9, 6.2), sharex=True, dpi=DPI, gridspec_kw={"height_ratios": [2, 1]})
    ax, axb = axes[0], axes[1]
    _x_limits(ax, x)
    ax.set_title(f"Major-axis error along the path\n{_title(arrays)}", fontsize=11)
    ax.grid(True, which="major", alpha=0.3)
    axb.set_ylabel("β (Eq. 11)")
    axb.grid(True, alpha=0.3)
    alpha = float(_s(arrays, "alpha", float("nan")))
    if np.isfinite(alpha):
        axb.set_title(f"anisotropy β of the stiffness ellipse (wanted λmax/λmin = α = {alpha:g})", fontsize=9)
    if scheduled:
        axk = axes[2]
        axk.set_ylabel("Kj [N·m/rad] (log)")
        axk.set_title("joint stiffness schedule (dotted: bounds)", fontsize=9)
        axk.grid(True, which="major", alpha=0.3)
    axes[-1].set_xlabel(xlabel)
    for a in axes:
        _later(a)
    _margins(fig, left=0.8, right=0.25, bottom=0.6, top=0.75, hspace=0.35)
    return fig, tuple(axes)


def _axis_error_result(plt, parts, arrays) -> list:
    ax, axb = parts[0], parts[1]
    x, _ = _x_axis(arrays)
    thr = float(_s(arrays, "max_axis_error_deg", 0.0))
    opt = np.asarray(arrays["axis_error_deg"], dtype=float)
    base = np.asarray(arrays["baseline_axis_error_deg"], dtype=float) if "baseline_axis_error_deg" in arrays else None
    vals = np.concatenate([opt, base if base is not None else [], [thr] if thr > 0 else []])
    pos = vals[np.isfinite(vals) & (vals > 0)]
    floor = None
    if pos.size and pos.max() / max(pos.min(), 1e-300) > 100:
        floor = max(pos.min(), pos.max() * 1e-9, 1e-9)
        ax.set_yscale("log")
        _few_ticks(ax.yaxis, log=True)
    clip = (lambda v: np.maximum(v, floor)) if floor else (lambda v: v)
    if base is not None:
        ax.plot(x, clip(base), color=BASE_COLOR, lw=1.8, ls="--", label=f"baseline IK (max {np.nanmax(base):.3g}°)")
    ax.plot(x, clip(opt), color=OPT_COLOR, lw=2.2, label=f"optimised (max {np.nanmax(opt):.3g}°)")
    if thr > 0:
        ax.axhline(thr, color="#d62728", lw=1.2, ls=":", label=f"threshold {thr:g}°")
    ax.set_ylabel("axis error [deg]" + (" (log)" if floor else ""))
    top = [ax.legend(loc="best", fontsize=9)]
    if floor:
        top.append(ax.text(0.99, 0.01, f"values below {floor:.1g}° drawn at {floor:.1g}°", transform=ax.transAxes,
                           ha="right", va="bottom", fontsize=7, color="0.4"))
    if "baseline_beta" in arrays:
        axb.plot(x, np.asarray(arrays["baseline_beta"], dtype=float), color=BASE_COLOR, lw=1.8, ls="--",
                 label="baseline IK")
    axb.plot(x, np.asarray(arrays["beta"], dtype=float), color=OPT_COLOR, lw=2.2, label="optimised")
    top.append(axb.legend(loc="best", fontsize=9))
    if len(parts) == 3:
        top.append(_plot_kj_schedule(parts[2], x, np.asarray(arrays["kj_path"], dtype=float), arrays))
    return _on_top(parts, top)


def _scheduled(arrays) -> bool:
    """Whether Kj varies along the path (a stiffness schedule): axis_error.png gets its panel."""
    kj = np.asarray(arrays["kj_path"], dtype=float) if "kj_path" in arrays else None
    return kj is not None and kj.ndim == 2 and float(np.ptp(kj, axis=0).max()) > 0


def _plot_kj_schedule(ax, x, kj: np.ndarray, arrays):
    """Kj [N·m/rad] of every joint along the path, one series per joint, with the bounds; returns the legend."""
    names = [str(n) for n in np.asarray(arrays.get("joint_names", [f"joint {j + 1}" for j in range(kj.shape[1])]))]
    for j in range(kj.shape[1]):
        ax.plot(x, kj[:, j], lw=1.6, label=names[j] if j < len(names) else f"joint {j + 1}")
    bounds = np.asarray(arrays["kj_bounds"], dtype=float) if "kj_bounds" in arrays else None
    if bounds is not None and np.all(np.isfinite(bounds)):
        for v in np.unique(bounds):
            ax.axhline(v, color="0.5", lw=0.8, ls=":")
    ax.set_yscale("log")  # after the bounds, which widen the limits only on a linear axis
    return ax.legend(loc="best", fontsize=8, ncol=min(kj.shape[1], 4))


SPINES = ("left", "bottom")  # the frame lines STYLE keeps


def _later(ax) -> None:
    """A panel's y axis, which follows the data, is left out of its task layer and drawn with
    the result, and so is its frame, which is drawn over the grid and the curves. The y
    axis' tick artists are made now (creating them is a third of drawing an axis)."""
    ax.yaxis.set_visible(False)
    ax.yaxis.get_major_ticks(7)  # MaxNLocator(nbins=4) and LogLocator(numticks=6) place at most 7
    for side in SPINES:
        ax.spines[side].set_visible(False)


def _on_top(panels, top: list) -> list:
    """The result layer's artists of `panels` (left out by `_later`) in z-order: the y axes
    (tick labels and grid), the curves, the frames, then `top` (legends, notes)."""
    return [*(a.yaxis for a in panels), *(line for a in panels for line in a.lines),
            *(a.spines[side] for a in panels for side in SPINES), *top]


def _few_ticks(axis, log: bool = False) -> None:
    """At most ~5 labelled ticks and no minor ones: every tick is a set of artists that costs
    about a millisecond to create and draw."""
    from matplotlib.ticker import LogLocator, MaxNLocator, NullLocator

    axis.set_major_locator(LogLocator(numticks=6) if log else MaxNLocator(nbins=4))
    axis.set_minor_locator(NullLocator())


def _margins(fig, left, right, bottom, top, hspace=0.3, wspace=0.3) -> None:
    """Fixed margins in inches: tight_layout measures every text (more than half of a plot's cost)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h, hspace=hspace,
                        wspace=wspace)


def _joints_task(plt, arrays):
    x, xlabel = _x_axis(arrays)
    names = [str(j) for j in np.asarray(arrays["joint_names"])]
    n = len(names)
    ncols = 2 if n > 4 else 1
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols + 0.6, 1.9 * nrows + 1.0), sharex=True,
                             squeeze=False, dpi=DPI)
    panels = []
    for k in range(nrows * ncols):
        ax = axes[k // ncols][k % ncols]
        if k >= n:
            ax.set_visible(False)
            continue
        _few_ticks(ax.yaxis)
        ax.set_ylabel(f"{names[k]}\n[rad]", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
        if k // ncols == nrows - 1 or k + ncols >= n:
            ax.set_xlabel(xlabel)
            ax.xaxis.set_tick_params(labelbottom=True)
        _later(ax)
        panels.append(ax)
    _few_ticks(axes[0][0].xaxis)  # shared by every panel
    _x_limits(axes[0][0], x)
    fig.suptitle(f"Joint angles along the path: baseline IK vs optimised\n{_title(arrays)}", fontsize=11)
    _margins(fig, left=0.75, right=0.2, bottom=0.55, top=0.75, hspace=0.3, wspace=0.32)
    return fig, tuple(panels)


def _joints_result(plt, panels, arrays) -> list:
    x, _ = _x_axis(arrays)
    q = np.asarray(arrays["q"], dtype=float)
    qb = np.asarray(arrays["baseline_q"], dtype=float) if "baseline_q" in arrays else None
    lower = np.asarray(arrays["lower"], dtype=float) if "lower" in arrays else None
    upper = np.asarray(arrays["upper"], dtype=float) if "upper" in arrays else None
    for k, ax in enumerate(panels):
        if qb is not None:
            ax.plot(x, qb[:, k], color=BASE_COLOR, lw=1.6, ls="--", label="baseline IK")
        ax.plot(x, q[:, k], color=OPT_COLOR, lw=2.0, label="optimised")
        data = np.concatenate([q[:, k], qb[:, k] if qb is not None else []])
        lo, hi = float(np.nanmin(data)), float(np.nanmax(data))
        pad = max(0.1 * (hi - lo), 0.05)
        ax.set_ylim(lo - pad, hi + pad)
        for lim in (lower, upper):
            if lim is not None and k < len(lim) and lo - pad < lim[k] < hi + pad:
                ax.axhline(lim[k], color="#d62728", lw=1.0, ls=":")
    return _on_top(panels, [panels[0].legend(loc="best", fontsize=8)])


def _outline(center2, axes3, half, plane, n=72):
    """Outline in the plane of the ellipsoid {c + A u, |u| ≤ 1}, A = axes · diag(half)."""
    a = axes3 * half[None, :]
    p = a[list(plane), :]
    m = p @ p.T
    w, v = np.linalg.eigh(m)
    w = np.sqrt(np.maximum(w, 0.0))
    t = np.linspace(0, 2 * np.pi, n)
    pts = v @ (w[:, None] * np.vstack([np.cos(t), np.sin(t)]))
    return center2[:, None] + pts


class EllipsesFrame(NamedTuple):
    """What ellipses_top.png takes from the target path alone."""

    plane: tuple[int, int]  # the drawn coordinates (0 x, 1 y, 2 z)
    idx: np.ndarray  # the waypoints whose ellipses are drawn
    scale: float  # drawn major half-axis [m]
    mid: np.ndarray  # centre of every panel [m]
    half_span: np.ndarray  # half width and half height of every panel [m]


def _ellipses_frame(pos: np.ndarray, space: str) -> EllipsesFrame:
    """The frame of ellipses_top.png for target path `pos` (N, 3) [m]."""
    plane = PLANES.get(space, (0, 1))
    n = len(pos)
    idx = np.unique(np.linspace(0, n - 1, min(N_ELLIPSES, n)).round().astype(int))
    p2 = pos[:, plane]
    seg = np.linalg.norm(np.diff(p2, axis=0), axis=1)
    length = float(seg.sum()) if n > 1 else 0.0
    extent = float(np.ptp(p2, axis=0).max()) if n > 1 else 0.0
    scale = 0.45 * max(length, extent, 1e-3) / max(len(idx) - 1, 1) if len(idx) > 1 else 0.05
    scale = min(scale, 0.25 * max(length, extent, 0.2))
    lo = p2.min(axis=0) - 1.9 * scale
    hi = p2.max(axis=0) + 1.9 * scale
    span = hi - lo
    half_span = 0.5 * np.maximum(span, 0.3 * span.max())
    return EllipsesFrame(plane, idx, scale, 0.5 * (lo + hi), half_span)


def _ellipses_task(plt, arrays, n_runs: int):
    from matplotlib.patches import Patch

    pos = np.asarray(arrays["position"], dtype=float)
    desired = np.asarray(arrays["desired_axis"], dtype=float)
    desired = desired / np.maximum(np.linalg.norm(desired, axis=1, keepdims=True), 1e-12)
    space = str(_s(arrays, "space", "xy"))
    thr = float(_s(arrays, "max_axis_error_deg", 0.0))
    frame = _ellipses_frame(pos, space)
    plane, idx, scale, mid, half_span = frame
    labels = "xyz"
    aspect = float(half_span[1] / half_span[0])  # height / width of one panel
    panel_h = 6.0
    panel_w = float(np.clip(panel_h / aspect, 3.6, 8.0))
    fig, axs = plt.subplots(1, n_runs, figsize=(max(panel_w * n_runs + 1.2, 10.0), panel_h + 1.8), sharex=True,
                            sharey=True, squeeze=False, dpi=DPI)
    p2 = pos[:, plane]
    n = len(pos)
    tangent = np.gradient(p2, axis=0) if n > 1 else np.array([[1.0, 0.0]])
    # the desired direction at each drawn waypoint: an arrow beside it (left of the path), not over the ellipse
    arrow_base, arrow_dir = [], []
    for i in idx:
        tg = tangent[min(i, len(tangent) - 1)]
        tg = tg / np.linalg.norm(tg) if np.linalg.norm(tg) > 1e-12 else np.array([1.0, 0.0])
        side = np.array([-tg[1], tg[0]]) * 1.35 * scale
        d2 = desired[i, list(plane)]
        d2 = d2 / np.linalg.norm(d2) * 0.8 * scale if np.linalg.norm(d2) > 1e-9 else np.zeros(2)
        arrow_base.append(p2[i] + side - d2)
        arrow_dir.append(2.0 * d2)
    arrow_base, arrow_dir = np.array(arrow_base), np.array(arrow_dir)
    panels = []
    for ax in axs[0]:
        ax.plot(p2[:, 0], p2[:, 1], color="0.6", lw=1.2, ls="--", zorder=1)
        arrows = ax.quiver(arrow_base[:, 0], arrow_base[:, 1], arrow_dir[:, 0], arrow_dir[:, 1], angles="xy",
                           scale_units="xy", scale=1.0, color=DESIRED_COLOR, units="dots", width=2.4, headwidth=4.0,
                           headlength=5.0, headaxislength=4.5, zorder=4)
        arrows.set_visible(False)  # above the ellipses: drawn with them
        ax.set_xlim(mid[0] - half_span[0], mid[0] + half_span[0])
        ax.set_ylim(mid[1] - half_span[1], mid[1] + half_span[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"{labels[plane[0]]} [m]")
        ax.set_ylabel(f"{labels[plane[1]]} [m]")
        ax.grid(True, alpha=0.3)
        panels.append((ax, arrows))
    perpendicular = str(_s(arrays, "mode", "along")) == "perpendicular"
    desired_label = "motion direction (major axis wanted across)" if perpendicular else "desired direction"
    fig.legend(handles=[
        plt.Line2D([], [], color="0.6", lw=1.2, ls="--", label="target path"),
        Patch(facecolor=(0.16, 0.75, 0.27, 0.6), edgecolor="0.3", label=f"stiffness ellipse, axis error ≤ {thr:g}°"),
        Patch(facecolor=(0.94, 0.78, 0.12, 0.6), edgecolor="0.3", label="… above (yellow → red)"),
        plt.Line2D([], [], color="k", lw=0.8, label="major axis"),
        plt.Line2D([], [], color=DESIRED_COLOR, lw=1.4, marker=">", label=desired_label),
    ], loc="lower center", ncol=3, fontsize=8, framealpha=0.9)
    view = "top view (xy)" if plane == (0, 1) else f"{labels[plane[0]]}–{labels[plane[1]]} plane"
    shadow = ", ellipsoids shown as their shadow on xy" if space == "xyz" else ""
    fig.suptitle(f"Stiffness ellipses along the path, {view}{shadow}\n{_title(arrays)}\n"
                 f"(drawn normalised: major half-axis {scale * 100:.2g} cm, others ∝ λᵢ/λmax)", fontsize=11)
    _margins(fig, left=0.75, right=0.25, bottom=1.2, top=1.3, wspace=0.15)
    return fig, (frame, tuple(panels))


def _ellipse_runs(arrays) -> list[tuple]:
    """(title, centres, axes, stiffness, major axis, axis error) of the drawn runs: baseline,
    optimised, and with an active stiffness the optimised trajectory's total."""
    pos = np.asarray(arrays["position"], dtype=float)
    runs = []
    if "baseline_ellipse_axes" in arrays:
        runs.append(("baseline IK", pos, arrays["baseline_ellipse_axes"], arrays["baseline_ellipse_stiffness"],
                     arrays["baseline_major_axis"], np.asarray(arrays["baseline_axis_error_deg"], dtype=float)))
    ee = np.asarray(arrays.get("ee_position", pos), dtype=float)
    runs.append(("optimised", ee, arrays["ellipse_axes"], arrays["ellipse_stiffness"], arrays["major_axis"],
                 np.asarray(arrays["axis_error_deg"], dtype=float)))
    if "active_total_ellipse_axes" in arrays:  # the total (passive + active) beside the passive one
        axes = np.asarray(arrays["active_total_ellipse_axes"], dtype=float)
        runs.append(("optimised + active (total)", ee, axes, arrays["active_total_ellipse_stiffness"], axes[:, :, 0],
                     np.asarray(arrays["active_total_axis_error_deg"], dtype=float)))
    return runs


def _ellipses_result(plt, parts, arrays) -> list:
    from matplotlib.collections import LineCollection, PolyCollection

    from gcss_cli.output.recording import error_colors

    (plane, idx, scale, _, _), panels = parts
    desired = np.asarray(arrays["desired_axis"], dtype=float)
    thr = float(_s(arrays, "max_axis_error_deg", 0.0))
    drawn = []
    # one collection per kind and panel, not an artist per ellipse: a patch added alone has
    # its limits computed segment by segment, and each artist costs its own draw
    for (ax, arrows), (name, centers, ax3, lam, major, err) in zip(panels, _ellipse_runs(arrays), strict=True):
        ax3 = np.asarray(ax3, dtype=float)
        lam = np.abs(np.asarray(lam, dtype=float))
        cols = error_colors(err, thr) / 255.0
        outlines, axis_lines = [], []
        for i in idx:
            m = ax3.shape[2]
            half = np.zeros(3)
            half[:m] = scale * lam[i] / max(lam[i].max(), 1e-300)
            axes3 = np.zeros((3, 3))
            axes3[:, :m] = ax3[i]
            c2 = centers[i, list(plane)]
            outlines.append(_outline(c2, axes3, half, plane).T)
            mj = np.asarray(major[i], dtype=float)
            mj = mj * (1.0 if mj @ desired[i] >= 0 else -1.0)
            mj2 = mj[list(plane)] * scale
            axis_lines.append([c2 - mj2, c2 + mj2])
        fills = ax.add_collection(PolyCollection(outlines, facecolors=np.c_[cols[idx], np.full(len(idx), 0.6)],
                                                 edgecolors=cols[idx] * 0.75, linewidths=1.6, zorder=2), autolim=False)
        lines = ax.add_collection(LineCollection(axis_lines, colors="k", linewidths=0.8, zorder=3), autolim=False)
        title = ax.set_title(f"{name}\naxis error max {np.nanmax(err):.3g}°, mean {np.nanmean(err):.3g}°",
                             fontsize=10)
        drawn += [fills, lines, arrows, title]
    return drawn


# what the titles and the x axis read
_TITLE_KEYS = ("position", "timed", "t", "robot", "mode", "space", "alpha")
_LAYERS = {  # file name: (task layer, result layer, the keys of the arrays the task layer reads)
    "axis_error.png": (_axis_error_task, _axis_error_result, _TITLE_KEYS),
    "joints.png": (_joints_task, _joints_result, (*_TITLE_KEYS, "joint_names")),
    "ellipses_top.png": (_ellipses_task, _ellipses_result, (*_TITLE_KEYS, "desired_axis", "max_axis_error_deg")),
}


class _TaskLayer(NamedTuple):
    fig: object
    parts: tuple  # what the result layer draws into (the panels, the ellipses' frame)
    drawn_from: dict  # the arrays and settings it was drawn from


_prepared: dict[str, _TaskLayer] = {}  # task layers drawn by `prepare`, by file name


def _layer_settings(scheduled: bool, n_runs: int) -> dict[str, dict]:
    """What each task layer takes besides the task's arrays: whether a stiffness schedule
    gets its panel, how many ellipse panels there are."""
    return {"axis_error.png": {"scheduled": scheduled}, "joints.png": {}, "ellipses_top.png": {"n_runs": n_runs}}


def _settings(name: str, arrays) -> dict:
    """The settings of the task layer of `name` for the result `arrays`."""
    return _layer_settings(_scheduled(arrays), len(_ellipse_runs(arrays)))[name]


def _read_by(name: str, arrays) -> dict:
    """Copies of the arrays the task layer of `name` reads (None for a key `arrays` lacks)."""
    return {k: np.array(arrays[k]) if k in arrays else None for k in _LAYERS[name][2]}


def _draw_task_layer(plt, name: str, arrays, settings: dict) -> _TaskLayer:
    fig, parts = _LAYERS[name][0](plt, arrays, **settings)
    fig.canvas.draw()
    return _TaskLayer(fig, parts, {"settings": settings, "arrays": _read_by(name, arrays)})


def _drawn_from(name: str, layer: _TaskLayer, arrays, settings: dict) -> bool:
    """Whether `layer` was drawn from these settings and, for every key its task layer reads,
    from an array equal to this one (or from none where `arrays` has none)."""
    if layer.drawn_from["settings"] != settings:
        return False
    for key, other in _read_by(name, arrays).items():
        value = layer.drawn_from["arrays"][key]
        if value is None or other is None:
            if value is not other:
                return False
            continue
        numeric = value.dtype.kind in "fc" and other.dtype.kind in "fc"  # NaN marks "not set" there
        if other.shape != value.shape or not np.array_equal(other, value, equal_nan=numeric):
            return False
    return True


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def figure(name: str, arrays: dict):
    """The matplotlib Figure of plot `name` (axis_error.png, joints.png or ellipses_top.png)
    for the result `arrays` (the content of result.npz), drawn on its Agg canvas: its task
    layer (the one `prepare` drew when it is for this task, else a new one), then the
    result layer on top. Close it with `matplotlib.pyplot.close`."""
    plt = _pyplot()
    with plt.rc_context(STYLE):
        settings = _settings(name, arrays)
        layer = _prepared.pop(name, None)
        if layer is None or not _drawn_from(name, layer, arrays, settings):
            if layer is not None:
                plt.close(layer.fig)
            layer = _draw_task_layer(plt, name, arrays, settings)
        for artist in _LAYERS[name][1](plt, layer.parts, arrays):
            artist.set_visible(True)
            layer.fig.draw_artist(artist)
    return layer.fig


def _write(name: str, arrays: dict, path: Path) -> Path:
    import matplotlib.image

    fig = figure(name, arrays)
    # what savefig writes, from the canvas as drawn (zlib level 1: three quarters of the
    # encoding time of the default level 6, for a file 12 % larger)
    matplotlib.image.imsave(path, np.asarray(fig.canvas.buffer_rgba()), format="png", dpi=DPI,
                            pil_kwargs={"compress_level": 1})
    _pyplot().close(fig)
    return path


def prepare(arrays: dict, scheduled: bool = False, n_runs: int = 2) -> None:
    """Draw the task layers of the plots from what is known before the task is solved
    (`arrays` holds the task's keys of result.npz: position, desired_axis, joint_names, t,
    …), for a stiffness schedule or not and with `n_runs` ellipse panels (baseline and
    optimised). A process that calls this while the task is solved then draws only the
    result layers once the result is there; a plot whose task layer was drawn from other
    arrays draws its own. Task layers an earlier call drew and no plot took are closed."""
    plt = _pyplot()
    for layer in _prepared.values():
        plt.close(layer.fig)
    _prepared.clear()
    with plt.rc_context(STYLE):
        for name, setting in _layer_settings(scheduled, n_runs).items():
            _prepared[name] = _draw_task_layer(plt, name, arrays, setting)
    # what only the result layers use, loaded on first use: the parser of the log axes' tick
    # labels (mathtext, a third of the axis error plot's result layer) and the PNG encoder
    from matplotlib import mathtext
    from PIL import PngImagePlugin  # noqa: F401

    mathtext.MathTextParser("agg").parse(r"$\mathdefault{10^{-1}}$", dpi=DPI)


def warm_up() -> None:
    """Import matplotlib with its Agg backend, so that a worker process that calls this early
    draws without importing (`prepare` then loads what the first drawing loads)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot
    from matplotlib.collections import LineCollection, PolyCollection  # noqa: F401
    from matplotlib.patches import Patch  # noqa: F401


def _plot_controller(plt, arrays: dict, path: Path) -> Path:
    """plots/controller.png: per joint |q̇|/limit and |q̈|/limit, and the held position error
    between waypoints against verify's threshold, over the controller-rate samples."""
    from gcss_cli.control.phases import APPROACH

    t = arrays["controller_t"]
    names = [str(j) for j in arrays["joint_names"]]
    phase = arrays["controller_phase"]
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for j, name in enumerate(names):
        ax[0].plot(t, np.abs(arrays["controller_qd"][:, j]) / arrays["controller_velocity_limit"][j], lw=1,
                   label=name)
        ax[1].plot(t, np.abs(arrays["controller_qdd"][:, j]) / arrays["controller_acceleration_limit"][j], lw=1)
    for a in ax[:2]:
        a.axhline(1.0, color="k", ls="--", lw=0.8)
    ax[0].set_ylabel("|q̇| / velocity limit")
    ax[1].set_ylabel("|q̈| / acceleration limit")
    err = np.where(phase != APPROACH, arrays["controller_position_error_m"], np.nan)
    ax[2].plot(t, 1e3 * err, color="C0", lw=1)
    if np.isfinite(arrays.get("controller_max_position_error_m", np.nan)):
        ax[2].axhline(1e3 * float(arrays["controller_max_position_error_m"]), color="r", ls="--", lw=0.8,
                      label="verify.max_position_error_m")
        ax[2].legend(fontsize=8)
    ax[2].set_ylabel("held position error [mm]\n(between waypoints)")
    ax[2].set_xlabel("time [s]")
    if (phase == APPROACH).any():
        end = float(t[phase == APPROACH].max())
        for a in ax:
            a.axvspan(0.0, end, color="0.9", lw=0)
        ax[0].text(0.5 * end, 1.02, "approach from q0", ha="center", va="bottom", fontsize=8)
    ax[0].legend(fontsize=7, ncol=4)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_plots(arrays: dict, folder: Path, parallel: bool = False) -> list[Path]:
    """Write axis_error.png, joints.png and ellipses_top.png into `folder`; return their paths.
    `parallel` draws two of them in forked child processes (where fork exists), for a worker
    that has imported matplotlib already (`warm_up`): the imports are shared, the drawing split."""
    import os

    plt = _pyplot()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    jobs = list(_LAYERS)
    children = []
    if parallel and hasattr(os, "fork"):
        parent = os.getpid()
        for name in jobs[1:]:
            pid = os.fork()
            if pid == 0:  # the child draws one plot and leaves without running the parent's exit handlers
                code = 1
                try:
                    host.end_with_parent(parent)
                    _write(name, arrays, folder / name)
                    code = 0
                except BaseException:  # noqa: BLE001 - a child reports any failure and exits
                    import traceback

                    traceback.print_exc()
                finally:
                    os._exit(code)
            children.append((pid, name))
            layer = _prepared.pop(name, None)  # the child draws into its own copy
            if layer is not None:
                plt.close(layer.fig)
        jobs = jobs[:1]
    for name in jobs:
        _write(name, arrays, folder / name)
    failed = [name for pid, name in children if os.waitpid(pid, 0)[1] != 0]
    if failed:
        raise RuntimeError(f"drawing {', '.join(failed)} failed (see the traceback above)")
    files = [folder / name for name in _LAYERS]
    if "controller_t" in arrays:  # a run with a controller stage
        with plt.rc_context(STYLE):
            files.append(_plot_controller(plt, arrays, folder / "controller.png"))
    return files
