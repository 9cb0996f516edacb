"""Diagnostics of a missed axis (diagnose/): the per-waypoint bound, branch jumps, corners
and exact-axis branches, each recomputable from the output folder."""

from __future__ import annotations

import numpy as np
import pytest

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.evaluate import evaluate
from gcss_cli.core.sweep import problem_at, step_limit
from tests.cases import FAST_LINE_TASK, GENTLE_CORNER_TASK
from tests.conftest import ROOT, write_task


def test_failed_task_reports_the_per_waypoint_bound(tmp_path, runner):
    import json

    from tests.conftest import invoke

    task = write_task(tmp_path, "bolt_pulling", "perp", **{"stiffness.mode": "perpendicular", "trajectory.samples": 15,
                                                            "simulate": None})
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 1
    assert "each waypoint alone can reach" in r.stdout
    rep = json.loads((out / "report.json").read_text())
    bound = np.array(rep["reachable"]["per_waypoint_bound_deg"])
    z = np.load(out / "result.npz")
    np.testing.assert_allclose(z["bound_axis_error_deg"], bound)
    # the bound's own errors are those of its configurations, recomputed
    _, _, res = load_and_resolve(out / "task.yaml")
    np.testing.assert_allclose(evaluate(res, z["bound_q"], z["kj"]).axis_error_deg, bound, atol=1e-6)


@pytest.mark.slow
def test_report_says_where_the_bound_is_not_one_executable_path(tmp_path, runner):
    """Bolt path, perpendicular with the along Kj: the per-waypoint best configurations sit
    on mirror branches (q1 of opposite sign), so the bound's configurations jump by many
    step bounds in the middle; the report says where, recomputable from result.npz."""
    import json

    from tests.conftest import invoke

    task = write_task(tmp_path, "bolt_pulling", "perp", **{"stiffness.mode": "perpendicular", "trajectory.samples": 30,
                                                            "simulate": None})
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 1
    assert "not one executable path" in r.stdout
    big = json.loads((out / "report.json").read_text())["reachable"]["bound_largest_step"]
    z = np.load(out / "result.npz")
    names = list(z["joint_names"])
    i, j = big["from_waypoint"], names.index(big["joint"])
    assert big["joint"] != "panda_joint7"  # the flange joint (rz free) moves nothing that counts
    step = abs(z["bound_q"][i + 1, j] - z["bound_q"][i, j])
    limit = z["velocity_limit"][j] * (z["t"][i + 1] - z["t"][i])
    np.testing.assert_allclose(big["step_rad"], step)
    np.testing.assert_allclose(big["times_step_bound"], step / limit)
    assert big["times_step_bound"] > 5.0  # q1 swaps sign: far more than one waypoint's motion
    # the bound's own errors are those of its configurations
    _, _, res = load_and_resolve(out / "task.yaml")
    np.testing.assert_allclose(evaluate(res, z["bound_q"], z["kj"]).axis_error_deg, z["bound_axis_error_deg"],
                               atol=1e-6)


def test_sharpest_turn_is_taken_next_to_the_misses_only():
    from gcss_cli.diagnose.reachable import DIAGNOSE, sharpest_turn

    ang = np.deg2rad(np.r_[np.zeros(20), np.full(20, 30.0), np.full(20, 33.0)])  # turns of 30° (19→20) and 3°
    desired = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    desired[25] *= -1  # the sign of an axis is irrelevant: no turn there
    bound = np.zeros(60)
    err = np.zeros(60)
    err[[18, 21, 22]] = 5.0  # misses the waypoints alone do not have
    turn = sharpest_turn(desired, err, bound, 1.0)
    assert turn.waypoint == 19 and turn.turn_deg == pytest.approx(30.0) and turn.missed == 3
    bound[[18, 21, 22]] = 4.0  # now the waypoints alone miss too: the robot and Kj, not the corner
    assert sharpest_turn(desired, err, bound, 1.0) is None
    bound[:] = 0.0
    err[:] = 0.0
    err[19 + DIAGNOSE.near_corner + 2] = 5.0  # a miss too far from the corner to be put down to it
    assert sharpest_turn(desired, err, bound, 1.0) is None
    err[41] = 5.0  # next to the 3° turn: below DIAGNOSE.corner_deg
    assert 3.0 < DIAGNOSE.corner_deg and sharpest_turn(desired, err, bound, 1.0) is None


def _turns_deg(desired):
    return np.rad2deg(np.arccos(np.clip(np.abs(np.sum(desired[1:] * desired[:-1], axis=1)), 0, 1)))


def _rounded_corner_points():
    """A 90° vertex, then a 90° bend of 3 cm radius through 12 points 4 mm apart (finer than
    the samples, 11 mm apart)."""
    bend = [[0.49 + 0.03 * float(np.cos(a)), 0.03 + 0.03 * float(np.sin(a)), 0.3] for a in np.linspace(0, np.pi / 2, 12)]
    return [[0.42, -0.05, 0.3], [0.52, -0.05, 0.3], *bend, [0.40, 0.06, 0.3]]


@pytest.mark.parametrize("case", ["vertex", "vertex timed", "rounded"])
def test_the_corner_hint_offers_more_samples_only_where_they_spread_the_turn(tmp_path, case):
    """At a polyline's vertex the desired axis turns within one step however densely the path
    is sampled: on an untimed path (a step bound per waypoint) the corner hint does not offer
    more samples there, and says how far the axis turns in one step at twice them, as the
    task resolved with twice its samples has it; a bend through points finer than the
    samples turns half as much per step at twice them, so there it offers them (a sharp
    vertex elsewhere on the path does not change that). On a timed path, a longer duration
    gives the joints more time for the step."""
    from types import SimpleNamespace

    import yaml
    from rich.console import Console

    from gcss_cli.cli.hints import render_hint
    from gcss_cli.diagnose.hints import failure_hints

    points = _rounded_corner_points() if case == "rounded" else [[0.45, -0.15, 0.3], [0.5, 0.0, 0.3], [0.4, 0.1, 0.3]]
    task = {**GENTLE_CORNER_TASK, "name": "corner",
            "trajectory": {**GENTLE_CORNER_TASK["trajectory"], "samples": 30, "points": points}}
    if case != "vertex timed":
        task["trajectory"].pop("duration")
    path = tmp_path / "corner.yaml"
    path.write_text(yaml.safe_dump(task))
    loaded, _, res = load_and_resolve(path)
    turn = _turns_deg(res.desired)
    if case == "rounded":  # the corner the diagnosis names: on the bend, not at the sharper vertex
        on_bend = np.linalg.norm(res.path.position[:-1] - np.array(points[7]), axis=1) < 0.015
        k = int(np.argmax(np.where(on_bend, turn, -1.0)))
    else:
        k = int(np.argmax(turn))
    diagnosis = SimpleNamespace(axis_turn=SimpleNamespace(turn_deg=float(turn[k]), waypoint=k, missed=2,
                                                          pair_step_bounds=None),
                                exact_branch=None, bound_deg=np.zeros(res.path.n))
    hints = failure_hints(res, loaded.trajectory, [], diagnosis, np.full(res.path.n, 5.0), axis_missed=True)
    corner = next(h for h in hints if h.kind == "corner")
    out = Console(record=True, width=400)
    render_hint(out, corner)
    text = out.export_text()
    if case == "vertex timed":
        assert corner.change == "a longer trajectory.duration" and "or a longer trajectory.duration gives it" in text
        return
    task["trajectory"]["samples"] = 60
    path.write_text(yaml.safe_dump(task))
    dense = _turns_deg(load_and_resolve(path)[2].desired)
    if case == "rounded":
        assert dense.max() > 0.75 * turn[k]  # the sharp vertex elsewhere
        assert corner.change == "more trajectory.samples" and "or more trajectory.samples gives it room" in text, text
        assert corner.facts["turn_deg_twice_samples"] < 0.75 * turn[k]
        return
    twice = dense.max()  # one vertex: the path's sharpest turn is the corner's
    assert corner.facts["turn_deg_twice_samples"] == pytest.approx(twice, abs=1e-9)
    assert twice > 0.75 * turn[k]  # the vertex's turn stays within one step
    assert corner.change is None and "more samples do not" in text and "trajectory.samples" not in text, text
    assert f"{twice:.3g}° at twice the samples" in text


@pytest.mark.slow
def test_report_names_the_corner_where_the_trajectory_misses(tmp_path, runner):
    """Each waypoint alone reaches the axis, but a velocity-bound trajectory cannot turn it by
    10.9° within one waypoint: the report names the corner, recomputable from the desired
    axes in result.npz, and hints at a rounder corner or a longer duration."""
    import json

    import yaml

    from gcss_cli.diagnose.reachable import DIAGNOSE
    from tests.conftest import invoke

    task = tmp_path / "corner.yaml"
    task.write_text(yaml.safe_dump(GENTLE_CORNER_TASK))
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 1
    text = " ".join(r.stdout.split())
    assert "a corner of the path" in text and "a longer trajectory.duration gives it room" in text
    turn = json.loads((out / "report.json").read_text())["reachable"]["sharpest_axis_turn_near_misses"]
    z = np.load(out / "result.npz")
    i = turn["from_waypoint"]
    d = z["desired_axis"]
    assert np.rad2deg(np.arccos(abs(d[i] @ d[i + 1]))) == pytest.approx(turn["turn_deg"], abs=1e-9)
    assert turn["turn_deg"] > DIAGNOSE.corner_deg and f"{turn['turn_deg']:.3g}°" in text
    missed = np.flatnonzero((z["axis_error_deg"] > 1.0) & (z["bound_axis_error_deg"] <= 1.0))
    assert missed.size and np.all(np.abs(missed - i) <= 10)
    # the closest exact-axis configurations there are more than one step bound apart
    k = turn["closest_exact_pair_from_waypoint"]
    assert abs(k - i) <= 1 and turn["closest_exact_pair_step_bounds"] > 1.0
    assert f"at waypoints {k} and {k + 1}" in text and "no executable trajectory holds the axis exactly" in text
    # the step bound grows with the duration: the pair fits within one step at gap × the duration
    needed = turn["closest_exact_pair_needs_duration_s"]
    assert needed == pytest.approx(turn["closest_exact_pair_step_bounds"] * GENTLE_CORNER_TASK["trajectory"]["duration"])
    assert f"of {needed:.3g} s on (now {GENTLE_CORNER_TASK['trajectory']['duration']:.3g} s)" in text


@pytest.mark.slow
def test_closest_exact_pair_is_on_the_axis_and_its_gap_is_recomputable(tmp_path):
    """On GENTLE_CORNER_TASK's path: at the corner the closest configurations holding the
    axis exactly at two neighbouring waypoints are more than a step bound apart; on the
    straight leg they are within one. Both configurations hold the pose and the axis; the
    gap is their largest joint step over its bound."""
    import yaml

    from gcss_cli.diagnose.reachable import closest_exact_pair

    task = tmp_path / "corner.yaml"
    task.write_text(yaml.safe_dump(GENTLE_CORNER_TASK))
    _, _, res = load_and_resolve(task)
    base = track(res)
    gaps, pairs = {}, {}
    for k in (10, 19):
        gap, qa, qb = closest_exact_pair(res, res.kj, k, base.q[k])
        for i, q in ((k, qa), (k + 1, qb)):
            prob = problem_at(res, i, res.kj)
            assert np.abs(prob.constraint(q)).max() < 1e-6
            assert prob.axis_error_deg(q) < 0.01
        lim = step_limit(res, k + 1)
        assert gap == pytest.approx((np.abs(qa - qb)[:6] / lim[:6]).max())  # joint 7 moves nothing held: left out
        gaps[k] = gap
        pairs[k] = (gap, qa, qb)
    assert gaps[10] < 1.0 < gaps[19]
    # the same path over a duration stretched by that gap (and 2 %): the step bound grows with
    # it, and the pair found at 19 fits within one step (what `room_for_exact_pair` tells the user)
    slow = dict(GENTLE_CORNER_TASK, trajectory=dict(GENTLE_CORNER_TASK["trajectory"],
                                                    duration=GENTLE_CORNER_TASK["trajectory"]["duration"] * gaps[19]
                                                    * 1.02))
    task.write_text(yaml.safe_dump(slow))
    _, _, res_slow = load_and_resolve(task)
    _, qa, qb = pairs[19]
    assert (np.abs(qa - qb)[:6] / step_limit(res_slow, 20)[:6]).max() == pytest.approx(1 / 1.02)


@pytest.mark.slow
def test_report_says_how_fast_the_exact_axis_branch_moves_away_from_corners(tmp_path, runner):
    """Where the trajectory misses without a corner to explain it, the report follows the
    configurations that hold the axis exactly over the misses: they hold the pose and the
    axis, their largest step over v_max·Δt is recomputable, and stretched by that factor
    the path's duration brings every step of theirs within the bound; `gcss optimize`
    then passes, as the hint promises."""
    import json

    import yaml

    from gcss_cli.diagnose.reachable import exact_branch_speed
    from tests.conftest import invoke

    task = tmp_path / "line.yaml"
    task.write_text(yaml.safe_dump(FAST_LINE_TASK))
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 1
    text = " ".join(r.stdout.split())
    rep = json.loads((out / "report.json").read_text())["reachable"]
    assert "sharpest_axis_turn_near_misses" not in rep
    branch = rep["exact_axis_branch_over_misses"]
    z = np.load(out / "result.npz")
    missed = np.flatnonzero(z["axis_error_deg"] > 1.0)
    assert branch["from_waypoint"] == missed[0] - 1 and branch["to_waypoint"] == missed[-1]
    assert branch["times_step_bound"] > 1.0 and f"move up to {branch['times_step_bound']:.3g}× the step bound" in text
    # TCP on joint 7's axis, rz free: 6 joints that count, 5 held components, 1 axis condition
    assert branch["exact_axis_set_dims"] == 0 and "isolated points at each waypoint" in text
    duration = FAST_LINE_TASK["trajectory"]["duration"]
    assert branch["needs_duration_s"] == pytest.approx(branch["times_step_bound"] * duration)
    assert f"of {branch['needs_duration_s']:.3g} s on (now {duration:.3g} s)" in text
    # waypoints that miss although each alone meets the threshold, at the velocity limit: the
    # duration hint too, in report.json as in the console
    hints = {h["kind"]: h for h in json.loads((out / "report.json").read_text())["hints"]}
    assert hints["velocity_binds"]["facts"]["waypoints_limited_by_trajectory"] == rep[
        "waypoints_limited_by_trajectory"] > 0 and "the joint velocity limits bind" in text
    assert hints["exact_branch"]["room"]["value"] == pytest.approx(branch["needs_duration_s"])

    _, _, res = load_and_resolve(task)
    found = exact_branch_speed(res, res.kj, z["q"], z["axis_error_deg"], z["bound_axis_error_deg"])
    a, b = found.start, found.end
    for i, q in zip(range(a, b + 1), found.q):
        prob = problem_at(res, i, res.kj)
        assert np.abs(prob.constraint(q)).max() < 1e-6 and prob.axis_error_deg(q) < 1e-3
    ratio = np.abs(np.diff(found.q, axis=0))[:, :6] / np.stack([step_limit(res, i)[:6] for i in range(a + 1, b + 1)])
    assert ratio.max() == pytest.approx(branch["times_step_bound"])  # joint 7 moves nothing held: left out

    slow = dict(FAST_LINE_TASK, trajectory=dict(FAST_LINE_TASK["trajectory"],
                                                duration=round(branch["needs_duration_s"] * 1.02, 3)))
    task.write_text(yaml.safe_dump(slow))
    _, _, res_slow = load_and_resolve(task)
    slow_ratio = ratio * step_limit(res, a + 1)[:6] / step_limit(res_slow, a + 1)[:6]
    assert slow_ratio.max() <= 1.0
    r = invoke(runner, "optimize", task, "-o", tmp_path / "slow", "--no-plots", "--no-recording")
    assert r.exit_code == 0, r.stdout


def test_a_continuous_joints_whole_turn_is_no_jump():
    """Kinova's continuous joints: the same configuration a turn further is the same pose,
    so the bound's configurations that differ by 2π there do not count as a jump."""
    from gcss_cli.diagnose.reachable import branch_jumps

    _, _, res = load_and_resolve(ROOT / "bench" / "tasks" / "kinova_circle.yaml")
    base = track(res)
    continuous = np.flatnonzero(~np.isfinite(res.arm.lower))
    assert continuous.size
    turned = base.q.copy()
    turned[40:, continuous[0]] += 2 * np.pi  # the same poses from waypoint 40 on
    same = branch_jumps(res, base.q)
    jumped = branch_jumps(res, turned)
    assert jumped.count == same.count and jumped.times_bound == pytest.approx(same.times_bound)
    real = base.q.copy()
    real[40:, continuous[0]] += 1.0  # not a whole turn: a real jump of the joint
    assert branch_jumps(res, real).times_bound > 1.0


@pytest.mark.parametrize("binds_at", [[14], [25]])
def test_the_corner_hint_promises_no_room_where_the_clearance_binds_at_its_misses(tmp_path, binds_at):
    """Where the scene's clearance binds at a waypoint near the corner that misses the axis,
    the corner hint names the pair and its waypoints and does not say that a rounder corner
    gives room (on stress task 44 with its scene, when its vertex was still taken for a
    corner, rounding it lost more waypoints);
    a pair that binds at a miss far from the corner leaves the hint as it is."""
    from types import SimpleNamespace

    import yaml
    from rich.console import Console

    from gcss_cli.cli.hints import render_hint
    from gcss_cli.core.verify import Check
    from gcss_cli.diagnose.hints import failure_hints
    from gcss_cli.diagnose.reachable import DIAGNOSE

    task = {**GENTLE_CORNER_TASK, "name": "corner", "trajectory": {**GENTLE_CORNER_TASK["trajectory"], "samples": 30}}
    path = tmp_path / "corner.yaml"
    path.write_text(yaml.safe_dump(task))
    loaded, _, res = load_and_resolve(path)
    k = int(np.argmax(_turns_deg(res.desired)))
    assert (abs(binds_at[0] - k - 0.5) <= DIAGNOSE.near_corner) == (binds_at == [14]), k  # near the corner, or far
    diagnosis = SimpleNamespace(axis_turn=SimpleNamespace(turn_deg=40.0, waypoint=k, missed=1, pair_step_bounds=None),
                                exact_branch=None, bound_deg=np.zeros(res.path.n))
    err = np.zeros(res.path.n)
    err[binds_at] = 5.0
    # the pair binds at a waypoint that meets the axis too: that one is not named
    clearance = Check("collision_clearance_m", True, 0.01, 0.01, "",
                      extra={"binding": [{"pair": "link5–mounting plane", "waypoints": [*binds_at, 0]}]})
    corner = next(h for h in failure_hints(res, loaded.trajectory, [clearance], diagnosis, err, axis_missed=True)
                  if h.kind == "corner")
    out = Console(record=True, width=400)
    render_hint(out, corner)
    text = out.export_text()
    if binds_at == [14]:
        assert corner.facts["clearance_binds"] == {"link5–mounting plane": [14]}
        assert "clearance binds near it too (link5–mounting plane at waypoint 14)" in text, text
        assert "gives it room" not in text and "may not give it room" in text
    else:
        assert "clearance_binds" not in corner.facts and "gives it room" in text and "clearance" not in text


def test_across_the_motion_in_3d_a_single_vertex_asks_no_turn_of_the_axis(tmp_path):
    """Across the motion in 3-D the major axis may lie anywhere in the plane normal to the
    path: at the gentle corner's single vertex the tangent turns sharply, but the common
    normal of both segments lies in both planes, so the report names no corner there (its
    hint would promise room from a slower turn the axis does not need); the same vertex in
    the xy plane is a corner."""
    import yaml

    from gcss_cli.diagnose.reachable import corner_near_misses

    found = {}
    for space in ("xyz", "xy"):
        task = {**GENTLE_CORNER_TASK, "stiffness": {**GENTLE_CORNER_TASK["stiffness"], "space": space}}
        path = tmp_path / f"{space}.yaml"
        path.write_text(yaml.safe_dump(task))
        _, _, res = load_and_resolve(path)
        k = int(np.argmax(_turns_deg(res.desired)))
        assert _turns_deg(res.desired)[k] > 5.0, space  # the tangent turns there
        # missed next to the vertex though each waypoint alone meets it (bound 0.5° < 1°); the
        # bound above the exact one leaves out the closest-exact-pair search
        err, bound = np.full(res.path.n, 0.5), np.full(res.path.n, 0.5)
        err[k + 1] = 5.0
        q = np.repeat(np.asarray(res.arm.q0)[None], res.path.n, axis=0)
        found[space] = corner_near_misses(res, np.asarray(task["stiffness"]["joint"]), q, err, bound)
    assert found["xyz"] is None
    assert found["xy"] is not None and found["xy"].waypoint == k


def test_across_the_motion_in_3d_two_close_bends_ask_the_axis_to_turn():
    """Segments along x, then y for two steps, then z: the lines the normal planes share at
    the two bends are z and x, so within the plane normal to y the axis has to turn by 90°
    over the two steps between them (45° a step), which is a corner; one bend asks for none,
    and a single axis turns as the desired one does."""
    from gcss_cli.diagnose.reachable import sharpest_turn
    from gcss_cli.model.ellipse import required_turns_deg

    x, y, z = np.eye(3)
    desired = np.array([x] * 8 + [y] * 2 + [z] * 8)
    turns = required_turns_deg(desired, in_plane=True)
    np.testing.assert_allclose(turns[8:10], [45.0, 45.0])
    assert np.all(turns[:8] == 0.0) and np.all(turns[10:] == 0.0)
    np.testing.assert_allclose(required_turns_deg(desired, in_plane=False)[[7, 9]], [90.0, 90.0])
    assert not required_turns_deg(np.array([x] * 8 + [y] * 8), in_plane=True).any()
    err, bound = np.zeros(len(desired)), np.zeros(len(desired))
    err[10] = 5.0
    turn = sharpest_turn(desired, err, bound, 1.0, in_plane=True)
    assert turn is not None and turn.turn_deg == pytest.approx(45.0) and turn.waypoint in (8, 9)
