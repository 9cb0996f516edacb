"""Why an `optimize` run failed, printed after its FAIL line: what each waypoint alone could
reach, where the clearance binds, and the hints that apply, each naming a key the task takes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rich.console import Console

    from gcss_cli.api.pipeline import Run
    from gcss_cli.task.path import PathKeys

# a failing timed run whose largest joint step is this close to v_max·Δt gets the duration hint
VELOCITY_BINDS = 0.95


def explain_failure(out: Console, r: Run, miss: str) -> None:
    """Why a run failed, after its FAIL line: what each waypoint alone could reach, where the
    scene's clearance binds, a lost pose, and the hints that apply (each naming a key the task
    takes); `miss` is the axis shortfall's text ("" where the axis was met).
    """
    from gcss_cli.cli.summary import pose_shortfall
    from gcss_cli.output import files as outputs

    ev = r.verification.evaluation
    d = r.diagnosis
    if d is not None and miss:
        rs = outputs.reachable_summary(ev.axis_error_deg, d.bound_deg, r.resolved.verify.max_axis_error_deg,
                                       d.bound_jumps, d.axis_turn, d.corner_room, d.exact_branch,
                                       d.exact_branch_room)
        out.print(f"each waypoint alone can reach: mean {rs['bound_mean_deg']:.3g}°, max {rs['bound_max_deg']:.3g}° "
                  f"(multi-start estimate: the best found, not a proven bound); the trajectory: mean "
                  f"{rs['trajectory_mean_deg']:.3g}°. Above the threshold, "
                  f"{rs['waypoints_limited_by_robot_and_kj']} waypoints are limited by the robot and Kj as far as the "
                  "starts found "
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
        corner_hints(out, r)
        exact_branch_hints(out, r)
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


def _clearance_lines(out: Console, r: Run) -> None:
    """Where the scene's clearance binds (a link at its margin from an obstacle or another
    link) on a trajectory that misses the axis: the pair, its waypoints, the axis error there.
    """
    from rich.markup import escape

    from gcss_cli.errors import index_ranges

    check = next((c for c in r.verification.checks if c.name == "collision_clearance_m"), None)
    if check is None:
        return
    err, limit = r.verification.evaluation.axis_error_deg, r.resolved.verify.max_axis_error_deg
    assert r.resolved.clearance is not None  # the check exists only with a scene's clearance
    for b in check.extra.get("binding", []):
        wp = b["waypoints"]
        above = [i for i in wp if err[i] > limit]
        out.print(escape(f"clearance binds: {b['pair']} at its margin {r.resolved.clearance.margin:g} m at waypoints "
                         f"{index_ranges(wp)}; {len(above)} of them above the axis threshold "
                         f"(up to {max(err[i] for i in wp):.3g}° there)"), soft_wrap=True)


def _keys(r: Run) -> PathKeys:
    """The path's keys for a hint (`task.path.path_keys`): each valid for its type."""
    from gcss_cli.task.path import path_keys

    return path_keys(r.task.trajectory)


def _needs(room: tuple[str, float, float], r: Run) -> tuple[str, str]:
    """(the setting's name for the user, its unit) of a `diagnose.reachable.room_for_steps` result."""
    return ((_keys(r).duration, "s") if room[0] == "duration_s" else ("solver.jump_threshold_rad", "rad"))


def corner_hints(out: Console, r: Run) -> None:
    """The corner next to misses that each waypoint alone meets, and what its closest exact
    pair needs (`Diagnosis.axis_turn`, `Diagnosis.corner_room`).
    """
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
    assert k is not None  # with pair_step_bounds
    out.print(f"the configurations that hold the axis exactly at waypoints {k} and {k + 1} "
              f"(λmax/λmin ≥ {guaranteed_ratio():.3g}) "
              f"are {turn.pair_step_bounds:.3g}× the step bound apart at the closest found (multi-start): no "
              f"executable trajectory holds the axis exactly through this corner, unless a closer pair exists")
    if room is not None:
        what, unit = _needs(room, r)
        out.print(f"that pair fits within one step bound from a {what} of {room[1]:.3g} {unit} "
                  f"on (now {room[2]:.3g} {unit}); the steps into and out of the corner may need more")


def exact_branch_hints(out: Console, r: Run) -> None:
    """How fast the exact-axis configurations move over misses that no corner explains, and
    what fits them (`Diagnosis.exact_branch`, `Diagnosis.exact_branch_room`).
    """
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
