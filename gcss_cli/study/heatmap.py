"""The heat map of a placement study (placements.png): one panel per (setting, z, rotation),
the x–y offsets coloured by the max axis error [deg].
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gcss_cli.study.grid import Placement

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.colors import Colormap, Normalize

    from gcss_cli.study.place import Study
    from gcss_cli.study.rows import PlacementResult


def _spacing(values: list[float]) -> float:
    """Mean step [m] between sorted grid offsets; 0.1 m for a single one."""
    return float(np.diff(sorted(values)).mean()) if len(values) > 1 else 0.1


def heatmap_part(path: Path) -> Path:
    """Where the heat map is drawn before it is renamed to `path`."""
    return path.with_name(path.stem + ".part.png")  # written first, then renamed: whole or absent


def _edges(values: list[float], single: float = 0.1) -> np.ndarray:
    """Cell edges [m] around sorted grid offsets (a single offset gets a cell `single` wide)."""
    v = np.array(sorted(values), float)
    if len(v) == 1:
        return np.array([v[0] - single / 2, v[0] + single / 2])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _shown_error(r: PlacementResult) -> float | None:
    """The max axis error [deg] a reachable row is coloured by: a screened row's bound, below any trajectory's."""
    return r.axis_error_max_deg if r.screened == "solved" else r.bound_max_deg


def _draw_panel(ax: Axes, study: Study, members: list[Placement], edges: tuple[np.ndarray, np.ndarray],
                offsets: tuple[list[float], list[float]], norm: Normalize, cmap: Colormap) -> None:
    """One panel: the cells of `members` coloured by their error, unreachable cells grey and
    crossed, passing cells circled, screened ones marked, the best starred and the original framed.
    """
    from matplotlib.patches import Rectangle

    by_index = {r.index: r for r in study.rows}
    (xe, ye), (xs, ys) = edges, offsets
    grid_err = np.full((len(ys), len(xs)), np.nan)
    for p in members:
        r = by_index.get(p.index)
        i, j = ys.index(p.offset[1]), xs.index(p.offset[0])
        if r is not None and r.reachable:
            grid_err[i, j] = _shown_error(r)
    ax.set_facecolor("#d0d0d0")
    ax.pcolormesh(xe, ye, np.ma.masked_invalid(grid_err), cmap=cmap, norm=norm)
    for p in members:
        r = by_index.get(p.index)
        x, y = p.offset[0], p.offset[1]
        if r is None:
            ax.text(x, y, "?", ha="center", va="center", color="k")
        elif not r.reachable:
            ax.plot(x, y, "x", color="#707070", ms=8)
        elif r.passed:
            ax.plot(x, y, "o", mfc="none", mec="white", ms=11, mew=2)
        elif r.screened != "solved":
            ax.plot(x, y, "v", mfc="none", mec="white", ms=7, mew=1)
        if study.best is not None and p.index == study.best.index:
            ax.plot(x, y, "*", color="red", ms=14, mec="k")
        if p.is_original:
            i, j = ys.index(y), xs.index(x)
            ax.add_patch(Rectangle((xe[j], ye[i]), xe[j + 1] - xe[j], ye[i + 1] - ye[i], fill=False, ec="red", lw=2))
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    ax.set_aspect("equal")
    ax.set_xlabel("x offset [m]")
    ax.set_ylabel("y offset [m]")


def write_heatmap(study: Study, path: Path) -> Path:
    """One panel per (setting, z, rotation): the x–y offsets coloured by the max axis error
    [deg], unreachable cells grey and crossed, passing cells circled, the best starred and
    the original placement framed. Drawn to `heatmap_part(path)`, then renamed to `path`
    (returned), so the file is whole or absent.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    xs = sorted({p.offset[0] for p in study.placements})
    ys = sorted({p.offset[1] for p in study.placements})
    panels: dict[tuple[str, float, float], list[Placement]] = {}
    for p in study.placements:
        panels.setdefault((p.setting_name, p.offset[2], p.rotation_deg), []).append(p)
    keys = list(panels)
    rots = sorted({k[2] for k in keys})
    rows_of = list(dict.fromkeys(k[:2] for k in keys))  # (setting, z) in grid order
    errors = [e for e in (_shown_error(r) for r in study.rows if r.reachable) if e is not None]
    norm = Normalize(vmin=0.0, vmax=max(errors) if errors else 1.0)
    cmap = matplotlib.colormaps["viridis"]
    ncol, nrow = len(rots), len(rows_of)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol + 1.2, 3.0 * nrow + 0.8), squeeze=False,
                             constrained_layout=True)
    # an axis with a single offset gets cells as wide as the other axis' (the panels keep x and y to scale)
    edges = (_edges(xs, _spacing(ys)), _edges(ys, _spacing(xs)))
    for (name, z, rot), members in panels.items():
        ax = axes[rows_of.index((name, z)), rots.index(rot)]
        _draw_panel(ax, study, members, edges, (xs, ys), norm, cmap)
        ax.set_title(", ".join(s for s in (name, f"z {z:+g} m" if len({k[1] for k in keys}) > 1 else "",
                                           f"rotated {rot:g}°") if s), fontsize=10)
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=axes, label="max axis error [deg] (▽: its bound)",
                 shrink=0.8)
    passed, reach = len(study.passed), len(study.reachable)
    fig.suptitle(f"{len(study.rows)} placements: {reach} reachable, {passed} meet max axis error ≤ "
                 f"{study.threshold_deg:g}°\n○ meets, ▽ screened out (coloured by its bound), × unreachable, ★ best, "
                 "red frame: the task's own placement",
                 fontsize=10)
    part = heatmap_part(path)  # the writer may be stopped mid-way
    fig.savefig(part, dpi=110)
    plt.close(fig)
    os.replace(part, path)
    return path
