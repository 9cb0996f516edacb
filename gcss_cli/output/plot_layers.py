"""The layers of each plot of DIR/plots (see `output.plots`): the task layer, drawn from what
the task fixes, and the result layer, drawn on top of it from the result's arrays.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

DPI = 120  # of the PNGs
PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2), "xyz": (0, 1)}
N_ELLIPSES = 12
OPT_COLOR = "#1f9e4a"
BASE_COLOR = "#7f7f7f"
DESIRED_COLOR = "#3c8cff"


def _s(arrays: dict[str, Any], key: str, default: Any = None) -> Any:
    """A 0-d array of `arrays` as its Python value (other arrays as they are), `default` when absent."""
    if key not in arrays:
        return default
    v = np.asarray(arrays[key])
    return v.item() if v.ndim == 0 else v


def _x_axis(arrays: dict[str, Any]) -> tuple[np.ndarray, str]:
    """The plots' x values and label: time [s] for a timed path, else the waypoint index."""
    n = len(np.asarray(arrays["position"]))
    if bool(_s(arrays, "timed", False)) and "t" in arrays:
        return np.asarray(arrays["t"], dtype=float), "time [s]"
    return np.arange(n), "waypoint"


def _x_limits(ax: Any, x: np.ndarray) -> None:
    """The x range autoscaling would give the data (5 % margins), set before there is any."""
    lo, hi = float(np.min(x)), float(np.max(x))
    pad = 0.05 * (hi - lo) if hi > lo else 0.5
    ax.set_xlim(lo - pad, hi + pad)


def _title(arrays: dict[str, Any]) -> str:
    """A plot's title: robot, mode, space, α and the number of waypoints."""
    parts = [str(_s(arrays, "robot", "")), f"{_s(arrays, 'mode', '')}", f"space {_s(arrays, 'space', '')}",
             f"α={float(_s(arrays, 'alpha', float('nan'))):g}", f"{len(np.asarray(arrays['position']))} waypoints"]
    return ", ".join(p for p in parts if p and p != "space ")



# The two layers of a plot (see the module docstring): `_*_task(plt, arrays, **settings)`
# makes the figure and returns it with its parts, hiding what the result layer draws;
# `_*_result(plt, parts, arrays)` adds the result's artists and returns them in z-order,
# each drawn with draw_artist on the task layer's pixels (matplotlib's blitting).

def axis_error_task(plt: Any, arrays: dict[str, Any], scheduled: bool) -> tuple[Any, tuple[Any, ...]]:
    """axis_error.png's task layer: the axis error and β panels (and the Kj panel for a schedule)."""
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


def axis_error_result(plt: Any, parts: Any, arrays: dict[str, Any]) -> list[Any]:
    """axis_error.png's result layer: both runs' axis error and β, the threshold, the schedule."""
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
    def clip(v: np.ndarray) -> np.ndarray:
        return np.maximum(v, floor) if floor else v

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


def scheduled_kj(arrays: dict[str, Any]) -> bool:
    """Whether Kj varies along the path (a stiffness schedule): axis_error.png gets its panel."""
    kj = np.asarray(arrays["kj_path"], dtype=float) if "kj_path" in arrays else None
    return kj is not None and kj.ndim == 2 and float(np.ptp(kj, axis=0).max()) > 0


def _plot_kj_schedule(ax: Any, x: np.ndarray, kj: np.ndarray, arrays: dict[str, Any]) -> list[Any]:
    """Kj [N·m/rad] of every joint along the path, one series per joint, with the bounds; returns the legend."""
    names = [str(n) for n in np.asarray(arrays.get("joint_names", [f"joint {j + 1}" for j in range(kj.shape[1])]))]
    for j in range(kj.shape[1]):
        ax.plot(x, kj[:, j], lw=1.6, label=names[j] if j < len(names) else f"joint {j + 1}")
    bounds = np.asarray(arrays["kj_bounds"], dtype=float) if "kj_bounds" in arrays else None
    if bounds is not None and np.all(np.isfinite(bounds)):
        for v in np.unique(bounds):
            ax.axhline(v, color="0.5", lw=0.8, ls=":")
    ax.set_yscale("log")  # after the bounds, which widen the limits only on a linear axis
    legend: list[Any] = ax.legend(loc="best", fontsize=8, ncol=min(kj.shape[1], 4))
    return legend


SPINES = ("left", "bottom")  # the frame lines STYLE keeps


def _later(ax: Any) -> None:
    """A panel's y axis, which follows the data, is left out of its task layer and drawn with
    the result, and so is its frame, which is drawn over the grid and the curves. The y
    axis' tick artists are made now (creating them is a third of drawing an axis).
    """
    ax.yaxis.set_visible(False)
    ax.yaxis.get_major_ticks(7)  # MaxNLocator(nbins=4) and LogLocator(numticks=6) place at most 7
    for side in SPINES:
        ax.spines[side].set_visible(False)


def _on_top(panels: Any, top: list[Any]) -> list[Any]:
    """The result layer's artists of `panels` (left out by `_later`) in z-order: the y axes
    (tick labels and grid), the curves, the frames, then `top` (legends, notes).
    """
    return [*(a.yaxis for a in panels), *(line for a in panels for line in a.lines),
            *(a.spines[side] for a in panels for side in SPINES), *top]


def _few_ticks(axis: Any, log: bool = False) -> None:
    """At most ~5 labelled ticks and no minor ones: every tick is a set of artists that costs
    about a millisecond to create and draw.
    """
    from matplotlib.ticker import LogLocator, MaxNLocator, NullLocator

    axis.set_major_locator(LogLocator(numticks=6) if log else MaxNLocator(nbins=4))
    axis.set_minor_locator(NullLocator())


def _margins(fig: Any, left: float, right: float, bottom: float, top: float, hspace: float = 0.3,
             wspace: float = 0.3) -> None:
    """Fixed margins in inches: tight_layout measures every text (more than half of a plot's cost)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h, hspace=hspace,
                        wspace=wspace)


def joints_task(plt: Any, arrays: dict[str, Any]) -> tuple[Any, tuple[Any, ...]]:
    """joints.png's task layer: one panel per joint."""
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


def joints_result(plt: Any, panels: Any, arrays: dict[str, Any]) -> list[Any]:
    """joints.png's result layer: baseline and optimised angles [rad], limits in view."""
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


def _outline(center2: np.ndarray, axes3: np.ndarray, half: np.ndarray, plane: tuple[int, int],
             n: int = 72) -> np.ndarray:
    """Outline in the plane of the ellipsoid {c + A u, |u| ≤ 1}, A = axes · diag(half)."""
    a = axes3 * half[None, :]
    p = a[list(plane), :]
    m = p @ p.T
    w, v = np.linalg.eigh(m)
    w = np.sqrt(np.maximum(w, 0.0))
    t = np.linspace(0, 2 * np.pi, n)
    pts = v @ (w[:, None] * np.vstack([np.cos(t), np.sin(t)]))
    return np.asarray(center2[:, None] + pts)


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


def ellipses_task(plt: Any, arrays: dict[str, Any], n_runs: int) -> tuple[Any, tuple[Any, ...]]:
    """ellipses_top.png's task layer: the path in the stiffness plane and the desired arrows, per run."""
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
    base_xy, dir_xy = np.array(arrow_base), np.array(arrow_dir)
    panels = []
    for ax in axs[0]:
        ax.plot(p2[:, 0], p2[:, 1], color="0.6", lw=1.2, ls="--", zorder=1)
        arrows = ax.quiver(base_xy[:, 0], base_xy[:, 1], dir_xy[:, 0], dir_xy[:, 1], angles="xy",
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


def ellipse_runs(arrays: dict[str, Any]) -> list[tuple[Any, ...]]:
    """(title, centres, axes, stiffness, major axis, axis error) of the drawn runs: baseline,
    optimised, and with an active stiffness the optimised trajectory's total.
    """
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


def ellipses_result(plt: Any, parts: Any, arrays: dict[str, Any]) -> list[Any]:
    """ellipses_top.png's result layer: each run's ellipses, filled by axis error."""
    from matplotlib.collections import LineCollection, PolyCollection

    from gcss_cli.output.recording import error_colors

    (plane, idx, scale, _, _), panels = parts
    desired = np.asarray(arrays["desired_axis"], dtype=float)
    thr = float(_s(arrays, "max_axis_error_deg", 0.0))
    drawn = []
    # one collection per kind and panel, not an artist per ellipse: a patch added alone has
    # its limits computed segment by segment, and each artist costs its own draw
    for (ax, arrows), (name, centers, ax3, lam, major, err) in zip(panels, ellipse_runs(arrays), strict=True):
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
