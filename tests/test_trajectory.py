"""Trajectory-level strategy (dp): continuity kept, velocity-bound stretches repaired, honest bounds."""

from __future__ import annotations

import numpy as np
import pytest

from gcss_cli.baseline import track
from gcss_cli.evaluate import evaluate, joint_steps
from gcss_cli.optimize import greedy, optimize, problem_at, step_limit, step_ratios
from gcss_cli.pipeline import load_and_resolve
from gcss_cli.problem import project_to_pose
from gcss_cli.trajectory import _link
from tests.conftest import ROOT, write_task

# A UR5 arc where the optimum moves faster than the wrist's velocity limit around waypoints 11–17
UR5_KJ = [684.5, 990.1, 998.8, 853.5, 20.0, 51.5]


@pytest.fixture(scope="module")
def ur5(tmp_path_factory):
    path = write_task(tmp_path_factory.mktemp("ur5"), "ur5_wiping", **{"stiffness.joint": UR5_KJ,
                                                                         "stiffness.joint_bounds": None,
                                                                         "solver": None})
    _, _, res = load_and_resolve(path)
    return res, track(res)


def _step_ratio(res, q):
    limits = np.stack([step_limit(res, i) for i in range(1, len(q))])
    return float((joint_steps(q) / limits).max())


def test_dp_repairs_where_the_velocity_bound_binds(ur5):
    res, base = ur5
    kj = np.array(UR5_KJ)
    g = greedy(res, kj, base.q[0])
    e_greedy = evaluate(res, g.q, kj).axis_error_deg
    res.task.solver.strategy = "dp"
    heard = []
    d = optimize(res, kj, base.q[0], progress=lambda stage, i, n: heard.append((stage, i, n)))
    e_dp = evaluate(res, d.q, kj).axis_error_deg
    from gcss_cli.trajectory import CORNER_STAGE, REFINE_STAGE, REPAIR_STAGE, SAMPLE_STAGE

    stages = [h[0] for h in heard]
    # the sweep, then the repair this task needs, and the stretch refinement where it still misses
    assert {"optimize", SAMPLE_STAGE, REPAIR_STAGE} <= set(stages) <= {"optimize", CORNER_STAGE, SAMPLE_STAGE,
                                                                        REPAIR_STAGE, REFINE_STAGE}
    assert stages.index(SAMPLE_STAGE) < stages.index(REPAIR_STAGE)
    refine = [(i, n) for stage, i, n in heard if stage == REFINE_STAGE]
    assert not refine or (stages.index(REPAIR_STAGE) < stages.index(REFINE_STAGE) and refine[-1][0] == refine[-1][1])
    assert (SAMPLE_STAGE, res.path.n, res.path.n) in heard  # every waypoint sampled
    assert all(0 <= i <= n for _, i, n in heard)
    assert e_greedy.max() > 3.0  # the greedy sweep lags behind the optimum (5.3° measured)
    assert e_dp.max() < 0.3 * e_greedy.max() and e_dp.max() < 1.0  # 1e-5° measured with this Kj
    assert _step_ratio(res, d.q) <= 1.0 + 1e-6  # still executable
    ev = evaluate(res, d.q, kj)
    assert ev.held_position_error_m.max() < 1e-6


def test_link_switches_only_within_the_step_bound(ur5):
    res, _ = ur5
    n_wp, n = res.path.n, res.arm.n
    far = np.zeros((n_wp, n))
    near = np.zeros((n_wp, n))
    far[:] = 3.0  # never within a step of track 0
    near[n_wp // 2:] = 1e-4  # joins track 0 half way, within a step
    errs = np.stack([np.full(n_wp, 5.0), np.zeros(n_wp), np.r_[np.full(n_wp // 2, 9.0), np.zeros(n_wp - n_wp // 2)]])
    qs = np.stack([np.zeros((n_wp, n)), far, near])
    choice = _link(res, errs, qs)
    assert choice[0] in (0, 1)
    for i in range(1, n_wp):
        a, b = choice[i - 1], choice[i]
        assert np.all(np.abs(qs[a, i - 1] - qs[b, i]) <= step_limit(res, i) + 1e-9)
    assert choice[0] == 1 and np.all(choice == 1)  # the zero-error track is feasible throughout


def test_failed_task_reports_the_per_waypoint_bound(tmp_path, runner):
    import json

    from tests.conftest import invoke

    task = write_task(tmp_path, "bolt_pulling", "perp", **{"stiffness.mode": "perpendicular", "trajectory.samples": 15,
                                                            "simulate": None, "solver.strategy": "tracks"})
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 1
    assert "each waypoint alone can reach" in r.stdout
    rep = json.loads((out / "report.json").read_text())
    bound = np.array(rep["reachable"]["per_waypoint_bound_deg"])
    z = np.load(out / "result.npz")
    np.testing.assert_allclose(z["bound_axis_error_deg"], bound)
    # the bound is seeded with the trajectory itself, so it can never be above it
    assert np.all(bound <= z["axis_error_deg"] + 1e-6)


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


def test_transition_steers_onto_another_track_within_the_step_bound(tmp_path):
    """Two greedy tracks of the bolt task from different first-waypoint optima: steering from
    one onto the other keeps the pose, respects the step bound and records its own solves."""
    from gcss_cli.optimize import start_candidates, sweep
    from gcss_cli.trajectory import _transition

    path = write_task(tmp_path, "bolt_pulling", **{"trajectory.samples": 40, "simulate": None})
    _, _, res = load_and_resolve(path)
    base = track(res)
    starts = start_candidates(res, res.kj, base.q[0], 8)
    assert len(starts) >= 2
    tracks_q = []
    for q_first in starts[:2]:
        q = np.zeros((res.path.n, res.arm.n))
        sweep(res, res.kj, range(res.path.n), q_first, q, {})
        tracks_q.append(q)
    assert np.abs(tracks_q[0][5] - tracks_q[1][5]).max() > 1e-2  # two distinct null-space solutions
    found = _transition(res, res.kj, tracks_q[0], tracks_q[1], start=5)
    assert found is not None
    q, steered, joined = found
    np.testing.assert_array_equal(q[:6], tracks_q[0][:6])
    np.testing.assert_array_equal(q[joined:], tracks_q[1][joined:])
    assert joined > 6 and sorted(steered) == list(range(6, joined))
    for i, w in steered.items():
        np.testing.assert_array_equal(w.q, q[i])
    assert _step_ratio(res, q) <= 1.0 + 1e-6
    assert evaluate(res, q, res.kj).held_position_error_m.max() < 1e-6


def test_bounded_qp_step_matches_brute_force_active_sets():
    """The active-set step of the Gauss–Newton SQP solves the bound-constrained QP exactly:
    compare with the best feasible KKT point over every choice of variables fixed at bounds."""
    import itertools

    from gcss_cli.sqp import _bounded_step, _kkt_step

    rng = np.random.default_rng(11)
    for _ in range(20):
        n, c = 5, 2
        m = rng.standard_normal((n + 2, n))
        h_mat = m.T @ m + 1e-3 * np.eye(n)
        rhs = 3 * rng.standard_normal(n)
        a = rng.standard_normal((c, n))
        q = rng.uniform(-1, 1, n)
        lo, hi = q - rng.uniform(0, 0.5, n), q + rng.uniform(0, 0.5, n)
        h = np.zeros(c)
        dq = _bounded_step(h_mat, rhs, a, h, q, lo, hi)

        def model(d, h_mat=h_mat, rhs=rhs):
            return 0.5 * d @ h_mat @ d - rhs @ d

        best = np.inf
        for choice in itertools.product((None, "lo", "hi"), repeat=n):
            free = np.array([ch is None for ch in choice])
            fixed = np.array([0.0 if ch is None else (lo[i] if ch == "lo" else hi[i]) - q[i]
                              for i, ch in enumerate(choice)])
            if free.sum() < c:
                continue
            d, _ = _kkt_step(h_mat, rhs, a, h, free, fixed)
            if np.all(q + d >= lo - 1e-9) and np.all(q + d <= hi + 1e-9) and np.abs(a @ d).max() < 1e-8:
                best = min(best, model(d))
        assert np.all(q + dq >= lo - 1e-12) and np.all(q + dq <= hi + 1e-12)
        assert np.abs(a @ dq).max() < 1e-8
        assert model(dq) <= best + 1e-9 * (1 + abs(best))


def test_bridge_holds_the_pose_and_the_step_bound_or_refuses(tmp_path):
    """A straight bridge between two tracks: every point on its pose, every step within the
    bound; a bridge too short for the step bound is refused (None)."""
    from gcss_cli.optimize import start_candidates, step_limit, sweep
    from gcss_cli.trajectory import _bridge

    path = write_task(tmp_path, "bolt_pulling", **{"trajectory.samples": 40, "simulate": None})
    _, _, res = load_and_resolve(path)
    base = track(res)
    starts = start_candidates(res, res.kj, base.q[0], 8)
    tracks_q = []
    for q_first in starts[:2]:
        q = np.zeros((res.path.n, res.arm.n))
        sweep(res, res.kj, range(res.path.n), q_first, q, {})
        tracks_q.append(q)
    qa, qb = tracks_q
    need = int(np.ceil((np.abs(qa[10] - qb[20]) / step_limit(res, 15)).max()))
    assert need > 1
    straight = np.array([qa[20], qb[20]])
    found = _bridge(res, res.kj, qa, qb, straight, 20, 10, 30)
    assert found is not None
    q, bridged = found
    np.testing.assert_array_equal(q[:11], qa[:11])
    np.testing.assert_array_equal(q[30:], qb[30:])
    assert sorted(bridged) == list(range(11, 30))
    assert _step_ratio(res, q) <= 1.0 + 1e-6
    assert evaluate(res, q, res.kj).held_position_error_m.max() < 1e-6
    assert _bridge(res, res.kj, qa, qb, straight, 20, 10, 11) is None  # one step cannot cover the distance
    # the coarse way round at waypoint 20: pose held, steps within VIA_STEP_RAD, ends on qb
    from gcss_cli.optimize import problem_at
    from gcss_cli.trajectory import VIA_STEP_RAD, _via_path

    prob = problem_at(res, 20, res.kj)
    way = _via_path(res, prob, qa[20], qb[20])
    assert way is not None
    np.testing.assert_array_equal(way[0], qa[20])
    assert np.abs(way[-1] - qb[20]).max() < 1e-6
    assert np.abs(np.diff(way, axis=0)).max() <= VIA_STEP_RAD + 1e-12
    assert max(np.abs(prob.constraint(w)).max() for w in way) < 1e-6
    found = _bridge(res, res.kj, qa, qb, way, 20, 5, 35)
    assert found is not None and _step_ratio(res, found[0]) <= 1.0 + 1e-6


def test_timed_3d_task_meets_the_axis_where_greedy_misses_it():
    """bench/tasks/xarm7_lift_3d.yaml: every waypoint alone reaches the axis; greedy stays on
    a branch 21–22° off, the default strategy meets 1° everywhere within the URDF velocity
    limits (issue 5's bar for timed 3-D tasks)."""
    from gcss_cli.initial_stiffness import choose_stiffness

    _, _, res = load_and_resolve(ROOT / "bench" / "tasks" / "xarm7_lift_3d.yaml")
    base = track(res)
    kj = choose_stiffness(res, base.q).kj
    e_greedy = evaluate(res, greedy(res, kj, base.q[0]).q, kj).axis_error_deg
    res.task.solver.strategy = "dp"
    d = optimize(res, kj, base.q[0])
    e_dp = evaluate(res, d.q, kj).axis_error_deg
    assert e_greedy.max() > 10.0
    assert e_dp.max() < 1.0
    assert _step_ratio(res, d.q) <= 1.0 + 1e-6
    assert evaluate(res, d.q, kj).held_position_error_m.max() < 1e-6


def test_bound_counts_a_start_that_beats_the_optimum_reached_from_it(tmp_path):
    """Bolt path across the motion, at y = 0: this configuration (found by bench/bound_check.py's
    independent sweep) holds the pose with a 38.0° axis error, while the θ/β optimum reached
    from it has 38.65°: the bound must count the start itself, so it is not above it."""
    from gcss_cli.reachable import waypoint_bound

    task = write_task(tmp_path, "bolt_pulling", "perp", **{"stiffness.mode": "perpendicular", "trajectory.samples": 3,
                                                            "simulate": None})
    _, _, res = load_and_resolve(task)
    swept = np.array([-1.343, 1.76, 2.072, -2.294, -1.374, 1.072, 0.785])  # rad, at waypoint 1 (y = 0)
    prob = problem_at(res, 1, res.kj)
    start = project_to_pose(prob, swept, res.arm.lower, res.arm.upper, steps=20)
    assert np.abs(prob.constraint(start)).max() < 1e-9 and np.all(start <= res.arm.upper)
    bound = waypoint_bound(res, res.kj, [], starts=0, seeds=np.tile(swept, (3, 1)))
    assert bound.best_axis_error_deg[1] <= prob.axis_error_deg(start) + 1e-9
    assert bound.best_axis_error_deg[1] < 38.3  # the optimum reached from it alone: 38.65°


def test_exact_axis_refinement_turns_the_axis_at_a_corner():
    """bench/tasks/panda_polyline_corner.yaml: every waypoint alone reaches the axis, but it
    turns by 106° within two waypoints. The stored trajectory (dp before the exact-axis
    refinement) misses by up to 17° before the corner, every step within v_max·Δt. Holding
    the axis exactly at every waypoint of waypoints 25–59 finds a trajectory that meets it
    everywhere, the pose held, the steps within the bound, and the ellipse no rounder than
    the margin allows; outside the stretch nothing moves."""
    from gcss_cli.ellipse import guaranteed_ratio
    from gcss_cli.trajectory import refine_exact

    _, _, res = load_and_resolve(ROOT / "bench" / "tasks" / "panda_polyline_corner.yaml")
    before = np.loadtxt(ROOT / "tests" / "data" / "panda_polyline_corner_without_exact_axis.csv", delimiter=",")
    e_before = evaluate(res, before, res.kj).axis_error_deg
    assert e_before.max() > 10.0 and _step_ratio(res, before) <= 1.0 + 1e-6
    q = refine_exact(res, res.kj, before, 25, 59, np.ones(res.path.n, dtype=bool))
    assert q is not None
    ev = evaluate(res, q, res.kj)
    assert ev.axis_error_deg.max() < 0.01  # SLSQP holds the axis conditions to about 1e-6: ~0.003° near the margin
    assert _step_ratio(res, q) <= 1.0 + 1e-6
    assert ev.held_position_error_m.max() < 1e-6
    np.testing.assert_array_equal(q[:25], before[:25])
    assert ev.beta[25:].min() >= guaranteed_ratio() * (1 - 1e-6)
    assert ev.beta[25:].min() < 1.5  # it does pass a nearly round ellipse: that is how the axis turns


def test_exact_axis_refinement_refuses_perpendicular_3d(tmp_path, monkeypatch):
    """Across the motion in 3-D the major axis may be anywhere in a plane: no single axis to
    hold, so the refinement refuses before it solves anything; along the motion it solves."""
    from gcss_cli import trajectory

    calls = []
    monkeypatch.setattr(trajectory, "_stretch_slsqp", lambda *a, **k: calls.append(a) or None)
    for mode in ("perpendicular", "along"):
        path = write_task(tmp_path, "insertion_3d", mode, **{"stiffness.mode": mode, "trajectory.samples": 10,
                                                             "stiffness.joint": [100.0] * 7,
                                                             "stiffness.joint_bounds": None, "simulate": None})
        _, _, res = load_and_resolve(path)
        assert trajectory.refine_exact(res, res.kj, track(res).q, 0, 9, np.ones(10, dtype=bool)) is None
        assert len(calls) == (mode == "along")


def test_sharpest_turn_is_taken_next_to_the_misses_only():
    from gcss_cli.reachable import CORNER_DEG, NEAR_CORNER, sharpest_turn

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
    err[19 + NEAR_CORNER + 2] = 5.0  # a miss too far from the corner to be put down to it
    assert sharpest_turn(desired, err, bound, 1.0) is None
    err[41] = 5.0  # next to the 3° turn: below CORNER_DEG
    assert 3.0 < CORNER_DEG and sharpest_turn(desired, err, bound, 1.0) is None


# A timed Panda polyline, gripper down (5 components held), with a gentle corner: the
# desired axis turns by 10.9° from waypoint 19 to 20, faster than the joints can turn it
GENTLE_CORNER_TASK = {
    "name": "gentle-corner", "robot": {"name": "panda"},
    "trajectory": {"type": "polyline", "points": [[0.4517, 0.0512, 0.3548], [0.4029, 0.0004, 0.322],
                                                  [0.3454, -0.1411, 0.2776]],
                   "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60, "duration": 1.681},
    "constraints": {"pose": ["x", "y", "z", "rx", "ry"]},
    "stiffness": {"mode": "perpendicular", "alpha": 10, "space": "xy",
                  "joint": [1200.0, 66.299, 405.321, 1200.0, 20.0, 1200.0, 62.205]},
    "verify": {"max_axis_error_deg": 1.0}}


def test_report_names_the_corner_where_the_trajectory_misses(tmp_path, runner):
    """Each waypoint alone reaches the axis, but a velocity-bound trajectory cannot turn it by
    10.9° within one waypoint: the report names the corner, recomputable from the desired
    axes in result.npz, and hints at a rounder corner or a longer duration."""
    import json

    import yaml

    from gcss_cli.reachable import CORNER_DEG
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
    assert turn["turn_deg"] > CORNER_DEG and f"{turn['turn_deg']:.3g}°" in text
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


def test_closest_exact_pair_is_on_the_axis_and_its_gap_is_recomputable(tmp_path):
    """On GENTLE_CORNER_TASK's path: at the corner the closest configurations holding the
    axis exactly at two neighbouring waypoints are more than a step bound apart; on the
    straight leg they are within one. Both configurations hold the pose and the axis; the
    gap is their largest joint step over its bound."""
    import yaml

    from gcss_cli.reachable import closest_exact_pair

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


# A timed Panda polyline (position held, 1.05 s) whose desired axis turns by 53° from
# waypoint 30 to 31: `tracks` misses from the corner on, though each waypoint alone meets it
CORNER_TASK = {
    "name": "corner", "robot": {"name": "panda"},
    "trajectory": {"type": "polyline", "points": [[0.4998, -0.1995, 0.3507], [0.4348, -0.1187, 0.315],
                                                  [0.5235, -0.0734, 0.2798]],
                   "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60, "duration": 1.051},
    "constraints": {"pose": ["x", "y", "z"]},
    "stiffness": {"mode": "perpendicular", "alpha": 10, "space": "xy",
                  "joint": [1200.0, 942.91, 1200.0, 1200.0, 20.0, 1200.0, 891.518]},
    "verify": {"max_axis_error_deg": 1.0}}


def test_corner_track_holds_the_axis_through_the_corner_and_rejoins_its_target(tmp_path):
    """From the closest pair holding the axis exactly across CORNER_TASK's corner, moved
    towards the target trajectory, the track grown outward holds the axis at every waypoint (ellipse no rounder than the margin), every
    step within v_max·Δt and the pose held; where the target meets the axis one step away it
    is the target, so the ellipse is elongated again away from the corner."""
    import yaml

    from gcss_cli.ellipse import guaranteed_ratio
    from gcss_cli.kinematics import free_joints
    from gcss_cli.optimize import tracks
    from gcss_cli.reachable import closest_exact_pair
    from gcss_cli.trajectory import _exact_track, _pair_toward

    task = tmp_path / "corner.yaml"
    task.write_text(yaml.safe_dump(CORNER_TASK))
    _, _, res = load_and_resolve(task)
    target = tracks(res, res.kj, track(res).q[0], multistart=True).q
    e_target = evaluate(res, target, res.kj).axis_error_deg
    assert e_target[35:].min() > 10.0 and e_target[:25].max() < 1e-3  # misses after the corner only
    gap, qa, qb = closest_exact_pair(res, res.kj, 30, target[30])
    assert gap <= 1.0
    # moved towards the target, still exact at both waypoints and within one step of itself
    far = np.abs(np.r_[qa, qb] - target[30:32].ravel()).max()
    qa, qb = _pair_toward(res, res.kj, 30, qa, qb, target)
    assert np.abs(np.r_[qa, qb] - target[30:32].ravel()).max() < far
    assert np.all(np.abs(qa - qb) <= step_limit(res, 31) * (1 + 1e-9))
    for i, qi in ((30, qa), (31, qb)):
        assert problem_at(res, i, res.kj).axis_error_deg(qi) < 0.01
    q, results = _exact_track(res, res.kj, 30, qa, qb, np.ones(res.path.n, dtype=bool), target, e_target,
                              free_joints(res.arm, res.pose_idx))
    ev = evaluate(res, q, res.kj)
    assert ev.axis_error_deg.max() < 0.01
    assert _step_ratio(res, q) <= 1.0 + 1e-9
    assert ev.held_position_error_m.max() < 1e-6
    assert ev.ratio.min() >= guaranteed_ratio() * (1 - 1e-6)
    assert ev.ratio[30:32].max() < 1.5 and ev.ratio[:10].min() > 1.5  # round at the corner, elongated before it
    back = [i for i, w in results.items() if "back on its track" in w.message]
    assert back and max(back) < 30
    np.testing.assert_array_equal(q[:max(back) + 1], target[:max(back) + 1])


def test_dp_meets_the_axis_through_a_corner_that_tracks_miss(tmp_path):
    """dp on CORNER_TASK: `tracks` misses by up to ~89° after the corner; dp tries the corner
    first and meets 1° at every waypoint within v_max·Δt, recomputed from its joint angles."""
    import yaml

    task = tmp_path / "corner.yaml"
    task.write_text(yaml.safe_dump(CORNER_TASK))
    _, _, res = load_and_resolve(task)
    base = track(res)
    res.task.solver.strategy = "tracks"
    e_tracks = evaluate(res, optimize(res, res.kj, base.q[0]).q, res.kj).axis_error_deg
    from gcss_cli.trajectory import CORNER_STAGE, SAMPLE_STAGE

    res.task.solver.strategy = "dp"
    heard = []
    d = optimize(res, res.kj, base.q[0], progress=lambda stage, i, n: heard.append((stage, i, n)))
    ev = evaluate(res, d.q, res.kj)
    assert (CORNER_STAGE, 1, 1) in heard and all(h[0] != SAMPLE_STAGE for h in heard)  # met before any sampling
    assert e_tracks.max() > 45.0
    assert ev.axis_error_deg.max() <= 1.0 and _step_ratio(res, d.q) <= 1.0 + 1e-9
    assert ev.held_position_error_m.max() < 1e-6
    assert any("grown from a corner" in w.message for w in d.waypoints)


# A timed Panda line, gripper down (5 components held), 0.25 m/s: each waypoint alone holds
# the axis exactly, but near the end the configurations that do move faster than the joints
# may (no corner: the desired axis is the same all along)
FAST_LINE_TASK = {
    "name": "fast-line", "robot": {"name": "panda"},
    "trajectory": {"type": "line", "start": [0.5232, 0.1232, 0.3531], "end": [0.428, -0.1819, 0.2598],
                   "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60, "duration": 1.332},
    "constraints": {"pose": ["x", "y", "z", "rx", "ry"]},
    "stiffness": {"mode": "perpendicular", "alpha": 10, "space": "xy",
                  "joint": [1076.374, 388.428, 612.936, 1200.0, 20.15, 1199.797, 21.842]},
    "verify": {"max_axis_error_deg": 1.0}}


def test_report_says_how_fast_the_exact_axis_branch_moves_away_from_corners(tmp_path, runner):
    """Where the trajectory misses without a corner to explain it, the report follows the
    configurations that hold the axis exactly over the misses: they hold the pose and the
    axis, their largest step over v_max·Δt is recomputable, and stretched by that factor
    the path's duration brings every step of theirs within the bound; `gcss optimize`
    then passes, as the hint promises."""
    import json

    import yaml

    from gcss_cli.reachable import exact_branch_speed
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


# A fast Panda arc (position held, 0.14 m/s round 19 cm of a 7 cm radius): each waypoint
# alone holds the axis exactly; the velocity bounds bind over its last 20 waypoints
FAST_ARC_TASK = {
    "name": "fast-arc", "robot": {"name": "panda"},
    "trajectory": {"type": "circle", "center": [0.50636, -0.13543, 0.31532], "radius": 0.07349,
                   "normal": [-0.10626, -0.47189, -0.87523], "start_angle_deg": 95.1481, "sweep_deg": 188.4149,
                   "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60, "duration": 2.2},
    "constraints": {"pose": ["x", "y", "z"]},
    "stiffness": {"mode": "perpendicular", "alpha": 10, "space": "xy",
                  "joint": [515.331, 96.615, 1017.481, 350.162, 385.019, 20.069, 363.391]},
    "verify": {"max_axis_error_deg": 1.0}}


def test_dp_widens_an_exact_axis_stretch_until_it_meets_the_axis(tmp_path):
    """On FAST_ARC_TASK the linked tracks miss over the last waypoints only; the exact-axis
    stretch around those misses finds nothing, and one widened backwards does: the
    trajectory has to start towards the exact-axis configurations earlier. dp meets the
    axis everywhere, holds the pose, and keeps every step within v_max·Δt."""
    import yaml

    task = tmp_path / "arc.yaml"
    task.write_text(yaml.safe_dump(FAST_ARC_TASK))
    _, _, res = load_and_resolve(task)
    stages = []
    d = optimize(res, res.kj, track(res).q[0], progress=lambda stage, i, n: stages.append(stage))
    ev = evaluate(res, d.q, res.kj)
    assert ev.axis_error_deg.max() <= 1.0
    assert ev.position_error.max() < 1e-6
    assert step_ratios(res, d.q).max() <= 1.0 + 1e-9
    refined = [i for i, w in enumerate(d.waypoints) if w.message.startswith("refined with its stretch (the axis held")]
    assert refined and refined[0] < res.path.n - 20  # more than the stretch the misses alone would give
