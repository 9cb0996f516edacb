"""Screening placements: the bound is below every trajectory's error, the outcome rule, and
the order the dispatch computes placements in (on an in-process Dask cluster, with the
screens and solves replaced by hand-made results)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.study import dispatch
from gcss_cli.study.grid import Placement, grid, moved_task
from gcss_cli.study.rows import OUTCOMES, PlacementResult
from gcss_cli.study.screen import Screen, bound_setting, dense_bound, screen_resolved, screen_waypoints
from tests.test_place import small_task


def test_screen_waypoints_are_spread_over_the_path_with_both_ends():
    assert screen_waypoints(5) == [0, 1, 2, 3, 4]
    at = screen_waypoints(100)
    assert at[0] == 0 and at[-1] == 99 and len(at) == 12 and max(np.diff(at)) <= 10


@pytest.mark.parametrize("rotation, strategy", [
    (0, "greedy"), (60, "greedy"),
    # the default strategy: sweep, global search, whole-path problem
    pytest.param(0, "global", marks=pytest.mark.slow), pytest.param(60, "global", marks=pytest.mark.slow)])
def test_the_bound_is_below_the_trajectory_at_every_waypoint(rotation, strategy, tmp_path):
    """The dense search at a waypoint is a bound on the axis error there: the optimised
    trajectory is nowhere below it (to the solvers' tolerance where both hold the axis)."""
    d = small_task({"rotation_deg": [rotation]})
    d["solver"] = {"searches": 1} if strategy == "global" else {"strategy": "greedy"}
    d["trajectory"]["samples"] = 6
    task, _, res0 = load_and_resolve(d, base_dir=tmp_path)
    moved = moved_task(task, res0, grid(task.placement)[0])
    from gcss_cli import optimize_task

    run = optimize_task(moved, base_dir=tmp_path)
    res, kj = run.resolved, run.kj
    err = run.axis_error_deg
    rng = np.random.default_rng(0)
    for i in range(res.path.n):
        b = dense_bound(bound_setting(res), kj, i, run.baseline.q[i][None], rng, seeds=300)
        assert b <= err[i] + 1e-6, (i, b, err[i])
    s = screen_resolved(res, kj, track(res).q)
    if s.bound_deg is not None:  # screened out: the trajectory misses there by at least that much
        assert s.bound_deg > res.verify.max_axis_error_deg
        assert not run.passed and err[s.waypoint] >= s.bound_deg - 1e-9


def row(index: int, passed: bool, max_deg: float, screened: str = "solved") -> PlacementResult:
    return PlacementResult(index=index, setting="", offset=(0.0, 0.0, 0.0), rotation_deg=0.0, reachable=True,
                           passed=passed, axis_error_max_deg=max_deg, axis_error_mean_deg=max_deg / 2,
                           screened=screened)


def test_outcome_rule():
    thr = 0.1
    far = Screen(index=0, reachable=False, note="beyond reach")
    maybe = Screen(index=1, reachable=True, estimate_deg=0.05)
    low_bound = Screen(index=2, reachable=True, estimate_deg=0.04, bound_deg=0.08)  # a bound within the threshold
    cannot = Screen(index=3, reachable=True, estimate_deg=5.0, bound_deg=4.0, waypoint=7)
    assert dispatch.outcome(far, thr, None) == "unreachable"
    for best in (None, row(9, True, 0.0), row(9, False, 1.0)):
        assert dispatch.outcome(maybe, thr, best) == "solved"
        assert dispatch.outcome(low_bound, thr, best) == "solved"
    assert dispatch.outcome(cannot, thr, None) == "solved"  # nothing solved yet: it could be the best
    assert dispatch.outcome(cannot, thr, row(9, True, 0.09)) == "bound_fails"
    assert dispatch.outcome(cannot, thr, row(9, False, 3.9)) == "dominated"  # every trajectory ≥ 4.0 > 3.9
    assert dispatch.outcome(cannot, thr, row(9, False, 4.0)) == "solved"  # a tie on max: mean and index decide
    assert set(OUTCOMES) == {"unreachable", "bound_fails", "dominated", "solved"}


# --- the dispatch, with hand-made screens and full solves --------------------------------------

CALLS: list[tuple[str, int]] = []
LOCK = threading.Lock()


def fake_cases(passing: bool) -> dict[int, tuple[Screen, PlacementResult | None]]:
    """Ten placements: 0 unreachable; 1–3 could pass (3 passes when `passing`); 4–9 cannot
    pass, with bounds 1…6° and full results 1.5…6.5° (so once 4 is solved at 1.5°, 5 (2°)
    onwards are dominated)."""
    cases: dict[int, tuple[Screen, PlacementResult | None]] = {0: (Screen(0, False, note="far"), None)}
    for i, est in ((1, 0.09), (2, 0.0), (3, 0.05)):
        cases[i] = (Screen(i, True, estimate_deg=est), row(i, passing and i == 3, 0.05 if passing and i == 3 else 9.0))
    for k, i in enumerate(range(4, 10)):
        cases[i] = (Screen(i, True, estimate_deg=10.0, bound_deg=1.0 + k, waypoint=0), row(i, False, 1.5 + k))
    return cases


def fake_screen(index: int, task: dict, base_dir: str) -> Screen:
    with LOCK:
        CALLS.append(("screen", index))
    return task["cases"][index][0]


def fake_solve(p: Placement, task: dict, base_dir: str) -> PlacementResult:
    with LOCK:
        CALLS.append(("solve", p.index))
    time.sleep(0.2)  # long enough for a result to cancel the solves still queued
    got = task["cases"][p.index][1]
    return PlacementResult(**got.__dict__)


def run_dispatch(monkeypatch, cases, threads: int) -> tuple[list[PlacementResult], list[tuple[str, int]]]:
    from dask.distributed import Client, LocalCluster

    monkeypatch.setattr(dispatch, "screen_placement", fake_screen)
    monkeypatch.setattr(dispatch, "solve_placement", fake_solve)
    CALLS.clear()
    places = [Placement(i, (0.0, 0.0, 0.0), 0.0, None, "") for i in cases]
    emitted: list[PlacementResult] = []
    with LocalCluster(n_workers=1, threads_per_worker=threads, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        dispatch.Dispatch(client, places, [{"cases": cases}] * len(places), ".", f"t{threads}", 0.1,
                          emitted.append).run(list(cases))
    return emitted, list(CALLS)


@pytest.mark.parametrize("passing", [True, False])
def test_dispatch_outcomes_do_not_depend_on_the_workers(monkeypatch, passing):
    cases = fake_cases(passing)
    one, calls = run_dispatch(monkeypatch, cases, threads=1)
    four, _ = run_dispatch(monkeypatch, cases, threads=4)
    assert sorted(r.index for r in one) == list(range(10))  # every placement once
    by = {r.index: r for r in one}
    assert [r.screened for r in sorted(four, key=lambda r: r.index)] == [by[i].screened for i in range(10)]
    assert by[0].screened == "unreachable" and all(by[i].screened == "solved" for i in (1, 2, 3))
    solved = [i for k, i in calls if k == "solve"]
    if passing:  # 3 passes: none of 4–9 can pass or be the best, and none is solved
        assert all(by[i].screened == "bound_fails" and by[i].bound_max_deg == cases[i][0].bound_deg
                   for i in range(4, 10))
        assert sorted(solved) == [1, 2, 3]
    else:  # none passes: 4 (bound 1°) is solved at 1.5°, and every bound above that is dominated
        assert by[4].screened == "solved" and by[4].axis_error_max_deg == 1.5
        assert all(by[i].screened == "dominated" and by[i].axis_error_max_deg is None for i in range(5, 10))
        assert 4 in solved and len(set(solved) & set(range(5, 10))) <= 1  # one may have started before 4 was back
    # streamed: a bound_fails row only after a passing row, the waiting ones in bound order
    order = [r.index for r in one]
    if passing:
        assert order.index(3) < min(order.index(i) for i in range(4, 10))
    else:
        assert [i for i in order if i >= 4] == [4, 5, 6, 7, 8, 9]
