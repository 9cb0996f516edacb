"""Why an `optimize` run failed, printed after its FAIL line: what each waypoint alone could
reach, where the clearance binds, and the hints that apply, each naming a key the task takes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rich.console import Console

    from gcss_cli.api.pipeline import Run
    from gcss_cli.diagnose.hints import Hint, Room


def _coverage_line(out: Console, r: Run) -> None:
    """The first global search's note where its samples could not cover a self-motion manifold."""
    dropped = [st["coverage"] for st in r.optimized.stages if st.get("coverage", {}).get("cells_dropped")]
    if dropped:
        out.print(f"global search: {dropped[0]['note']} (report.json: solver.stages, coverage)")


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
    _coverage_line(out, r)
    if miss:
        _clearance_lines(out, r)
    v = r.resolved.verify
    lost = pose_shortfall(ev, v.max_position_error_m, v.max_orientation_error_rad)
    if lost:
        out.print(lost)
    for hint in r.hints:
        render_hint(out, hint)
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


def render_hint(out: Console, hint: Hint) -> None:
    """A hint of the diagnosis (`diagnose.hints`) in words, one or two lines."""
    f = hint.facts
    if hint.kind == "velocity_binds":
        out.print(f"hint: the joint velocity limits bind (largest step {f['times_step_bound']:.2f}× v_max·Δt); "
                  f"{hint.change} leaves the trajectory more room to reconfigure between waypoints")
    elif hint.kind == "corner":
        missed = "1 waypoint near it misses" if f["missed"] == 1 else f"{f['missed']} waypoints near it miss"
        remedy = (f"or {hint.change} gives it room" if hint.change is not None else
                  "gives it room; more samples do not: the turn stays within one step "
                  f"({f['turn_deg_twice_samples']:.3g}° at twice the samples)")
        turn = (f"hint: the desired axis turns by {f['turn_deg']:.3g}° from waypoint {f['waypoint']} to "
                f"{f['waypoint'] + 1} (a corner of the path), and {missed} although each alone meets the axis")
        binds = f.get("clearance_binds")
        if binds:  # the corner is not the only limit there: nothing is promised of rounding it
            from rich.markup import escape

            from gcss_cli.errors import index_ranges

            where = "; ".join(f"{pair} at waypoint{'s' if len(w) > 1 else ''} {index_ranges(w)}"
                              for pair, w in binds.items())
            out.print(escape(f"{turn}; the scene's clearance binds near it too ({where}), so a rounder corner "
                             f"(more polyline points, an arc) may not give it room: the arm is held at its "
                             f"clearance margin there"), soft_wrap=True)
        else:
            out.print(f"{turn}: it turns only as fast as the joints let it. A rounder corner (more polyline "
                      f"points, an arc) {remedy}")
    elif hint.kind == "corner_pair":
        k = f["waypoint"]
        out.print(f"the configurations that hold the axis exactly at waypoints {k} and {k + 1} "
                  f"(λmax/λmin ≥ {f['min_ratio']:.3g}) "
                  f"are {f['times_step_bound']:.3g}× the step bound apart at the closest found (multi-start): no "
                  f"executable trajectory holds the axis exactly through this corner, unless a closer pair exists")
        if hint.room is not None:
            out.print(f"that pair fits within one step bound from a {_setting(hint.room)}; the steps into and "
                      "out of the corner may need more")
    elif hint.kind == "exact_branch":
        _render_branch(out, hint)
    elif hint.kind == "kj_fixed":
        low, high = f["suggested_bounds"]
        out.print(f"{KJ_HINT}; the fixed Kj's range, stiffness.joint_bounds: [{low:.4g}, {high:.4g}], is a start")


def _setting(room: Room) -> str:
    """'trajectory.duration of 12 s' with the task's value: what a hint's room says."""
    return f"{room.key} of {room.value:.3g} {room.unit} on (now {room.now:.3g} {room.unit})"


def _render_branch(out: Console, hint: Hint) -> None:
    """The exact-axis branch's hint (`diagnose.hints`, kind exact_branch) in words."""
    f = hint.facts
    span = f"from waypoint {f['start']} to {f['end']}"
    step = f"({f['joint']}, waypoint {f['waypoint']} to {f['waypoint'] + 1})"
    isolated = f["set_dims"] == 0
    what = ("the configurations that hold the axis exactly" if isolated else
            "a track through the configurations that hold the axis exactly (each the nearest to the one before)")
    if f["times_step_bound"] <= 1.0:
        out.print(f"{what} {span} {'stay' if isolated else 'stays'} within the step bounds "
                  f"(at most {f['times_step_bound']:.3g}× {step}): the trajectory reaches "
                  f"{'them' if isolated else 'it'} too late")
        return
    out.print(f"hint: away from any corner, {what} {span} {'move' if isolated else 'moves'} up to "
              f"{f['times_step_bound']:.3g}× the step bound {step}: the path is faster there than the joints may "
              f"follow {'them' if isolated else 'it'}, "
              + ("unless another branch is slower (they are isolated points at each waypoint)" if isolated else
                 f"though a slower track may exist (they form a {f['set_dims']}-D set at each waypoint)"))
    if hint.room is not None:
        out.print(f"that {'branch' if isolated else 'track'} fits within the step bounds from a "
                  f"{_setting(hint.room)}" + ("" if isolated else "; a slower track may need less"))
