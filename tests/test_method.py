"""The trajectory method (method.py, global_search.py): properties of what each stage returns."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from gcss_cli.api.pipeline import load_and_resolve, run
from gcss_cli.core.baseline import track
from gcss_cli.core.sweep import greedy
from gcss_cli.strategy import candidates, method
from gcss_cli.strategy.global_search import search
from tests.cases import CORNER_TASK
from tests.conftest import ROOT, invoke, write_task

UR5_KJ = [684.5, 990.1, 998.8, 853.5, 20.0, 51.5]  # the UR5 arc's optimum outruns the wrist around waypoints 11-17


@pytest.fixture(scope="module")
def ur5(tmp_path_factory):
    path = write_task(tmp_path_factory.mktemp("ur5"), "ur5_wiping", **{
        "stiffness.joint": UR5_KJ, "stiffness.joint_bounds": None, "solver": None})
    _, _, res = load_and_resolve(path)
    return res, track(res)


@pytest.mark.slow
def test_global_search_holds_the_pose_and_the_step_bounds_and_beats_the_sweep(ur5):
    res, base = ur5
    sweep = greedy(res, res.kj, base.q[0])
    found = search(res, res.kj, sweep.q)
    ok, why = candidates.executable(res, found.q)
    assert ok, why
    e_sweep = candidates.axis_errors(res, sweep.q, res.kj)
    e_found = candidates.axis_errors(res, found.q, res.kj)
    assert e_found.mean() < e_sweep.mean() - 1.0  # the sweep's branch misses by 18° on average here
    # its per-waypoint best samples hold the pose too (to the samples' tolerance)
    from gcss_cli.model import batch

    b = batch.BatchKinematics(res.arm)(found.best_q)
    h, _ = batch.pose_residual(b, res.path.position, res.path.rotation, res.pose_idx, jacobian=False)
    assert np.abs(h).max() < 1e-5


@pytest.mark.slow
def test_method_meets_the_axis_where_the_sweep_misses_it(ur5):
    res, base = ur5
    out = method.optimize(res, res.kj, base.q[0], baseline_q=base.q)
    e = candidates.axis_errors(res, out.q, res.kj)
    assert e.max() <= res.verify.max_axis_error_deg
    assert candidates.executable(res, out.q)[0]
    sweep = next(s for s in out.stages if s["stage"] == "sweep")
    assert sweep["max_axis_error_deg"] > 10.0 and out.chosen != "sweep"


@pytest.mark.slow
def test_searches_side_by_side_give_what_they_give_one_after_the_other(tmp_path, monkeypatch):
    """Two global searches (seeds 0 and 1): forked beside each other, or in this process one
    after the other (one core), the same stages and the same trajectory; each search's
    stages say which search they belong to."""
    path = write_task(tmp_path, "ur5_wiping", **{"stiffness.joint": UR5_KJ, "stiffness.joint_bounds": None,
                                                 "solver": {"searches": 2}, "trajectory.samples": 14})
    _, _, res = load_and_resolve(path)
    base = track(res)
    monkeypatch.setattr(method, "_cores", lambda: 2)
    forked = method.optimize(res, res.kj, base.q[0], baseline_q=base.q)
    monkeypatch.setattr(method, "_cores", lambda: 1)
    alone = method.optimize(res, res.kj, base.q[0], baseline_q=base.q)
    np.testing.assert_array_equal(forked.q, alone.q)
    assert (forked.chosen, forked.chosen_search) == (alone.chosen, alone.chosen_search)
    assert [{k: v for k, v in s.items() if k != "time_s"} for s in forked.stages] == \
        [{k: v for k, v in s.items() if k != "time_s"} for s in alone.stages]
    assert {s.get("search") for s in forked.stages if s["stage"] == candidates.GLOBAL_STAGE} == {1, 2}


@pytest.mark.slow
def test_result_is_never_worse_than_the_sweep_or_the_baseline_ik(tmp_path):
    """The bolt path across the motion, untimed: the method's result costs no more than the
    paper's sweep (a run of its own with strategy greedy) or the baseline IK trajectory,
    both evaluated independently by verify, and it is executable."""
    from gcss_cli.core.evaluate import evaluate
    from gcss_cli.core.sweep import dp_cost

    changes = {"stiffness.mode": "perpendicular", "trajectory.samples": 30, "trajectory.duration": None,
               "simulate": None}
    r = run(write_task(tmp_path, "bolt_pulling", "global", **changes))
    paper = run(write_task(tmp_path, "bolt_pulling", "greedy", **changes, **{"solver.strategy": "greedy"}))
    limit = r.resolved.verify.max_axis_error_deg
    baseline = evaluate(r.resolved, r.baseline.q, r.kj).axis_error_deg
    cost = dp_cost(r.axis_error_deg, limit).sum()
    assert cost <= dp_cost(paper.axis_error_deg, limit).sum() + 1e-9
    assert cost <= dp_cost(baseline, limit).sum() + 1e-9
    assert r.axis_error_deg.mean() < paper.axis_error_deg.mean() - 10.0  # the sweep's branch is far off here
    checks = {c.name: c for c in r.verification.checks}
    assert checks["joint_step_ratio"].passed and checks["position_error_m"].passed


@pytest.mark.slow
def test_corner_task_is_met_through_the_whole_path_problem(tmp_path):
    """A timed polyline whose desired axis turns by 53° in one waypoint: the per-waypoint
    sweeps miss from the corner on; the whole-path problem turns the axis in time."""
    task = tmp_path / "corner.yaml"
    task.write_text(yaml.safe_dump(CORNER_TASK))
    r = run(task)
    assert r.passed, [c for c in r.verification.checks if not c.passed]
    assert r.optimized.chosen in (candidates.EXACT_STAGE, candidates.NLP_STAGE)


@pytest.mark.slow
def test_a_time_budget_returns_an_executable_trajectory_and_says_so(tmp_path, runner):
    task = write_task(tmp_path, "bolt_pulling", **{"stiffness.mode": "perpendicular", "trajectory.samples": 40,
                                                   "solver.time_limit_s": 0.01, "simulate": None})
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 1
    rep = json.loads((out / "report.json").read_text())
    assert rep["solver"]["time_budget_ended_search"] is True
    assert "time budget" in " ".join(r.stdout.split())
    checks = {c["name"]: c for c in rep["checks"]}
    assert checks["joint_step_ratio"]["passed"] and checks["position_error_m"]["passed"]


@pytest.mark.slow
def test_greedy_strategy_is_the_sweep_alone(ur5):
    res, base = ur5
    from dataclasses import replace

    greedy_res = replace(res, solver=res.solver.model_copy(update={"strategy": "greedy"}))
    out = method.optimize(greedy_res, res.kj, base.q[0], baseline_q=base.q)
    assert [s["stage"] for s in out.stages] == ["sweep"]
    np.testing.assert_array_equal(out.q, greedy(res, res.kj, base.q[0]).q)


def test_a_smooth_curve_has_no_corner_and_a_polyline_kink_is_one():
    from gcss_cli.diagnose.reachable import sharpest_turn

    t = np.linspace(0, 2 * np.pi, 40)  # a coarse sine: the tangent turns by up to ~15° a step, smoothly
    tangent = np.stack([np.ones_like(t), 1.2 * np.cos(t)], axis=1)
    desired = tangent / np.linalg.norm(tangent, axis=1, keepdims=True)
    err, bound = np.full(40, 5.0), np.zeros(40)
    assert sharpest_turn(desired, err, bound, 1.0) is None
    kinked = np.r_[np.tile([1.0, 0.0], (20, 1)), np.tile([0.6, 0.8], (20, 1))]  # a 53° corner from 19 to 20
    turn = sharpest_turn(kinked, err, bound, 1.0)
    assert turn.waypoint == 19 and turn.turn_deg == pytest.approx(53.13, abs=0.01)


@pytest.mark.slow
def test_the_global_search_keeps_the_better_branch_whatever_its_seed():
    # The Panda CSV path of bench/tasks: each waypoint's self-motion manifold is a curve.
    # Carried from pose to pose the samples bunch up, and before they were walked along
    # the curve the search lost the better branch from seeds 0 and 2 (11.6° and 12.6° mean
    # after refinement, against 7.8°)
    folder = ROOT / "bench" / "tasks"
    data = yaml.safe_load((folder / "panda_csv.yaml").read_text())
    means = []
    for seed in (0, 2):
        data["solver"] = {"searches": 1, "seed": seed}
        means.append(float(run(data, base_dir=folder).axis_error_deg.mean()))
    assert max(means) < 9.0, means


def test_the_linking_finds_the_least_cost_path_within_the_step_bounds(ur5):
    """Small random sample sets (no more a waypoint than the linking's `SearchTuning.neighbours`, so every
    pair within the bound is a candidate link; one waypoint with a single sample): the
    dynamic programme's path costs what the cheapest of all step-bounded paths, enumerated,
    costs."""
    import itertools

    from gcss_cli.core.sweep import MOTION_WEIGHT_DEG_PER_RAD, dp_cost
    from gcss_cli.strategy.global_search import SEARCH, _link

    res, _ = ur5
    n, limit = res.arm.n, res.verify.max_axis_error_deg
    rng = np.random.default_rng(3)
    keep = np.ones(n, dtype=bool)
    sizes = [5, 1, 6, 4, 5]
    assert max(sizes) <= SEARCH.neighbours
    limits = [np.full(n, 1.0)] * (len(sizes) - 1)
    samples = [rng.uniform(-0.8, 0.8, (m, n)) for m in sizes]
    errors = [rng.uniform(0.0, 2.0 * limit + 5.0, m) for m in sizes]

    def cost(path):
        c = sum(dp_cost(errors[k][j:j + 1], limit)[0] for k, j in enumerate(path))
        for k in range(1, len(path)):
            step = np.abs(samples[k][path[k]] - samples[k - 1][path[k - 1]])
            if np.any(step > SEARCH.step_margin * limits[k - 1]):
                return np.inf
            c += MOTION_WEIGHT_DEG_PER_RAD * step.sum()
        return c

    best = min(itertools.product(*[range(m) for m in sizes]), key=cost)
    assert np.isfinite(cost(best))  # the instance has a path
    q, _ = _link(res, samples, errors, keep, limits)
    found = tuple(int(np.flatnonzero((samples[k] == q[k]).all(axis=1))[0]) for k in range(len(sizes)))
    assert cost(found) == pytest.approx(cost(best), abs=1e-9)


def _searched(tmp_path, tuning, **changes):
    """The global search on the bolt task with `changes`, from the sweep's trajectory."""
    from gcss_cli.strategy.global_search import SearchTuning

    tmp_path.mkdir()
    _, _, res = load_and_resolve(write_task(tmp_path, "bolt_pulling", **{"trajectory.samples": 12, **changes}))
    base = track(res)
    return search(res, res.kj, greedy(res, res.kj, base.q[0]).q, tuning=SearchTuning(**tuning))


def test_the_global_search_says_whether_its_samples_covered_the_manifolds(tmp_path):
    # five components held by seven joints, one of which (the flange) moves none of them:
    # each waypoint's self-motion is a curve, a few hundred cells of a quarter step bound
    curve = _searched(tmp_path / "a", {})
    assert curve.coverage.dimension == 1
    assert not curve.coverage.as_dict()["cells_dropped"] and curve.coverage.note() == ""
    assert 0 < curve.coverage.cells.max() <= 2500
    # the position alone: the joints that move it less three, a 3-D manifold that takes
    # more cells than a cap of 200 samples can keep
    space = _searched(tmp_path / "b", {"samples": 200}, **{"constraints.pose": ["x", "y", "z"]})
    cov = space.coverage
    assert cov.dimension == 3 and cov.capped >= 1 and int(cov.cells.max()) > 200
    assert cov.as_dict()["cells_dropped"] and cov.as_dict()["note"] == cov.note()
    assert "3-dimensional" in cov.note() and f"{cov.capped} of {len(cov.cells)}" in cov.note()


@pytest.mark.slow
def test_a_failed_task_says_where_the_samples_did_not_cover_the_manifold(tmp_path, runner):
    """The bolt path with only the position held, across the motion with a Kj that misses
    it (alternately stiff and soft joints): a 3-D self-motion manifold at every waypoint,
    more cells than the cap keeps; the console's diagnosis says so, naming the report's key,
    and report.json's global-search stages carry the coverage, with the dimension counted
    by hand (7 joints, the flange's moves no held component, 3 held)."""
    task = write_task(tmp_path, "bolt_pulling", **{"stiffness.mode": "perpendicular", "trajectory.samples": 12,
                                                   "constraints.pose": ["x", "y", "z"], "simulate": None,
                                                   "stiffness.joint": [20, 1200, 20, 1200, 20, 1200, 20]})
    out = tmp_path / "out"
    r = invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording")
    assert r.exit_code == 1
    text = " ".join(r.stdout.split())
    assert "the samples could not cover the 3-dimensional self-motion manifold" in text
    assert "solver.stages, coverage" in text
    stages = [s for s in json.loads((out / "report.json").read_text())["solver"]["stages"] if "coverage" in s]
    assert stages and all(s["coverage"]["manifold_dimension"] == 7 - 1 - 3 for s in stages)
    assert any(s["coverage"]["cells_dropped"] and s["coverage"]["cells_max"] > s["coverage"]["samples_cap"]
               for s in stages)


def test_a_search_that_links_no_path_says_why_with_its_coverage(ur5):
    import time

    from gcss_cli.strategy.global_search import Unlinked

    res, base = ur5
    late = search(res, res.kj, base.q, deadline=time.perf_counter() - 1.0)
    assert isinstance(late, Unlinked) and "time budget" in late.why
    assert late.coverage.as_dict()["sampled_waypoints"] == 0 and not late.coverage.as_dict()["cells_dropped"]
    # every step bound zero: samples exist at every waypoint, but no path links them
    from dataclasses import replace

    frozen = replace(res, solver=res.solver.model_copy(update={"jump_threshold_rad": 1e-9}),
                     path=replace(res.path, timed=False))
    stuck = search(frozen, res.kj, base.q)
    assert isinstance(stuck, Unlinked) and "no linked path" in stuck.why, stuck
    assert stuck.coverage.as_dict()["sampled_waypoints"] == res.path.n


def test_a_candidate_sweep_stops_where_it_loses_the_pose_and_loses_nothing(tmp_path):
    """A sweep run only for a candidate (`stop_off_pose`) stops at the first waypoint whose
    solve does not hold the pose: its solves up to there are the full sweep's, and the full
    sweep would not have been kept (not executable). Where every waypoint holds the pose the
    option changes nothing."""
    _, _, res = load_and_resolve(write_task(tmp_path, "bolt_pulling", **{"trajectory.samples": 20}))
    base = track(res)
    held = greedy(res, res.kj, base.q[0])
    kept = greedy(res, res.kj, base.q[0], stop_off_pose=True)
    assert kept.off_pose is None
    np.testing.assert_array_equal(kept.q, held.q)
    res.path.position[12:] += np.array([1.5, 0.0, 0.0])  # out of the arm's reach from waypoint 12 on
    full = greedy(res, res.kj, base.q[0])
    violation = np.array([w.constraint_violation for w in full.waypoints])
    first = int(np.flatnonzero(violation > res.solver.ctol)[0])
    assert first == 12
    stopped = greedy(res, res.kj, base.q[0], stop_off_pose=True)
    assert stopped.off_pose == (first, pytest.approx(violation[first]))
    np.testing.assert_array_equal(stopped.q[: first + 1], full.q[: first + 1])
    # nothing solved after it: the rest is the stopping waypoint's configuration, no iterations
    assert (stopped.q[first + 1:] == stopped.q[first]).all()
    assert all(w.iterations == 0 for w in stopped.waypoints[first + 1:])
    assert any(w.iterations > 0 for w in full.waypoints[first + 1:])
    ok, why = candidates.executable(res, full.q)
    assert not ok and why.startswith("pose residual"), why
    s = candidates.Search(res, res.kj, None, None)
    assert s.add_sweep("sweep from an exact-axis start", stopped, 0.0) is None and not s.candidates
    assert s.stages[-1].note == (f"not kept: pose residual {violation[first]:.2g} at waypoint 12 "
                                 "(the sweep stopped there)")
