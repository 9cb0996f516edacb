"""DIR/plots/*.png (issue 3) and `gcss plot DIR`, which redraws them from result.npz."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tests.conftest import write_task

PNGS = ("axis_error.png", "joints.png", "ellipses_top.png")


def small_task(folder: Path, samples: int = 20) -> Path:
    return write_task(folder, "bolt_pulling", "bolt_small",
                      **{"trajectory.samples": samples, "output": None, "solver.strategy": "greedy"})


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    from gcss_cli.cli.app import app

    tmp = tmp_path_factory.mktemp("plots")
    out = tmp / "out"
    res = CliRunner().invoke(app, ["optimize", str(small_task(tmp)), "-o", str(out), "-q", "--no-recording"],
                             prog_name="gcss")
    assert res.exit_code in (0, 1), res.output + str(res.exception)
    return out


def check_png(path: Path) -> None:
    from PIL import Image

    assert path.is_file(), path
    with Image.open(path) as im:
        w, h = im.size
        assert im.format == "PNG"
        assert 500 <= w <= 4000 and 400 <= h <= 4000, (path.name, im.size)
        px = np.asarray(im.convert("L"))
    assert px.std() > 5, f"{path.name} looks blank"


def test_optimize_writes_the_plots(run_dir):
    for name in PNGS:
        check_png(run_dir / "plots" / name)


def test_gcss_plot_regenerates_them(run_dir):
    from gcss_cli.cli.app import app

    shutil.rmtree(run_dir / "plots")
    res = CliRunner().invoke(app, ["plot", str(run_dir)], prog_name="gcss")
    assert res.exit_code == 0, res.output + res.stderr
    for name in PNGS:
        check_png(run_dir / "plots" / name)


@pytest.mark.parametrize("space", ["xz", "yz", "xyz"])
def test_other_stiffness_planes(run_dir, tmp_path, space):
    """The ellipse plot picks the stiffness plane; 3-D ellipsoids are drawn as their shadow."""
    import matplotlib.pyplot as plt

    from gcss_cli.output import plots

    with np.load(run_dir / "result.npz") as d:
        arrays = {k: d[k] for k in d.files}
    arrays["space"] = np.array(space)
    if space == "xyz":  # complete the 2-D ellipse to a 3-D ellipsoid
        for p in ("", "baseline_"):
            ax = arrays[f"{p}ellipse_axes"]
            third = np.cross(ax[:, :, 0], ax[:, :, 1])
            arrays[f"{p}ellipse_axes"] = np.concatenate([ax, third[:, :, None]], axis=2)
            lam = arrays[f"{p}ellipse_stiffness"]
            arrays[f"{p}ellipse_stiffness"] = np.concatenate([lam, lam[:, 1:] * 0.5], axis=1)
    fig = plots.figure("ellipses_top.png", arrays)  # the one plot that depends on the space
    pixels = np.asarray(fig.canvas.buffer_rgba())
    plt.close(fig)
    assert np.ptp(pixels[..., :3]) > 100
    assert f"{space[0]} [m]" in [ax.get_xlabel() for ax in fig.axes]


@pytest.mark.slow  # draws every plot twice, in parallel and in order (4-6 s)
def test_parallel_drawing_writes_the_same_files_and_names_a_failed_one(run_dir, tmp_path):
    """`parallel=True` (the worker's way: two plots in forked children) gives the same images
    as drawing them one after the other; a child's failure is raised naming its file."""
    from PIL import Image

    from gcss_cli.output.plots import write_plots

    with np.load(run_dir / "result.npz") as d:
        arrays = {k: d[k] for k in d.files}
    serial = write_plots(arrays, tmp_path / "serial")
    parallel = write_plots(arrays, tmp_path / "parallel", parallel=True)
    for a, b in zip(serial, parallel, strict=True):
        assert a.name == b.name
        with Image.open(a) as ia, Image.open(b) as ib:
            assert ia.size == ib.size
            assert np.abs(np.asarray(ia, dtype=int) - np.asarray(ib, dtype=int)).max() == 0, a.name
    del arrays["joint_names"]  # only joints.png needs them
    with pytest.raises(RuntimeError, match="joints.png"):
        write_plots(arrays, tmp_path / "broken", parallel=True)


def _pixels(fig) -> np.ndarray:
    return np.asarray(fig.canvas.buffer_rgba(), dtype=int).copy()


@pytest.mark.slow
def test_layered_figures_draw_what_a_full_redraw_draws_and_prepared_ones_the_same(run_dir):
    """A plot is its task layer with the result's artists drawn on top. `prepare` (the
    writer's way while the task is solved) draws the task layers from the task's keys
    alone; layers prepared for another task (another path, more joints, no robot name) are
    not used for this one, and the figures drawn into this task's prepared layers are pixel for pixel
    those drawn into new ones. Matplotlib's own redraw of a finished figure (every artist
    in z-order) gives the same pixels."""
    import matplotlib.pyplot as plt

    from gcss_cli.output import plots

    with np.load(run_dir / "result.npz") as d:
        arrays = {k: d[k] for k in d.files}
    task_keys = ("t", "joint_names", "position", "desired_axis", "lower", "upper", "timed", "mode", "space",
                 "alpha", "max_axis_error_deg", "robot")
    other = {k: arrays[k] for k in task_keys}
    other["position"] = arrays["position"] * np.array([3.0, 1.0, 1.0])
    other["joint_names"] = np.array([*arrays["joint_names"], "extra"])
    plots.prepare(other)
    fresh = {}
    for name in PNGS:
        fig = plots.figure(name, arrays)
        fresh[name] = _pixels(fig)
        plt.close(fig)
        assert np.ptp(fresh[name][..., :3]) > 100, f"{name} looks blank"
    plots.prepare({k: arrays[k] for k in task_keys if k != "robot"})  # a layer titled without the robot
    fig = plots.figure("axis_error.png", arrays)
    assert np.array_equal(_pixels(fig), fresh["axis_error.png"])
    plt.close(fig)
    plots.prepare({k: arrays[k] for k in task_keys})
    for name in PNGS:
        fig = plots.figure(name, arrays)
        assert np.array_equal(_pixels(fig), fresh[name]), name
        fig.canvas.draw()
        changed = np.abs(_pixels(fig) - fresh[name]).max(axis=2) > 8
        plt.close(fig)
        assert changed.mean() < 1e-3, name


def test_plot_missing_result_exits_2(tmp_path):
    from gcss_cli.cli.app import app

    res = CliRunner().invoke(app, ["plot", str(tmp_path)], prog_name="gcss")
    assert res.exit_code == 2
    assert "result.npz" in res.stderr and "not found" in res.stderr


def test_plot_corrupt_result_exits_2(tmp_path):
    from gcss_cli.cli.app import app

    (tmp_path / "result.npz").write_bytes(b"PK\x03\x04 truncated")
    res = CliRunner().invoke(app, ["plot", str(tmp_path)], prog_name="gcss")
    assert res.exit_code == 2
    assert "result.npz" in res.stderr
    assert not (tmp_path / "plots").exists()


def test_help_imports_neither_matplotlib_nor_rerun():
    code = ("import sys\nfrom typer.testing import CliRunner\nfrom gcss_cli.cli.app import app\n"
            "r = CliRunner().invoke(app, ['--help'], prog_name='gcss')\nassert r.exit_code == 0\n"
            "print(sorted(m for m in ('matplotlib', 'rerun') if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"
