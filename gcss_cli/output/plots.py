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
from typing import Any, NamedTuple

import numpy as np

from gcss_cli import host
from gcss_cli.output.plot_layers import (
    DPI,
    axis_error_result,
    axis_error_task,
    ellipse_runs,
    ellipses_result,
    ellipses_task,
    joints_result,
    joints_task,
    scheduled_kj,
)

# a fixed title height: placing titles automatically measures every tick label (half a draw)
STYLE = {"figure.facecolor": "white", "axes.spines.top": False, "axes.spines.right": False, "axes.titley": 1.0}


# what the titles and the x axis read
_TITLE_KEYS = ("position", "timed", "t", "robot", "mode", "space", "alpha")
_LAYERS: dict[str, tuple[Any, Any, tuple[str, ...]]] = {  # file name: (task layer, result layer, the keys of the arrays the task layer reads)
    "axis_error.png": (axis_error_task, axis_error_result, _TITLE_KEYS),
    "joints.png": (joints_task, joints_result, (*_TITLE_KEYS, "joint_names")),
    "ellipses_top.png": (ellipses_task, ellipses_result, (*_TITLE_KEYS, "desired_axis", "max_axis_error_deg")),
}


class _TaskLayer(NamedTuple):
    """A plot's task layer, drawn, and what it was drawn from."""

    fig: Any
    parts: tuple[Any, ...]  # what the result layer draws into (the panels, the ellipses' frame)
    drawn_from: dict[str, Any]  # the arrays and settings it was drawn from


_prepared: dict[str, _TaskLayer] = {}  # task layers drawn by `prepare`, by file name


def _layer_settings(scheduled: bool, n_runs: int) -> dict[str, dict[str, Any]]:
    """What each task layer takes besides the task's arrays: whether a stiffness schedule
    gets its panel, how many ellipse panels there are.
    """
    return {"axis_error.png": {"scheduled": scheduled}, "joints.png": {}, "ellipses_top.png": {"n_runs": n_runs}}


def _settings(name: str, arrays: dict[str, Any]) -> dict[str, Any]:
    """The settings of the task layer of `name` for the result `arrays`."""
    return _layer_settings(scheduled_kj(arrays), len(ellipse_runs(arrays)))[name]


def _read_by(name: str, arrays: dict[str, Any]) -> dict[str, Any]:
    """Copies of the arrays the task layer of `name` reads (None for a key `arrays` lacks)."""
    return {k: np.array(arrays[k]) if k in arrays else None for k in _LAYERS[name][2]}


def _draw_task_layer(plt: Any, name: str, arrays: dict[str, Any], settings: dict[str, Any]) -> _TaskLayer:
    """Draw the task layer of plot `name` on its canvas."""
    fig, parts = _LAYERS[name][0](plt, arrays, **settings)
    fig.canvas.draw()
    return _TaskLayer(fig, parts, {"settings": settings, "arrays": _read_by(name, arrays)})


def _drawn_from(name: str, layer: _TaskLayer, arrays: dict[str, Any], settings: dict[str, Any]) -> bool:
    """Whether `layer` was drawn from these settings and, for every key its task layer reads,
    from an array equal to this one (or from none where `arrays` has none).
    """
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


def _pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def figure(name: str, arrays: dict[str, Any]) -> Any:
    """The matplotlib Figure of plot `name` (axis_error.png, joints.png or ellipses_top.png)
    for the result `arrays` (the content of result.npz), drawn on its Agg canvas: its task
    layer (the one `prepare` drew when it is for this task, else a new one), then the
    result layer on top. Close it with `matplotlib.pyplot.close`.
    """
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


def _write(name: str, arrays: dict[str, Any], path: Path) -> Path:
    import matplotlib.image

    fig = figure(name, arrays)
    # what savefig writes, from the canvas as drawn (zlib level 1: three quarters of the
    # encoding time of the default level 6, for a file 12 % larger)
    matplotlib.image.imsave(path, np.asarray(fig.canvas.buffer_rgba()), format="png", dpi=DPI,
                            pil_kwargs={"compress_level": 1})
    _pyplot().close(fig)
    return path


def prepare(arrays: dict[str, Any], scheduled: bool = False, n_runs: int = 2) -> None:
    """Draw the task layers of the plots from what is known before the task is solved
    (`arrays` holds the task's keys of result.npz: position, desired_axis, joint_names, t,
    …), for a stiffness schedule or not and with `n_runs` ellipse panels (baseline and
    optimised). A process that calls this while the task is solved then draws only the
    result layers once the result is there; a plot whose task layer was drawn from other
    arrays draws its own. Task layers an earlier call drew and no plot took are closed.
    """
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
    draws without importing (`prepare` then loads what the first drawing loads).
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot
    from matplotlib.collections import LineCollection, PolyCollection  # noqa: F401
    from matplotlib.patches import Patch  # noqa: F401


def _plot_controller(plt: Any, arrays: dict[str, Any], path: Path) -> Path:
    """plots/controller.png: per joint |q̇|/limit and |q̈|/limit, and the held position error
    between waypoints against verify's threshold, over the controller-rate samples.
    """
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


def write_plots(arrays: dict[str, Any], folder: Path, parallel: bool = False) -> list[Path]:
    """Write axis_error.png, joints.png and ellipses_top.png into `folder`; return their paths.
    `parallel` draws two of them in forked child processes (where fork exists), for a worker
    that has imported matplotlib already (`warm_up`): the imports are shared, the drawing split.
    """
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
