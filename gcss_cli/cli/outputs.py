"""The commands that read an output folder: `plot` (redraw), `view` (Rerun) and `export` (ROS 2)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from gcss_cli.cli.common import handles_errors

_PLOT_KEYS = ("t", "q", "joint_names", "position", "desired_axis", "major_axis", "axis_error_deg", "beta",
              "ellipse_axes", "ellipse_stiffness")


@handles_errors
def plot(folder: Annotated[Path, typer.Argument(metavar="DIR", help="output folder of `gcss optimize`")]) -> None:
    """Redraw DIR/plots/*.png (axis error, joint angles, stiffness ellipses) from DIR/result.npz."""
    from gcss_cli.cli.terminal import console
    from gcss_cli.output.files import load_result
    from gcss_cli.output.plots import write_plots

    arrays = load_result(folder, _PLOT_KEYS)
    files = write_plots(arrays, folder / "plots")
    console().print("wrote " + ", ".join(str(f) for f in files))


@handles_errors
def view(folder: Annotated[Path, typer.Argument(metavar="DIR", help="output folder of `gcss optimize`")]) -> None:
    """Open DIR/recording.rrd in the Rerun viewer (without a display: print how to open it)."""
    import os
    import shutil
    import subprocess

    from gcss_cli.cli.terminal import console
    from gcss_cli.errors import OutputError

    rrd = folder / "recording.rrd"
    if not rrd.is_file():
        raise OutputError("file not found (run `gcss optimize` without --no-recording first)", file=rrd)
    out = console()
    beside = Path(sys.executable).with_name("rerun")
    exe = str(beside) if beside.is_file() else shutil.which("rerun")
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or exe is None:
        why = "no display (DISPLAY/WAYLAND_DISPLAY unset)" if exe else "the `rerun` viewer executable was not found"
        # the viewer ships with rerun-sdk in gcss's environment, which need not be on PATH
        command = f"{exe} {rrd}" if exe else f"{sys.executable} -m rerun {rrd}"
        out.print(f"{why}; with a display, open the recording with:\n  {command}\n"
                  f"(on another machine: `rerun {rrd}` where rerun-sdk 0.41 is installed)", soft_wrap=True)
        raise typer.Exit(0)
    try:
        subprocess.Popen([exe, str(rrd)], stdin=subprocess.DEVNULL, start_new_session=True)
    except OSError as e:
        raise OutputError(f"cannot start the Rerun viewer {exe}: {e}; open it with: rerun {rrd}", file=rrd) from e
    out.print(f"opened {rrd} in the Rerun viewer")


@handles_errors
def export(
    folder: Annotated[Path, typer.Argument(metavar="DIR", help="output folder of `gcss optimize` (with a controller: section)")],
    ros2: Annotated[Path, typer.Option("--ros2", help="write the controller-rate trajectory to this .mcap file")],
    force: Annotated[bool, typer.Option("--force", help="export even when the folder's controller checks fail")]
    = False,
) -> None:
    """Export DIR/controller.csv as ROS 2 messages in an MCAP file: one trajectory_msgs/JointTrajectory on
    /joint_trajectory (what ros2_control's joint_trajectory_controller takes) and a sensor_msgs/JointState
    per sample on /joint_states. A folder whose controller checks fail (DIR/report.json: limits, pose
    between waypoints) is refused with exit 1, naming the checks, unless --force is given.
    """
    from gcss_cli.cli.terminal import console
    from gcss_cli.output.export_ros2 import export_folder

    path = export_folder(folder, ros2, force=force)
    console().print(f"wrote {path}")
