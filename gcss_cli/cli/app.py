"""The command line: translates arguments to pipeline calls and results to exit codes.

Exit codes: 0 all checks pass, 1 a check fails (outputs are still written),
2 bad input (one message naming file, field and reason; nothing written).
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

# One BLAS thread, set before NumPy loads (a user's own setting wins): the solve's matrices
# are a few rows (6×7, 7×7), so more threads do not make it faster, and between calls they
# spin on the core that the output writers import and draw on (docs/recording.md).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from gcss_cli.cli.messages import INTERRUPTED, KEPT
from gcss_cli.errors import GcssError

# a failing timed run whose largest joint step is this close to v_max·Δt gets the duration hint
VELOCITY_BINDS = 0.95

app = typer.Typer(
    name="gcss",
    help="Geometric Cartesian stiffness shaping (Knežević et al. 2024): find joint configurations along an "
         "end-effector path so the major axis of the Cartesian stiffness ellipse points along (or across) "
         "the motion.\n\nExit codes: 0 checks pass, 1 a check fails, 2 bad input.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _flags_without_type() -> None:
    """Help without `<bool>` after a flag (`--no-plots`, `--help`): a flag takes no value.
    Typer 0.29 prints the type of every option, flags included; only the flags' is dropped."""
    from typer.core import TyperOption

    shown = TyperOption.display_type_rich
    if getattr(shown, "gcss_flags_untyped", False):
        return

    def display_type_rich(self, ctx):
        return None if self.is_flag and self.metavar is None else shown(self, ctx)

    display_type_rich.gcss_flags_untyped = True  # type: ignore[attr-defined]
    TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]


_flags_without_type()


def _fail(message: str, code: int = 2) -> None:
    from rich.markup import escape

    from gcss_cli.cli.terminal import console

    # one line however long (the terminal wraps it): a path broken by a newline cannot be copied
    console(stderr=True).print(f"[bold red]error[/]: {escape(message)}", soft_wrap=True)
    raise typer.Exit(code)


def handles_errors(fn):
    """Turn gcss errors into one message and exit 2; Ctrl-C into exit 130 and SIGTERM into exit
    143 (128 + the signal's number, as a shell reports a process the signal ended), in any stage."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        import signal

        from gcss_cli import host

        # SIGINT too: a process started in the background by a shell inherits it ignored,
        # and then Python raises no KeyboardInterrupt for a SIGINT sent to it
        with host.interrupts_raise():
            try:
                return fn(*args, **kwargs)
            except GcssError as e:
                _fail(str(e), e.exit_code)
            except KeyboardInterrupt as e:
                how = "terminated (SIGTERM)" if getattr(e, "signum", None) == signal.SIGTERM else INTERRUPTED
                _fail(f"{how}; {KEPT}", getattr(e, "exit_code", 130))

    return wrapper


@app.command()
@handles_errors
def optimize(
    task: Annotated[Path, typer.Argument(help="task YAML file")],
    output: Annotated[Path | None, typer.Option("-o", "--output", help="output folder (default: task's `output`, else out/<name>)")] = None,
    no_overwrite: Annotated[bool, typer.Option("--no-overwrite", help="refuse to run when the output folder exists")] = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="skip DIR/plots/*.png")] = False,
    no_recording: Annotated[bool, typer.Option("--no-recording", help="skip DIR/recording.rrd")] = False,
    quiet: Annotated[bool, typer.Option("-q", "--quiet", help="print only the verdict line")] = False,
    yes: Annotated[bool, typer.Option("--yes", help="go ahead with a task estimated to take minutes or gigabytes")] = False,
):
    """Run every stage (resolve, baseline IK, initial stiffness, optimise, verify) and write the outputs.

    Writes task.yaml, joints.csv, stiffness.csv, result.npz, report.json, recording.rrd and plots/ into the
    output folder, which is replaced whole only when complete.
    """

    from gcss_cli.output.writers import Writers

    # The plots worker forks first, and imports matplotlib on the other core while this process
    # imports the solver (nothing of which it needs) and solves; the recording worker forks once
    # the solver is imported, so it shares Pinocchio and SciPy.
    with Writers(plots=not no_plots, recording=False, quiet=quiet) as writers:
        from gcss_cli.api.pipeline import run
        from gcss_cli.api.preflight import load_task
        from gcss_cli.cli.summary import (
            active_line,
            checks_table,
            comparison_table,
            shortfall,
            timings_line,
        )
        from gcss_cli.cli.terminal import console
        from gcss_cli.output import files as outputs

        out = console()
        from gcss_cli import IMPORTED_AT

        t_start = IMPORTED_AT  # timings_s.total: from the package's import on
        spec, _ = load_task(task)  # cheap: the schema, so that the output folder is checked before computing
        name = spec.name or task.stem
        folder = output or _default_folder(spec, task)
        outputs.check_target(folder, overwrite=not no_overwrite)
        writers.start(recording=not no_recording)
        progress_cb, finish = _progress(quiet)

        def resolved(res) -> None:  # before any stage computes
            from gcss_cli.api.size import check_size

            check_size(res, spec.trajectory, yes)
            writers.prepare(outputs.task_arrays(res), res.scheduled)

        try:
            r = run(task, progress=progress_cb, on_resolved=resolved)
        except BaseException:
            finish(False)
            raise
        finish(True)
        outputs.write_run(r, folder, overwrite=not no_overwrite, plots=not no_plots, recording=not no_recording,
                          t_start=t_start, quiet=quiet, warn=_warn, writers=writers)
    ev = r.verification.evaluation
    if not quiet:
        out.print(comparison_table(f"{name}: {r.resolved.arm.name}, {r.resolved.mode}, space "
                                   f"{r.resolved.space}, α={r.resolved.alpha:g}, {r.resolved.path.n} waypoints",
                                   r.baseline_eval, r.baseline.q, ev, r.optimized.q, r.kj_path))
        out.print(checks_table(r.verification.checks))
        out.print(timings_line(r.timings_s))
        if r.active is not None:
            out.print(active_line(r.active.summary()))
    # with an active stiffness the axis check is the total's; the passive shortfall is not a miss
    miss = shortfall(ev, r.resolved.verify.max_axis_error_deg) if r.active is None else ""
    if r.passed:
        out.print(f"[green]PASS[/]: outputs in {folder}", soft_wrap=True)
        raise typer.Exit(0)
    if r.optimized.budget_ended:
        out.print(f"the time budget (solver.time_limit_s = {r.resolved.solver.time_limit_s:g} s) ended the search: "
                  f"the best executable trajectory found by then is the result ({r.optimized.chosen})")
    failed = ", ".join(c.name for c in r.verification.checks if not c.passed)
    if quiet:  # one line, however long: the verdict, the shortfall and where the outputs are
        out.print(f"[red]FAIL[/] ({failed}){': ' + miss if miss else ''}; outputs in {folder}", soft_wrap=True)
        raise typer.Exit(1)
    out.print(f"[red]FAIL[/] ({failed}){': ' + miss if miss else ''}")
    _explain_failure(out, r, miss)
    out.print(f"outputs in {folder}")
    raise typer.Exit(1)


def _explain_failure(out, r, miss: str) -> None:
    """Why a run failed, after its FAIL line: what each waypoint alone could reach, where the
    scene's clearance binds, a lost pose, and the hints that apply (each naming a key the task
    takes); `miss` is the axis shortfall's text ("" where the axis was met)."""
    from gcss_cli.cli.summary import pose_shortfall
    from gcss_cli.output import files as outputs

    ev = r.verification.evaluation
    d = r.diagnosis
    if d is not None and miss:
        rs = outputs.reachable_summary(ev.axis_error_deg, d.bound_deg, r.resolved.verify.max_axis_error_deg,
                                       d.bound_jumps, d.axis_turn, d.corner_room, d.exact_branch,
                                       d.exact_branch_room)
        out.print(f"each waypoint alone can reach: mean {rs['bound_mean_deg']:.3g}°, max {rs['bound_max_deg']:.3g}° "
                  f"(multi-start bound); the trajectory: mean {rs['trajectory_mean_deg']:.3g}°. Above the threshold, "
                  f"{rs['waypoints_limited_by_robot_and_kj']} waypoints are limited by the robot and Kj "
                  f"({rs['waypoints_robot_limited_and_above_bound']} of them also by the trajectory, more than the "
                  f"threshold above their bound), {rs['waypoints_limited_by_trajectory']} by the trajectory alone "
                  f"(continuity, velocity limits)")
        if rs.get("bound_steps_above_step_bound"):
            big = rs["bound_largest_step"]
            count = rs["bound_steps_above_step_bound"]
            out.print(f"the best configurations found per waypoint are not one executable path: "
                      f"{count} {'step' if count == 1 else 'steps'} between them "
                      f"{'exceeds' if count == 1 else 'exceed'} the step bound, the largest "
                      f"{big['joint']} {big['step_rad']:.3g} rad from waypoint {big['from_waypoint']} to "
                      f"{big['from_waypoint'] + 1} ({big['times_step_bound']:.3g}× the bound); a continuous "
                      f"trajectory pays for switching between them")
    if miss:
        _clearance_lines(out, r)
    v = r.resolved.verify
    lost = pose_shortfall(ev, v.max_position_error_m, v.max_orientation_error_rad)
    if lost:
        out.print(lost)
    steps = next((c for c in r.verification.checks if c.name == "joint_step_ratio"), None)
    if miss and r.resolved.path.timed and steps is not None and steps.value >= VELOCITY_BINDS:
        out.print(f"hint: the joint velocity limits bind (largest step {steps.value:.2f}× v_max·Δt); "
                  f"{_keys(r).more_time} leaves the trajectory more room to reconfigure between waypoints")
    if miss:
        _corner_hints(out, r)
        _exact_branch_hints(out, r)
    if r.resolved.kj is not None and r.resolved.kj_bounds is None and miss:
        out.print(KJ_HINT)
    from rich.markup import escape

    for c in r.verification.checks:  # the controller's and the active part's failures say where and what fits
        if c.name.startswith(("controller_", "active_")) and not c.passed:
            out.print(f"{c.name}: {escape(c.detail)}")


# Eq. 13 is not the axis error along the path: its Kj can make that worse (a fixed Kj's mean
# per-waypoint bound 26.9° became 44° on one task), so the hint promises nothing
KJ_HINT = ("hint: Kj was fixed; stiffness.joint_bounds instead of stiffness.joint lets the initial-stiffness stage "
           "(Eq. 13) choose one. Eq. 13 shapes the ellipse at a few waypoints (solver.initial_stiffness_waypoints), "
           "not the axis error along the path, so the result may be better or worse: compare the two runs")


def _default_folder(spec, task: Path) -> Path:
    """The task's `output`, else out/<name>; both relative to the working directory, as -o is."""
    return Path(spec.output) if spec.output else Path("out") / (spec.name or task.stem)
def _clearance_lines(out, r) -> None:
    """Where the scene's clearance binds (a link at its margin from an obstacle or another
    link) on a trajectory that misses the axis: the pair, its waypoints, the axis error there."""
    from rich.markup import escape

    from gcss_cli.errors import index_ranges

    check = next((c for c in r.verification.checks if c.name == "collision_clearance_m"), None)
    if check is None:
        return
    err, limit = r.verification.evaluation.axis_error_deg, r.resolved.verify.max_axis_error_deg
    for b in check.extra.get("binding", []):
        wp = b["waypoints"]
        above = [i for i in wp if err[i] > limit]
        out.print(escape(f"clearance binds: {b['pair']} at its margin {r.resolved.clearance.margin:g} m at waypoints "
                         f"{index_ranges(wp)}; {len(above)} of them above the axis threshold "
                         f"(up to {max(err[i] for i in wp):.3g}° there)"), soft_wrap=True)


def _warn(text: str) -> None:
    """A warning on stderr, also with -q (it says an output is incomplete)."""
    from rich.markup import escape

    from gcss_cli.cli.terminal import console

    console(stderr=True).print(f"[yellow]warning[/]: {escape(text)}", soft_wrap=True)


def _keys(r):
    """The path's keys for a hint (`task.path.path_keys`): each valid for its type."""
    from gcss_cli.task.path import path_keys

    return path_keys(r.task.trajectory)


def _needs(room, r) -> tuple[str, str]:
    """(the setting's name for the user, its unit) of a `diagnose.reachable.room_for_steps` result."""
    return ((_keys(r).duration, "s") if room[0] == "duration_s" else ("solver.jump_threshold_rad", "rad"))


def _corner_hints(out, r) -> None:
    """The corner next to misses that each waypoint alone meets, and what its closest exact
    pair needs (`Diagnosis.axis_turn`, `Diagnosis.corner_room`)."""
    if r.diagnosis is None:
        return
    turn, room = r.diagnosis.axis_turn, r.diagnosis.corner_room
    if turn is None:
        return
    more = _keys(r).more_time if r.resolved.path.timed else _keys(r).more_samples
    out.print(f"hint: the desired axis turns by {turn.turn_deg:.3g}° from waypoint {turn.waypoint} to "
              f"{turn.waypoint + 1} (a corner of the path), and {turn.missed} "
              f"{'waypoint' if turn.missed == 1 else 'waypoints'} near it miss although each alone meets the "
              f"axis: it turns only as fast as the joints let it. A rounder corner (more polyline points, "
              f"an arc) or {more} gives it room")
    if turn.pair_step_bounds is None or turn.pair_step_bounds <= 1.0:
        return
    from gcss_cli.model.ellipse import guaranteed_ratio

    k = turn.pair_waypoint
    out.print(f"the configurations that hold the axis exactly at waypoints {k} and {k + 1} "
              f"(λmax/λmin ≥ {guaranteed_ratio():.3g}) "
              f"are {turn.pair_step_bounds:.3g}× the step bound apart at the closest found (multi-start): no "
              f"executable trajectory holds the axis exactly through this corner, unless a closer pair exists")
    if room is not None:
        what, unit = _needs(room, r)
        out.print(f"that pair fits within one step bound from a {what} of {room[1]:.3g} {unit} "
                  f"on (now {room[2]:.3g} {unit}); the steps into and out of the corner may need more")


def _exact_branch_hints(out, r) -> None:
    """How fast the exact-axis configurations move over misses that no corner explains, and
    what fits them (`Diagnosis.exact_branch`, `Diagnosis.exact_branch_room`)."""
    if r.diagnosis is None:
        return
    branch, room = r.diagnosis.exact_branch, r.diagnosis.exact_branch_room
    if branch is None:
        return
    span = f"from waypoint {branch.start} to {branch.end}"
    step = f"({branch.joint}, waypoint {branch.waypoint} to {branch.waypoint + 1})"
    isolated = branch.set_dims == 0
    what = ("the configurations that hold the axis exactly" if isolated else
            "a track through the configurations that hold the axis exactly (each the nearest to the one before)")
    if branch.times_bound <= 1.0:
        out.print(f"{what} {span} {'stay' if isolated else 'stays'} within the step bounds "
                  f"(at most {branch.times_bound:.3g}× {step}): the trajectory reaches {'them' if isolated else 'it'} "
                  f"too late")
        return
    out.print(f"hint: away from any corner, {what} {span} {'move' if isolated else 'moves'} up to "
              f"{branch.times_bound:.3g}× the step bound {step}: the path is faster there than the joints may follow "
              f"{'them' if isolated else 'it'}, "
              + ("unless another branch is slower (they are isolated points at each waypoint)" if isolated else
                 f"though a slower track may exist (they form a {branch.set_dims}-D set at each waypoint)"))
    if room is not None:
        what, unit = _needs(room, r)
        out.print(f"that {'branch' if isolated else 'track'} fits within the step bounds from a {what} of "
                  f"{room[1]:.3g} {unit} on (now {room[2]:.3g} {unit})"
                  + ("" if isolated else "; a slower track may need less"))


def _progress(quiet: bool):
    """Progress on stderr: a bar per stage in a terminal; elsewhere (a CI log, a pipe) a line
    when a stage starts and every LOG_EVERY_S within a long one, with the elapsed time.
    Returns (the callback, finish(done)): `done` is False when the run failed or was interrupted."""
    if quiet:
        return None, lambda done: None
    if not sys.stderr.isatty():
        return _progress_lines()
    from rich.console import Console
    from rich.progress import Progress

    bar = Progress(transient=True, console=Console(stderr=True))
    state = {}

    def cb(stage: str, i: int, n: int):
        if n <= 1 or (stage == "sweep" and n < 200):  # one-step stages and short sweeps: no bar worth it
            return
        if not state:
            bar.start()
        if stage not in state:  # one bar per stage: the sweep, the global search, ...
            state[stage] = bar.add_task(stage, total=n)
        bar.update(state[stage], completed=i, total=n)

    return cb, lambda done: bar.stop()


LOG_EVERY_S = 10.0


def _progress_lines():
    import time

    t0 = time.perf_counter()
    state = {"stage": None, "said": t0}

    def say(text: str) -> None:
        print(f"gcss [{time.perf_counter() - t0:7.1f} s] {text}", file=sys.stderr, flush=True)

    def cb(stage: str, i: int, n: int):
        now = time.perf_counter()
        if stage != state["stage"]:
            state["stage"], state["said"] = stage, now
            say(f"{stage}" + (f": {n} waypoints" if n > 1 else ""))
        elif n > 1 and now - state["said"] >= LOG_EVERY_S:
            state["said"] = now
            say(f"{stage}: {i} of {n} waypoints done, {n - i} left")

    def finish(done: bool) -> None:  # `done` only when the run ended: an error or interrupt says its own line
        if done and state["stage"]:
            say("done")

    return cb, finish


@app.command()
@handles_errors
def verify(
    folders: Annotated[list[Path], typer.Argument(help="output folders of `gcss optimize` (one or more)")],
    task: Annotated[Path | None, typer.Option("--task", help="task file (default: DIR/task.yaml)")] = None,
    quiet: Annotated[bool, typer.Option("-q", "--quiet", help="print only each folder's verdict line")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print a JSON array on stdout instead of the tables: one object per folder (checks with their values and limits, metrics)")] = False,
    junit: Annotated[Path | None, typer.Option("--junit", help="write a JUnit XML report to this file: one test case per check per folder")] = None,
):
    """Recompute everything from DIR/joints.csv and the task, check the thresholds, write DIR/report.json,
    for each folder given (more than one: then a summary line).

    Exit 0 when every check passes, 1 when one fails, 2 when a file is missing or unreadable or report.json
    cannot be written; over many folders, the worst of theirs.
    """
    import json

    from gcss_cli.cli.terminal import console
    from gcss_cli.output import ci

    out = console()
    results = [_verify_folder(folder, task, out, tables=not (quiet or as_json), verdict=not as_json)
               for folder in folders]
    if junit is not None:
        ci.write_junit(results, junit)
    if as_json:
        print(json.dumps([ci.as_json(r) for r in results], indent=2, allow_nan=False))
    elif len(results) > 1:
        out.print(ci.summary_line(results))
    raise typer.Exit(ci.worst_exit_code(results))


def _verify_folder(folder: Path, task: Path | None, out, tables: bool, verdict: bool):
    """`gcss verify` of one folder as an `output.ci.FolderResult`: with `tables` its tables,
    with `verdict` its verdict line, on stdout; an unreadable folder's error on stderr."""
    from rich.markup import escape

    from gcss_cli.cli.summary import checks_table, comparison_table
    from gcss_cli.cli.terminal import console
    from gcss_cli.output import ci
    from gcss_cli.output import files as outputs
    from gcss_cli.output.folder import verify_folder

    err = console(stderr=True)
    try:
        fv = verify_folder(folder, task)
    except GcssError as e:
        err.print(f"[bold red]error[/]: {escape(str(e))}", soft_wrap=True)
        return ci.FolderResult(folder, error=str(e))
    result = ci.FolderResult(folder, fv.verification.checks, metrics=outputs.metrics(fv.verification.evaluation, fv.q))
    if tables:
        out.print(comparison_table(f"verify {folder}: recomputed from joints.csv", None, None,
                                   fv.verification.evaluation, fv.q, fv.kj))
        out.print(checks_table(fv.verification.checks))
    try:
        outputs.write_verification(folder / "report.json", fv)
    except GcssError as e:  # the checks stand (in --json and --junit too); the folder is exit 2
        err.print(f"[bold red]error[/]: {escape(str(e))}", soft_wrap=True)
        result.error = str(e)
        return result
    if not verdict:
        return result
    failed = ", ".join(c.name for c in result.checks if not c.passed)
    line = "[green]PASS[/]" if not failed else f"[red]FAIL[/] ({failed})"
    out.print(f"{line}: {escape(str(folder))}", soft_wrap=True)
    return result


@app.command()
@handles_errors
def validate(task: Annotated[Path, typer.Argument(help="task YAML file")]):
    """Check the task file against the schema and the robot (joints, frame), and that IK reaches every
    waypoint from q0; print where the end effector is at q0 and how far the path lies from it. No optimisation."""
    import numpy as np

    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.api.resolve import with_file
    from gcss_cli.cli.terminal import console
    from gcss_cli.core.baseline import track
    from gcss_cli.model.kinematics import kinematics
    from gcss_cli.model.robots import reach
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
        from gcss_cli.study.place import beyond_reach_placements, grid_size

        far = beyond_reach_placements(t, res)
        out.print(f"placement: {grid_size(t.placement)}" + (f"; {len(far)} move the path beyond the arm's reach "
                                                             f"(placements {index_ranges(far)})" if far else ""))
    if large:
        out.print(f"large: {size.text()}; `gcss optimize` goes ahead only with --yes or a solver.time_limit_s")


def _metres(p) -> str:
    """A point [m] at mm resolution, without '-0'."""
    return "[" + ", ".join(f"{round(float(v), 3) + 0.0:g}" for v in p) + "]"


_PLOT_KEYS = ("t", "q", "joint_names", "position", "desired_axis", "major_axis", "axis_error_deg", "beta",
              "ellipse_axes", "ellipse_stiffness")


@app.command()
@handles_errors
def plot(folder: Annotated[Path, typer.Argument(help="output folder of `gcss optimize`")]):
    """Redraw DIR/plots/*.png (axis error, joint angles, stiffness ellipses) from DIR/result.npz."""
    from gcss_cli.cli.terminal import console
    from gcss_cli.output.files import load_result
    from gcss_cli.output.plots import write_plots

    arrays = load_result(folder, _PLOT_KEYS)
    files = write_plots(arrays, folder / "plots")
    console().print("wrote " + ", ".join(str(f) for f in files))


@app.command()
@handles_errors
def view(folder: Annotated[Path, typer.Argument(help="output folder of `gcss optimize`")]):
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
    exe = Path(sys.executable).with_name("rerun")
    exe = str(exe) if exe.is_file() else shutil.which("rerun")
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


@app.command()
@handles_errors
def export(
    folder: Annotated[Path, typer.Argument(help="output folder of `gcss optimize` (with a controller: section)")],
    ros2: Annotated[Path, typer.Option("--ros2", help="write the controller-rate trajectory to this .mcap file")],
    force: Annotated[bool, typer.Option("--force", help="export even when the folder's controller checks fail")]
    = False,
):
    """Export DIR/controller.csv as ROS 2 messages in an MCAP file: one trajectory_msgs/JointTrajectory on
    /joint_trajectory (what ros2_control's joint_trajectory_controller takes) and a sensor_msgs/JointState
    per sample on /joint_states. A folder whose controller checks fail (DIR/report.json: limits, pose
    between waypoints) is refused with exit 1, naming the checks, unless --force is given."""
    from gcss_cli.cli.terminal import console
    from gcss_cli.output.export_ros2 import export_folder

    path = export_folder(folder, ros2, force=force)
    console().print(f"wrote {path}")


def _simulate_settings(base, disturbance, slot_angle, no_slot, force_limit, scenario, probe_force, probe_waypoints,
                       no_probe):
    """The task's `simulate:` section with the command-line overrides, validated by the same schema."""
    import yaml
    from pydantic import ValidationError

    from gcss_cli.errors import TaskError
    from gcss_cli.task.schema import read_yaml
    from gcss_cli.task.simulate import Simulate

    d = base.model_dump(mode="python")
    if disturbance:
        items = []
        for k, text in enumerate(disturbance):
            try:
                v = read_yaml(text)  # as a task file is read: 1e1 is a number
            except yaml.YAMLError as e:
                raise TaskError(f"not a YAML mapping: {e}", field=f"--disturbance[{k}]") from None
            if not isinstance(v, dict):
                raise TaskError("expected a mapping such as '{force: [-10, 0, 0], frame: path, start: 1}'",
                                field=f"--disturbance[{k}]")
            items.append(v)
        d["disturbances"] = items
    if no_slot:
        d["slot"] = None
    elif slot_angle is not None:
        d["slot"] = {**(d["slot"] or {}), "angle_deg": slot_angle}
    if force_limit is not None:
        d["force_limit"] = force_limit
    if scenario:
        d["scenarios"] = list(scenario)
    if probe_force is not None:
        d["probe"]["force"] = probe_force
    if probe_waypoints is not None:
        d["probe"]["waypoints"] = probe_waypoints
    if no_probe:
        d["probe"]["enabled"] = False
    try:
        return Simulate.model_validate(d)
    except ValidationError as e:
        msgs = []
        for err in e.errors(include_url=False):
            loc = ".".join(str(p) for p in err["loc"])
            msgs.append(f"simulate.{loc} (from the command line): {err['msg'].removeprefix('Value error, ')}")
        raise TaskError("; ".join(msgs)) from None


@app.command()
@handles_errors
def simulate(
    folder: Annotated[Path, typer.Argument(help="output folder of `gcss optimize`")],
    disturbance: Annotated[list[str] | None, typer.Option("-d", "--disturbance", help="EE force as a YAML mapping, e.g. '{force: [-10, 0, 0], frame: path, start: 1.0, end: 3.0}' (path axes: along, lateral, normal); repeatable; replaces the task's simulate.disturbances")] = None,
    slot_angle: Annotated[float | None, typer.Option("--slot-angle", help="add/rotate the rigid slot along the path by this angle \\[deg] about its start")] = None,
    no_slot: Annotated[bool, typer.Option("--no-slot", help="drop the task's slot")] = False,
    force_limit: Annotated[float | None, typer.Option("--force-limit", help="interaction force [N] above which the robot stops")] = None,
    scenario: Annotated[list[str] | None, typer.Option("-s", "--scenario", help="gcss, baseline, compliant or stiff; repeatable (default all)")] = None,
    probe_force: Annotated[float | None, typer.Option("--probe-force", help="static probe force per axis [N] (default 2)")] = None,
    probe_waypoints: Annotated[int | None, typer.Option("--probe-waypoints", help="probe this many waypoints evenly spread (default all)")] = None,
    no_probe: Annotated[bool, typer.Option("--no-probe", help="skip the static deflection probe")] = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="skip DIR/plots/simulation_*.png")] = False,
    no_recording: Annotated[bool, typer.Option("--no-recording", help="skip DIR/simulation.rrd")] = False,
):
    """Run the result in MuJoCo: GCSS vs baseline IK vs uniform compliant/stiff joints, under the task's
    `simulate:` disturbances (EE forces, a rotated rigid slot with a force limit), plus a static probe of
    the EE deflection against the linear prediction C·F = J Kj⁻¹ Jᵀ F.

    Writes DIR/simulation.json, DIR/simulation.npz, DIR/plots/simulation_*.png and DIR/simulation.rrd.
    Exit 0 when done, 1 when the probe disagrees with C·F beyond its tolerance, 2 on bad input or
    when MuJoCo is missing (pip install gcss[sim]).
    """
    import numpy as np
    from rich.markup import escape
    from rich.table import Table

    from gcss_cli.cli.terminal import console
    from gcss_cli.sim import simulate as sim_mod

    inp = sim_mod.load_inputs(folder)
    sim_mod.require_mujoco()
    inp.sim = _simulate_settings(inp.sim, disturbance, slot_angle, no_slot, force_limit, scenario, probe_force,
                                 probe_waypoints, no_probe)
    result = sim_mod.simulate(inp)
    files = sim_mod.write_outputs(result, folder, plots=not no_plots, recording=not no_recording)
    out = console()
    rep = result.report
    slot = rep.get("slot")
    title = (f"simulate {folder}: {rep['trajectory_duration_s']:g} s trajectory"
             + (f", slot rotated {slot['angle_deg']:g}°" if slot else "")
             + (f", {len(inp.sim.disturbances)} force disturbance(s)" if inp.sim.disturbances else "")
             + (f", force limit {inp.sim.force_limit:g} N" if inp.sim.force_limit else ""))
    filt = inp.sim.force_filter
    peak_col = f"peak force, {1e3 * filt:g} ms low-pass [N]" if filt > 0 else "peak force [N]"
    tab = Table(title=title, caption=f"errors in path axes against the reference at the same instant, while on "
                f"the path ({rep.get('reference', 'the waypoints')}); the force limit is checked on the "
                f"{'low-passed' if filt > 0 else 'raw'} force; end distance: end effector to the path's last point "
                f"after the {inp.sim.hold:g} s hold; end reached: within {1e3 * inp.sim.end_tolerance:g} mm "
                "and not stopped", caption_justify="left")
    for col in ("scenario", "along max [mm]", "along rms [mm]", "across max [mm]", "lateral max [mm]",
                peak_col, "force limit hit at [s]", "end reached", "end distance [mm]"):
        tab.add_column(escape(col), justify="left" if col == "scenario" else "right")  # "[mm]" is not markup
    for name, s in rep["scenarios"].items():
        exceeded = f"[red]{s['stopped_at_s']:.2f}[/]" if s["force_limit_exceeded"] else "no"
        tab.add_row(name, f"{1e3 * s['max_along_error_m']:.2f}", f"{1e3 * s['rms_along_error_m']:.2f}",
                    f"{1e3 * s['max_across_error_m']:.2f}", f"{1e3 * s['max_lateral_error_m']:.2f}",
                    f"{s['peak_force_N']:.2f}", exceeded,
                    "[green]yes[/]" if s["reached_end"] else "[red]no[/]", f"{1e3 * s['final_distance_to_end_m']:.2f}")
    out.print(tab)
    for line in sim_mod.verdicts(rep["scenarios"]):
        out.print(line)
    pr = rep["probe"]
    ok = True
    if pr is not None:
        ok = pr["passed"]
        verdict = "[green]agrees[/]" if ok else "[red]DISAGREES[/]"
        out.print(f"static probe ({pr['force_per_axis_N']:g} N along + {pr['force_per_axis_N']:g} N across, "
                  f"{pr['waypoints_probed']}/{pr['waypoints']} waypoints): MuJoCo deflection vs C·F {verdict}, "
                  f"max relative error {100 * pr['max_relative_error']:.2f}% (waypoint {pr['worst_waypoint']}, "
                  f"tolerance {100 * pr['tolerance']:g}%), mean {100 * pr['mean_relative_error']:.2f}%")
        fr = max(pr.get("urdf_joint_friction_set_aside_Nm", [0.0]), default=0.0)
        dm = max(pr.get("urdf_joint_damping_set_aside_Nms_per_rad", [0.0]), default=0.0)
        aside = ([f"friction (up to {fr:g} N·m)"] if fr > 0 else []) + ([f"damping (up to {dm:g} N·m·s/rad)"]
                                                                        if dm > 0 else [])
        if aside:
            out.print(f"the probe sets the URDF's joint {' and '.join(aside)} aside: C·F has neither; the "
                      "scenarios keep them")
        unsettled = pr.get("unsettled_waypoint_indices", [])
        if unsettled:
            from gcss_cli.cli.summary import _spans

            out.print(f"[red]{len(unsettled)} of {pr['waypoints_probed']} probed waypoints never settled[/] within "
                      f"simulate.probe.max_settle = {inp.sim.probe.max_settle:g} s (waypoints "
                      f"{_spans(np.array(unsettled))}): their deflection is not static, so C·F does not apply there")
    out.print("wrote " + ", ".join(str(f) for f in files))
    raise typer.Exit(0 if ok else 1)


@app.command()
@handles_errors
def place(
    task: Annotated[Path, typer.Argument(help="task YAML file with a placement: section")],
    output: Annotated[Path | None, typer.Option("-o", "--output", help="study folder (default: out/<name>-placement)")] = None,
    workers: Annotated[int | None, typer.Option("--workers", min=1, help="local Dask worker processes (default: the machine's cores)")] = None,
    scheduler: Annotated[str | None, typer.Option("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="keep the rows of DIR/placements.csv and solve only the rest")] = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="skip DIR/placements.png and DIR/best/plots/*.png")] = False,
    no_recording: Annotated[bool, typer.Option("--no-recording", help="skip DIR/best/recording.rrd")] = False,
):
    """A placement study: solve the task with its path moved over the grid of its placement: section
    (offsets, rotations about the vertical, stiffness settings), on Dask.

    Writes DIR/placements.csv (one row per placement, streamed), DIR/placements.png (heat map; not with --no-plots),
    DIR/study.json and DIR/best/ (the best placement's usual output folder; its task.yaml is the moved task).
    Exit 0 when some placement meets every check, 1 when none does, 2 on bad input.
    """
    from rich.markup import escape

    from gcss_cli.cli.terminal import console
    from gcss_cli.study.place import run_study
    from gcss_cli.task.schema import load_task

    if workers is not None and scheduler:
        _fail("give --workers (a local cluster) or --scheduler (an existing one), not both")
    spec, _ = load_task(task)
    folder = output or Path("out") / f"{spec.name or task.stem}-placement"
    out = console()
    if spec.placement is not None:  # said before the study starts: a grid larger than meant is seen at once
        from gcss_cli.study.place import grid_size

        out.print(f"{grid_size(spec.placement)} to solve")
    bar, state = None, {}
    if sys.stderr.isatty():
        from rich.console import Console
        from rich.progress import Progress

        bar = Progress(transient=True, console=Console(stderr=True))

    def progress(done: int, total: int, row) -> None:
        if bar is None:
            return
        if not state:
            bar.start()
            state["id"] = bar.add_task("placements", total=total)
        state["passed"] = state.get("passed", 0) + int(row is not None and row.passed)
        bar.update(state["id"], completed=done, description=f"placements ({state['passed']} meet)")

    try:
        study = run_study(task, folder, workers=workers, scheduler=scheduler, resume=resume, plots=not no_plots,
                          recording=not no_recording, progress=progress)
    finally:
        if bar is not None:
            bar.stop()
    n, reach, ok = len(study.rows), len(study.reachable), study.passed
    out.print(f"{n} placements{f' ({study.resumed} resumed)' if study.resumed else ''}: {reach} reachable, "
              f"{len(ok)} meet every check (max axis error ≤ {study.threshold_deg:g}°); {study.seconds:.1f} s")

    def where(r) -> str:
        x, y, z = r.offset
        return (f"placement {r.index} (offset [{x:g}, {y:g}, {z:g}] m, rotated {r.rotation_deg:g}°"
                + (f", {escape(r.setting)}" if r.setting else "") + ")")

    if 0 < len(ok) <= 10:
        out.print("meet: " + "; ".join(where(r) for r in ok))
    b = study.best
    if b is None:
        out.print("[red]no placement is reachable[/]")
    else:
        out.print(f"best: {where(b)}: max axis error {b.axis_error_max_deg:.3g}°, mean {b.axis_error_mean_deg:.3g}°"
                  + (f" → {study.best_folder}" if study.best_folder else ""))
        if study.best_reproduced is False:
            out.print("[red]warning[/]: solving the best placement again gave other axis errors than its row")
    out.print(f"outputs in {folder}: placements.csv, " + ("" if no_plots else "placements.png, ") + "study.json"
              + (", best/" if study.best_folder else ""))
    raise typer.Exit(0 if ok else 1)


@app.command()
@handles_errors
def robots():
    """List the arms gcss loads by robot.name: example-robot-data's fixed-base serial arms, with their
    joints, end-effector frame, URDF velocity limits and where the controller's acceleration and jerk
    limits come from. Any other arm: give its URDF (robot.urdf)."""
    from rich.markup import escape
    from rich.table import Table

    from gcss_cli.cli.terminal import console
    from gcss_cli.control.controller import LIMIT_SOURCES
    from gcss_cli.model.robots import arms

    tab = Table(title="arms by robot.name (example-robot-data)", caption="end effector and joints: gcss's defaults "
                "(robot.end_effector, robot.locked_joints change them); velocity limits: the URDF's; the controller's "
                "acceleration and jerk limits: the vendor's where known, else the task's controller.acceleration_limit "
                "and controller.jerk_limit", caption_justify="left")
    for col in ("name", "joints", "end effector", "velocity limits [rad/s]", "acceleration, jerk"):
        tab.add_column(escape(col))  # rich would read "[rad/s]" as markup and drop it
    for a in arms():
        tab.add_row(a.name, f"{len(a.joint_names)}: {', '.join(a.joint_names)}", a.end_effector,
                    ", ".join("none" if v == float("inf") else f"{v:.4g}" for v in a.velocity_limit),
                    LIMIT_SOURCES.get(a.name, "the task's"))
    console().print(tab)


def main() -> None:
    """The command line (the `gcss` script is `gcss_cli.cli.entry.main`, which also covers its imports)."""
    app(prog_name="gcss")

if __name__ == "__main__":
    main()
