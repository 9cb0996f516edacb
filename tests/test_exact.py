"""Exact-axis configurations (strategy/exact.py) and the method's stages built on them,
on the xArm7 holding only the tool position with the 3-D ellipsoid along the motion."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import gcss_cli
from gcss_cli import host
from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.model import batch, ellipse
from gcss_cli.strategy import candidates, exact
from tests.conftest import ROOT

# a Kj at which the two stiffest directions cross on part of waypoint 0's self-motion
XARM_KJ = np.array([854.2, 1187.9, 56.2, 543.3, 97.2, 20.7, 63.1])
TASK = {"name": "xarm7-position", "robot": {"name": "xarm7"},
        "trajectory": {"type": "line", "start": [0.1872, -0.2613, 0.2106], "offset": [0.0162, 0.136, 0.0911],
                       "samples": 6, "duration": 0.5},
        "constraints": {"pose": ["x", "y", "z"]},
        "stiffness": {"mode": "along", "alpha": 5, "space": "xyz", "joint": XARM_KJ.tolist()}}


@pytest.fixture(scope="module")
def xarm():
    return load_and_resolve(TASK)[2]


def test_exact_starts_hold_the_pose_and_the_axis_with_a_distinct_major_axis(xarm):
    res = xarm
    starts = exact.exact_starts(res, XARM_KJ, [], count=4, seed=0)
    assert starts, "some random start reaches a configuration that holds the axis"
    q = np.stack(starts)
    b = batch.BatchKinematics(res.arm)(q)
    # recomputed from the kinematics: the position held, the axis along the motion, and the
    # two largest stiffnesses apart by the ratio the conditions keep (no crossing)
    np.testing.assert_allclose(b.position, np.broadcast_to(res.path.position[0], (len(q), 3)), atol=1e-8)
    js = b.jv[:, batch.select_rows(res.sel)]
    e = ellipse.decompose(ellipse.compliance(js, XARM_KJ))
    assert np.all(ellipse.axis_error_deg(js, XARM_KJ, res.desired[0], "along") < 1e-4)
    assert np.all(ellipse.major_ratio(e) >= ellipse.MAJOR_RATIO * (1 - 1e-6))
    assert all(np.abs(a - c).max() > exact.SAME_START_RAD for i, a in enumerate(starts) for c in starts[:i])


def test_the_exact_conditions_aim_at_the_tasks_major_ratio(xarm):
    """At this Kj the default start's λ1/λ2 is held at the conditions' 1.01 (the condition is
    active); a task asking 1.03 (`verify.min_major_ratio`) gets a start that reaches 1.03,
    recomputed from the kinematics; asking 1 (accept any) still aims at MAJOR_RATIO."""
    from dataclasses import replace

    def ratios(res):
        starts = exact.exact_starts(res, XARM_KJ, [], count=4, seed=0)
        assert starts
        js = batch.BatchKinematics(res.arm)(np.stack(starts)).jv[:, batch.select_rows(res.sel)]
        return ellipse.major_ratio(ellipse.decompose(ellipse.compliance(js, XARM_KJ)))

    asks = replace(xarm, verify=xarm.verify.model_copy(update={"min_major_ratio": 1.03}))
    anything = replace(xarm, verify=xarm.verify.model_copy(update={"min_major_ratio": 1.0}))
    assert asks.major_ratio == 1.03 and anything.major_ratio == ellipse.MAJOR_RATIO
    assert ratios(xarm).min() < 1.03 <= ratios(asks).min() * (1 + 1e-6)


def test_perpendicular_in_3d_holds_the_axis_within_the_plane():
    # perpendicular in 3-D: the major axis anywhere in the plane normal to the motion, distinct
    res = load_and_resolve({**TASK, "stiffness": {**TASK["stiffness"], "mode": "perpendicular"}})[2]
    starts = exact.exact_starts(res, XARM_KJ, [res.arm.q0], count=4, seed=0)
    assert starts, "some start reaches a configuration whose major axis is normal to the motion"
    b = batch.BatchKinematics(res.arm)(np.stack(starts))
    np.testing.assert_allclose(b.position, np.broadcast_to(res.path.position[0], (len(starts), 3)), atol=1e-8)
    js = b.jv[:, batch.select_rows(res.sel)]
    e = ellipse.decompose(ellipse.compliance(js, XARM_KJ))
    assert np.all(np.abs(e.major @ res.desired[0]) < 1e-6)
    assert np.all(ellipse.axis_error_deg(js, XARM_KJ, res.desired[0], "perpendicular") < 1e-4)
    assert np.all(ellipse.major_ratio(e) >= ellipse.MAJOR_RATIO * (1 - 1e-6))


def test_exact_step_is_none_where_no_axis_can_be_held(xarm):
    # a ratio of the two largest stiffnesses no configuration reaches: the solve says none
    q0 = exact.exact_starts(xarm, XARM_KJ, [], count=4, seed=0)[0]
    assert exact.exact_step(xarm, XARM_KJ, 0, q0, q0) is not None
    assert exact.exact_step(xarm, XARM_KJ, 0, q0, q0, ratio=1e3) is None


def test_one_blas_thread_inside_the_block_only():
    from threadpoolctl import threadpool_info

    before = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
    with host.one_blas_thread():
        assert all(p["num_threads"] == 1 for p in threadpool_info() if p["user_api"] == "blas")
    assert [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"] == before


JOINTS = """
import json, sys
import gcss_cli
r = gcss_cli.optimize_task(json.loads(sys.argv[1]))
print(json.dumps(r.q.tolist()))
"""


@pytest.mark.slow
@pytest.mark.parametrize("threads", ["1", "2"])
def test_same_joints_with_one_and_two_blas_threads(threads):
    task = {**TASK, "trajectory": {**TASK["trajectory"], "samples": 20, "duration": 2.0},
            "stiffness": {k: v for k, v in TASK["stiffness"].items() if k != "joint"} | {"joint_bounds": [20, 1200]}}
    env = {**os.environ, "OPENBLAS_NUM_THREADS": threads, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", JOINTS, json.dumps(task)], env=env, capture_output=True, text=True,
                         check=True, cwd=ROOT)
    here = gcss_cli.optimize_task(task).q  # this process: pytest's BLAS setting
    np.testing.assert_allclose(np.array(json.loads(out.stdout)), here, atol=1e-9, rtol=0)


def test_axis_turn_is_the_major_axis_derivative_by_finite_differences(xarm):
    from gcss_cli.core.evaluate import axis_turn_deg

    res = xarm
    q = exact.exact_starts(res, XARM_KJ, [], count=4, seed=0)[0]
    rows = batch.select_rows(res.sel)
    kin = batch.BatchKinematics(res.arm)

    def major(x):
        return ellipse.decompose(ellipse.compliance(kin(x[None]).jv[0, rows], XARM_KJ)).major

    u0, h = major(q), 1e-6
    cols = []
    for j in range(res.arm.n):
        dq = np.zeros(res.arm.n)
        dq[j] = h
        up, um = major(q + dq), major(q - dq)
        cols.append((up * np.sign(up @ u0) - um * np.sign(um @ u0)) / (2 * h))
    expected = np.rad2deg(np.linalg.norm(np.stack(cols, axis=1), ord=2) * 1e-3)
    assert axis_turn_deg(res, q[None], XARM_KJ)[0] == pytest.approx(expected, rel=1e-4)


def test_verify_checks_the_ratio_of_the_two_largest_stiffnesses_where_asked(xarm):
    """λ1/λ2 at every waypoint in the summary; the check `major_ratio` by default at the ratio the
    exact-axis conditions ask, passing with a limit 1 % below the ratio found and failing 1 % above it."""
    from dataclasses import replace

    from gcss_cli.core.verify import verify

    q0 = exact.exact_starts(xarm, XARM_KJ, [], count=4, seed=0)[0]
    q = np.repeat(q0[None], xarm.path.n, axis=0)
    js = batch.BatchKinematics(xarm.arm)(q[:1]).jv[:, batch.select_rows(xarm.sel)]
    ratio = float(ellipse.major_ratio(ellipse.decompose(ellipse.compliance(js, XARM_KJ)))[0])
    ver = verify(xarm, q, XARM_KJ)
    summary = ver.evaluation.summary()["major_ratio"]  # reported at every waypoint
    assert summary["per_waypoint"][0] == pytest.approx(ratio, rel=1e-9) and len(summary["per_waypoint"]) == len(q)
    for limit, passed in ((max(1.0, ratio * 0.99), True), (ratio * 1.01, False)):
        res = replace(xarm, verify=xarm.verify.model_copy(update={"min_major_ratio": limit}))
        check = next(c for c in verify(res, q, XARM_KJ).checks if c.name == "major_ratio")
        assert check.passed is passed and check.value == pytest.approx(ratio, rel=1e-9)
    # the exact-axis start holds λ1/λ2 at the ratio asked to the solver's tolerance (a hair
    # below 1.01): verify's check, by default at that ratio, passes it
    default = next(c for c in ver.checks if c.name == "major_ratio")
    assert ratio == pytest.approx(ellipse.MAJOR_RATIO, rel=1e-9)
    assert default.limit == ellipse.MAJOR_RATIO and default.passed


@pytest.mark.slow
def test_position_held_xarm7_is_met_by_a_sweep_from_an_exact_axis_start():
    """bench/tasks/xarm7_position_3d_a.yaml: the sweep from the IK solution misses (1.6° at
    most); a sweep from a configuration holding the axis exactly at waypoint 0 meets it,
    before any global search."""
    out = gcss_cli.optimize_task(ROOT / "bench" / "tasks" / "xarm7_position_3d_a.yaml")
    stages = [st["stage"] for st in out.optimized.stages]
    assert out.optimized.chosen == candidates.EXACT_START_STAGE and candidates.GLOBAL_STAGE not in stages
    assert out.optimized.stages[0]["max_axis_error_deg"] > 1.0  # the plain sweep misses
    res = out.resolved
    js = batch.BatchKinematics(res.arm)(out.q).jv[:, batch.select_rows(res.sel)]
    error = ellipse.axis_error_deg(js, np.broadcast_to(out.kj, out.q.shape), res.desired, res.mode)
    assert out.passed and error.max() <= res.verify.max_axis_error_deg
    ok, why = candidates.executable(res, out.q)
    assert ok, why


def test_a_waypoint_whose_major_axis_is_not_distinct_does_not_meet_the_axis(xarm):
    """A 3-D 'along' candidate is judged on λ1/λ2 too. `distinct_axes` against the stiffness
    matrix's eigenvalues (numpy's eigvalsh of (J Kj⁻¹ Jᵀ)⁻¹) at waypoint optima from random
    starts (a few end where the two stiffest directions cross) and at an exact-axis start
    (held at the ratio asked, to the solver's tolerance); a candidate kept by `Search.add`
    carries the same judgement; and one whose axis error is within the threshold at a
    crossing neither settles the search nor wins over a costlier one that meets the task."""
    from gcss_cli.core.sweep import greedy, problem_at, solve_waypoint

    res = xarm
    rng = np.random.default_rng(4)
    prob = problem_at(res, 0, XARM_KJ)
    lo, hi = np.maximum(res.arm.lower, -np.pi), np.minimum(res.arm.upper, np.pi)
    start = exact.exact_starts(res, XARM_KJ, [], count=4, seed=0)[0]
    q = np.stack([solve_waypoint(prob, rng.uniform(lo, hi), res.arm.lower, res.arm.upper, res.solver).q
                  for _ in range(8)] + [start])

    def ratios(q):
        js = batch.BatchKinematics(res.arm)(q).jv[:, batch.select_rows(res.sel)]
        lam = np.linalg.eigvalsh(np.linalg.inv(js @ np.diag(1 / XARM_KJ) @ js.transpose(0, 2, 1)))
        return lam[:, 2] / lam[:, 1]

    want = ratios(q) >= res.verify.min_major_ratio * (1 - 1e-6)
    assert want[-1] and not want.all(), ratios(q)  # the exact start counts; some optima are at a crossing
    np.testing.assert_array_equal(candidates.distinct_axes(res, q, XARM_KJ), want)
    s = candidates.Search(res, XARM_KJ, None, None)
    swept = s.add("sweep", greedy(res, XARM_KJ, start).q, 0.0)
    assert swept is not None
    np.testing.assert_array_equal(swept.distinct, ratios(swept.q) >= res.verify.min_major_ratio * (1 - 1e-6))
    n = res.path.n
    path = swept.q
    crossing = candidates.Candidate("a", path, np.zeros(n), distinct=np.arange(n) != 2)  # error 0, crossing at 2
    meeting = candidates.Candidate("b", path, np.full(n, 0.05), distinct=np.ones(n, bool))
    s.candidates = [crossing]
    assert s.cost(crossing) < s.cost(meeting) and not s.meets(crossing) and not s.settled()
    s.candidates.append(meeting)
    assert s.best() is meeting and s.settled()


def _branch_reach(targets: np.ndarray, width: float):
    """A waypoint solve on a 1-joint toy: from a start within `width` of waypoint i's target
    it reaches the target, from elsewhere nothing; the calls are counted."""
    calls = []

    def reach(i, start):
        calls.append(i)
        return targets[i].copy() if abs(float(start[0]) - float(targets[i][0])) < width else None
    return reach, calls


def test_each_reached_spreads_a_solution_along_its_branch():
    """Where a waypoint's own sample is off its branch, the neighbours' solutions reach it by
    continuation, from whichever side its branch goes on; a waypoint no start reaches answers no."""
    n_wp = 12
    branch = np.linspace(0.0, 1.1, n_wp)[:, None]  # the branch moves 0.1 a waypoint
    error = np.zeros(n_wp)
    error[5:8] = [5.0, 9.0, 7.0]  # their samples, 3 off the branch, miss

    def off(b):
        q = b.copy()
        q[5:8] += 3.0
        return q

    reach, calls = _branch_reach(branch, 0.15)
    assert exact.each_reached(off(branch), error, 1.0, reach)
    assert calls[0] == 6  # the worst first, from its own sample
    # the branch jumps between waypoints 4 and 5: only the walk from the right reaches 5–7
    jumps = branch.copy()
    jumps[:5] -= 1.0
    reach, _ = _branch_reach(jumps, 0.15)
    assert exact.each_reached(off(jumps), error, 1.0, reach)
    # waypoint 6 alone, apart from both neighbours: no start reaches it…
    apart = branch.copy()
    apart[6] += 1.0
    reach, _ = _branch_reach(apart, 0.15)
    assert not exact.each_reached(off(apart), error, 1.0, reach)
    # …but a further start on its branch does
    assert exact.each_reached(off(apart), error, 1.0, reach, starts=[apart[6]])


def test_each_reached_starts_from_the_least_error_while_no_waypoint_meets():
    """With every sample above the threshold, a waypoint its own sample misses is reached by
    continuation from the waypoint of least error once that one is met; where that one's
    own sample misses too, the answer is no after the two."""
    n_wp = 8
    branch = np.linspace(0.0, 0.7, n_wp)[:, None]
    q = branch.copy()
    q[3] += 3.0
    error = np.full(n_wp, 5.0)
    error[3] = 9.0
    reach, calls = _branch_reach(branch, 0.15)
    assert exact.each_reached(q, error, 1.0, reach)
    assert calls[0] == 3
    error[5] = 2.0  # the least error: the continuation's start
    reach, calls = _branch_reach(branch, 0.15)
    assert exact.each_reached(q, error, 1.0, reach)
    assert calls[:4] == [3, 5, 4, 3]  # 3 alone, the seed 5, then 5 → 4 → 3
    reach, calls = _branch_reach(branch, 0.15)
    assert not exact.each_reached(branch + 3.0, error, 1.0, reach)
    assert calls == [3, 5]


def test_a_given_pair_that_holds_the_axis_bounds_the_closest_pair(xarm):
    """The closest exact pair is never farther apart than a pair it is given that holds the
    axis at both waypoints, even with no other start; what it returns holds the pose and the axis."""
    from dataclasses import replace

    from gcss_cli.core.sweep import problem_at, step_limit
    from gcss_cli.diagnose.reachable import DIAGNOSE, closest_exact_pair
    from gcss_cli.model.kinematics import free_joints

    qa = exact.exact_starts(xarm, XARM_KJ, [], count=4, seed=0)[0]
    qb = exact.exact_step(xarm, XARM_KJ, 1, qa + 0.3, qa + 0.3)
    assert qb is not None
    scale = np.where(free_joints(xarm.arm, xarm.pose_idx), np.inf, step_limit(xarm, 1))
    given = float(np.max(np.abs(qa - qb) / scale))
    found = closest_exact_pair(xarm, XARM_KJ, 0, qa, tuning=replace(DIAGNOSE, pair_starts=0), pairs=[(qa, qb)])
    assert found is not None and found[0] <= given + 1e-9
    for i, q in ((0, found[1]), (1, found[2])):
        prob = problem_at(xarm, i, XARM_KJ)
        assert np.abs(prob.constraint(q)).max() < 1e-6 and prob.axis_error_deg(q) < 0.01
