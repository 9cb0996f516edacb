"""The command line: translates arguments to pipeline calls and results to exit codes.

Exit codes: 0 all checks pass, 1 a check fails (outputs are still written),
2 bad input (one message naming file, field and reason; nothing written).

The commands live in a module per group (`optimize`, `verify`, `simulate`, `outputs`: plot,
view, export; what they share in `common`); this one registers them in the order `--help`
lists them and holds `validate`, `place` and `robots`.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Annotated

import typer

from gcss_cli.cli.common import app, handles_errors
from gcss_cli.cli.common import default_folder as _default_folder
from gcss_cli.cli.common import fail as _fail
from gcss_cli.cli.optimize import optimize
from gcss_cli.cli.outputs import export, plot, view
from gcss_cli.cli.simulate import simulate
from gcss_cli.cli.verify import verify
from gcss_cli.errors import GcssError

__all__ = ["app", "main"]

# the commands in the order `gcss --help` lists them
app.command()(optimize)
app.command()(verify)


@app.command()
@handles_errors
def validate(task: Annotated[Path, typer.Argument(metavar="TASK", help="task YAML file")]) -> None:
    """Check the task file against the schema and the robot (joints, frame), and that IK reaches every
    waypoint from q0; print where the end effector is at q0 and how far the path lies from it. No optimisation.
    """
    import numpy as np

    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.api.resolve import with_file
    from gcss_cli.cli.terminal import console
    from gcss_cli.core.baseline import track
    from gcss_cli.model.kinematics import kinematics
    from gcss_cli.model.reach import reach
    from gcss_cli.output.files import check_target

    t, _, res = load_and_resolve(task)  # with the controller's limits
    try:
        check_target(_default_folder(t, task))  # what `optimize` checks of its folder before computing
    except GcssError as e:
        raise with_file(e, task) from None
    from gcss_cli.api.size import size_estimate

    size = size_estimate(res)  # `optimize`'s size guard
    large = size.large and t.solver.time_limit_s is None
    if not large:
        track(res)  # the reach check of `optimize`: exit 2 naming the waypoints IK cannot reach
    else:  # the IK over every waypoint is the baseline stage, part of the time a large task takes
        from gcss_cli.api.resolve import reach_problems
        from gcss_cli.errors import PathError

        far_away = reach_problems(res.arm, t.trajectory, t.constraints.pose, task.parent)
        if far_away:
            raise with_file(PathError(far_away), task)
    out = console()
    out.print(f"[green]valid[/]: {task} — {res.arm.name} ({res.arm.n} joints, end effector "
              f"{res.arm.frame_name}), {res.path.n} waypoints, {res.mode}, space {t.stiffness.space}")
    at_q0 = kinematics(res.arm, res.arm.q0).position
    dist = np.linalg.norm(res.path.position - at_q0, axis=1)
    far = int(np.argmax(dist))
    out.print(f"end effector at q0: {_metres(at_q0)} m; the path starts {dist[0]:.3g} m from it and is at most "
              f"{dist[far]:.3g} m from it (waypoint {far})")
    ball = reach(res.arm)
    arm_reach = "" if ball is None else f"the arm reaches at most {ball[1]:.3g} m from {_metres(ball[0])} m; "
    out.print(f"{arm_reach}IK from q0 reaches all {res.path.n} waypoints with the held pose components "
              f"{', '.join(t.constraints.pose)}" if not large else
              f"{arm_reach}every waypoint lies within it; IK from q0 was not run (on a large task it is the "
              "baseline stage of `gcss optimize`)")
    if t.placement is not None:  # `gcss place`: how many placements, and which leave the reach
        from gcss_cli.errors import index_ranges
        from gcss_cli.study.grid import beyond_reach_placements, grid_size

        leaving = beyond_reach_placements(t, res)
        out.print(f"placement: {grid_size(t.placement)}" + (f"; {len(leaving)} move the path beyond the arm's "
                                                             f"reach (placements {index_ranges(leaving)})"
                                                             if leaving else ""))
    if large:
        out.print(f"large: {size.text()}; `gcss optimize` goes ahead only with --yes or a solver.time_limit_s")


def _metres(p: Iterable[float]) -> str:
    """A point [m] at mm resolution, without '-0'."""
    return "[" + ", ".join(f"{round(float(v), 3) + 0.0:g}" for v in p) + "]"


app.command()(plot)
app.command()(view)
app.command()(export)
app.command()(simulate)


@app.command()
@handles_errors
def place(
    task: Annotated[Path, typer.Argument(metavar="TASK", help="task YAML file with a placement: section")],
    output: Annotated[Path | None, typer.Option("-o", "--output", help="study folder (default: out/<name>-placement)")] = None,
    workers: Annotated[int | None, typer.Option("--workers", min=1, help="local Dask worker processes (default: the machine's cores)")] = None,
    scheduler: Annotated[str | None, typer.Option("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="keep the rows of DIR/placements.csv and solve only the rest")] = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="skip DIR/placements.png and DIR/best/plots/*.png")] = False,
    no_recording: Annotated[bool, typer.Option("--no-recording", help="skip DIR/best/recording.rrd")] = False,
    no_screen: Annotated[bool, typer.Option("--no-screen", help="solve every placement in full (no bound screens any out)")] = False,
) -> None:
    """A placement study: the task with its path moved over the grid of its placement: section
    (offsets, rotations about the vertical, stiffness settings), on Dask. Each placement is screened
    first (reachability, a bound on its axis error); those that could pass or be the best are solved in full.

    Writes DIR/placements.csv (one row per placement, streamed), DIR/placements.png (heat map; not with --no-plots),
    DIR/study.json and DIR/best/ (the best placement's usual output folder; its task.yaml is the moved task).
    Exit 0 when some placement meets every check, 1 when none does, 2 on bad input.
    """
    from gcss_cli.cli.placing import run_place

    if workers is not None and scheduler:
        _fail("give --workers (a local cluster) or --scheduler (an existing one), not both")
    raise typer.Exit(run_place(task, output, workers, scheduler, resume, plots=not no_plots,
                               recording=not no_recording, screen=not no_screen))


@app.command()
@handles_errors
def robots() -> None:
    """List the arms gcss loads by robot.name: example-robot-data's fixed-base serial arms, with their
    joints, end-effector frame and URDF velocity limits. Any other arm: give its URDF (robot.urdf).
    """
    from rich.markup import escape
    from rich.table import Table

    from gcss_cli.cli.terminal import console
    from gcss_cli.model.robots import arms

    tab = Table(title="arms by robot.name (example-robot-data)", caption="end effector and joints: gcss's defaults "
                "(robot.end_effector, robot.locked_joints change them); velocity limits: the URDF's", caption_justify="left")
    for col in ("name", "joints", "end effector", "velocity limits [rad/s]"):
        tab.add_column(escape(col))  # rich would read "[rad/s]" as markup and drop it
    for a in arms():
        tab.add_row(a.name, f"{len(a.joint_names)}: {', '.join(a.joint_names)}", a.end_effector,
                    ", ".join("none" if v == float("inf") else f"{v:.4g}" for v in a.velocity_limit))
    console().print(tab)


def main() -> None:
    """The command line (the `gcss` script is `gcss_cli.cli.entry.main`, which also covers its imports)."""
    app(prog_name="gcss")

if __name__ == "__main__":
    main()
