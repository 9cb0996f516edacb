"""The trajectory method: a per-waypoint sweep, and where it misses, a global search
refined as one whole-path problem.

1. **Sweep** (`core.sweep.greedy`, the paper's scheme): each waypoint's optimum, warm-
   started from the previous one, within the step bounds. When it meets the axis
   threshold everywhere, it is the result (most feasible tasks end here, in well under a
   millisecond a waypoint).
2. **Global search** (`global_search.search`): dense samples of every waypoint's
   self-motion manifold, linked by dynamic programming into the trajectory of least
   total axis error whose every step is within its bound (over each sample's nearest
   predecessors). It picks the branch of the
   null space, and the switches between branches, that a local method cannot see.
3. **Whole-path problem with the axis held exactly** (`wholepath.solve`), where each
   waypoint alone can hold the axis: all configurations at once, the pose held and the
   axis held exactly at every waypoint, every step within its bound, β the objective.
4. **Sweep along it**, where every waypoint can meet the axis and step 3 did not meet
   the threshold: the per-waypoint solves again, each started from the global search's
   configuration, so they converge on the branch it chose (they polish a search that
   meets the threshold, and start step 5 there).
5. **Whole-path problem**, where the best so far still misses: minimising the axis error
   summed over the path (then β), from the best candidate (in the searches after the
   first, the best of the search's own).

Steps 2–5 run `res.solver.searches` times from different random seeds (the global
search is randomised, and on hard tasks which branch it starts the refinements on
decides the result), side by side in forked processes where there are cores.

Every candidate — the sweep, the baseline IK trajectory when it is executable, the
global searches and their refinements — holds the pose and keeps its steps within
the bounds; the result is one that meets the axis everywhere where one does
(`Search.meets`), else the one of least total cost (`core.sweep.dp_cost`), so it is never
worse than any of them. An optional time budget stops the search early with the
best candidate so far. The candidates and their checks are `candidates`; the sweeps
from exact-axis starts and the whole-path refinements are `refiners`.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from dataclasses import replace

import numpy as np

from gcss_cli import host
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import Optimized, greedy
from gcss_cli.strategy import refiners
from gcss_cli.strategy.candidates import (
    BASELINE_STAGE,
    EXACT_STAGE,
    EXACT_START_STAGE,
    GLOBAL_STAGE,
    GUIDED_STAGE,
    NLP_STAGE,
    SWEEP_STAGE,
    Candidate,
    Progress,
    Search,
    Stage,
    axis_errors,
    axis_frames,
)
from gcss_cli.strategy.global_search import SEARCH, SearchTuning


def optimize(res: Resolved, kj: np.ndarray, q_start: np.ndarray, baseline_q: np.ndarray | None = None,
             progress: Progress | None = None, without: frozenset[str] = frozenset(),
             sampling: SearchTuning = SEARCH) -> Optimized:
    """The trajectory of the task (see the module's docstring).

    Args:
        res: the resolved task; `res.solver.time_limit_s` bounds the search.
        kj: joint stiffness (n,) [N·m/rad].
        q_start: the sweep's start at the first waypoint (n,) [rad].
        baseline_q: the baseline IK trajectory (N,n) [rad], a candidate when executable.
        progress: progress(stage, done, total) hears of every stage.
        without: stages to leave out (`candidates.STAGES`; for ablation studies,
            bench/studies/ablation.py).
        sampling: the global search's tuning (`global_search.SearchTuning`).

    Returns:
        The best candidate, with the sweep's per-waypoint statistics and every stage's record.
    """
    t_start = time.perf_counter()
    limit_s = res.solver.time_limit_s
    s = Search(res, kj, None if limit_s is None else t_start + limit_s, progress, sampling=sampling)
    sweep = greedy(res, kj, q_start, s.stage_progress(SWEEP_STAGE))
    s.add(SWEEP_STAGE, sweep.q, t_start)
    done = s.settled()
    if res.solver.strategy == "greedy" or done:
        return _result(s, sweep)
    if baseline_q is not None and BASELINE_STAGE not in without:
        s.add(BASELINE_STAGE, baseline_q, time.perf_counter())
    starts = refiners.exact_start_sweeps(s, sweep, baseline_q) if EXACT_START_STAGE not in without else []
    if EXACT_STAGE not in without and not s.settled():
        refiners.exact_from_sweeps(s, starts)
    if s.settled():
        return _result(s, sweep)
    return _result(s, sweep, _searches(s, sweep, without))


def _cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


# each waypoint's best sample of a global search: (error [deg] (N,), configuration (N,n) [rad])
Samples = tuple[np.ndarray, np.ndarray]
# what one search gave: its candidates, its stages, its best samples, whether the budget ended it
SearchResult = tuple[list[Candidate], list[Stage], Samples | None, bool]

# in a forked search's process: what it searches from, given to the pool as its initializer's
# arguments (`_receive`; the fork inherits them, nothing is pickled)
_RECEIVED: tuple[Search, Optimized, frozenset[str]] | None = None


def _receive(base: Search, sweep: Optimized, without: frozenset[str]) -> None:
    """The pool's initializer: keep the searches' common start in this (forked) process."""
    global _RECEIVED
    _RECEIVED = (base, sweep, without)


def _search_alone(base: Search, sweep: Optimized, index: int, without: frozenset[str],
                  progress: Progress | None = None) -> SearchResult:
    """Search `index` (0, 1, …; random seed `solver.seed` + index) on a copy of `base` (the
    sweep's and the baseline's candidates only, so every search sees the same start
    wherever it runs): (its candidates, its stages, its best samples, whether the budget
    ended it).
    """
    s = replace(base, candidates=list(base.candidates), stages=[], progress=progress, search=index + 1)
    best = _search(s, sweep, base.res.solver.seed + index, without)
    return s.candidates[len(base.candidates):], s.stages, best, s.budget_ended


def _search_forked(index: int) -> SearchResult:
    """Search `index` in a forked process, from the start its pool was given (`_receive`)."""
    assert _RECEIVED is not None  # set by the pool's initializer
    base, sweep, without = _RECEIVED
    return _search_alone(base, sweep, index, without)


def _searches(s: Search, sweep: Optimized, without: frozenset[str]) -> np.ndarray | None:
    """Every search of `res.solver.searches`, each with its refinements from the same
    start; their candidates join `s`. The searches after the first run in forked processes
    beside it, as many at once as there are cores beyond this one; with one core, no fork
    or in a daemonic worker process, one after the other (the same result either way).
    Returns each waypoint's lowest-error sample over the searches (N,n) [rad], None when
    none found a linked path.
    """
    count = s.res.solver.searches
    side = min(count - 1, _cores() - 1)
    # a daemonic process (a Dask or multiprocessing worker) may not start processes of its own
    if side > 0 and host.fork_available() and not multiprocessing.current_process().daemon:
        # the forked searches end with this process, and at once when it is interrupted
        pool = host.forked_pool(side, initializer=_receive, initargs=(s, sweep, without), start=None)
        with host.stopped_with(pool):
            jobs = [host.submit_forking(pool, _search_forked, index) for index in range(1, count)]
            results = [_search_alone(s, sweep, 0, without, s.progress)] + [job.result() for job in jobs]
    else:
        results = [_search_alone(s, sweep, index, without, s.progress if index == 0 else None)
                   for index in range(count)]
    for candidates, stages, _, ended in results:
        s.candidates += candidates
        s.stages += stages
        s.budget_ended |= ended
    found = [r[2] for r in results if r[2] is not None]
    if not found:
        return None
    pick = np.argmin(np.stack([error for error, _ in found]), axis=0)  # per waypoint, the search of least error
    return np.stack([found[k][1][i] for i, k in enumerate(pick)])


def _search(s: Search, sweep: Optimized, seed: int, without: frozenset[str]) -> Samples | None:
    """One global search (random seed `seed`) and the stages that refine it; their
    candidates join `s`. Returns each waypoint's best sample (error [deg] (N,),
    configuration (N,n)), None when it found no linked path.
    """
    from gcss_cli.strategy.global_search import Unlinked
    from gcss_cli.strategy.global_search import search as global_search

    res, kj = s.res, s.kj
    if GLOBAL_STAGE in without or s.out_of_time():
        return None
    t0 = time.perf_counter()
    sampled = global_search(res, kj, sweep.q, s.stage_progress(GLOBAL_STAGE), deadline=s.deadline, seed=seed,
                           tuning=s.sampling)
    if isinstance(sampled, Unlinked):
        note = "; ".join(t for t in (sampled.why, sampled.coverage.note()) if t)
        s.stages.append(Stage(GLOBAL_STAGE, time.perf_counter() - t0, note=note, search=s.search,
                              coverage=sampled.coverage.as_dict()))
        return None
    found = s.add(GLOBAL_STAGE, sampled.q, t0, note=sampled.coverage.note(), coverage=sampled.coverage.as_dict())
    # the search's path starts a refinement where no candidate is kept (the refinements hold the bounds)
    start = found or Candidate(GLOBAL_STAGE, sampled.q, axis_errors(res, sampled.q, kj), s.search)

    frames = axis_frames(res)
    # read only by the two stages below: not worth its solves where neither can run
    each_can_meet = (bool({EXACT_STAGE, GUIDED_STAGE} - without) and not s.out_of_time()
                     and refiners.each_can_meet(res, kj, sampled.best_q, sampled.best_error_deg))
    # Where each waypoint alone can hold the axis (the global search's best samples say so),
    # hold it exactly at all of them at once: smooth constraints even where the ellipse is
    # round, so the axis can turn through a corner as fast as the joints allow
    exact = None
    if EXACT_STAGE not in without and each_can_meet and not s.settled() and not s.out_of_time():
        exact = refiners.whole_path(s, EXACT_STAGE, found or (s.best() if s.candidates else start), frames)
    # The per-waypoint solves from the global search's configurations, where each waypoint
    # can meet the axis: they polish a path that meets the threshold and give the whole-path
    # problem a start on the search's branch. Not where the axis is already held exactly
    # (they would only run to their iteration limit), nor where some waypoint cannot meet it
    # (there Eq. 9/10's division by β trades axis error for elongation: on the bolt path
    # across the motion they end 10° above the search they started from)
    if (GUIDED_STAGE not in without and each_can_meet
            and (exact is None or not s.meets(exact)) and not s.out_of_time()):
        t0 = time.perf_counter()
        guided = greedy(res, kj, sampled.q[0], s.stage_progress(GUIDED_STAGE), guide=sampled.q, stop_off_pose=True)
        s.add_sweep(GUIDED_STAGE, guided, t0)
    if NLP_STAGE not in without and not s.settled() and not s.out_of_time():
        # the first search refines the best candidate; every other search the best of its own,
        # so no two searches solve the same problem from the same start (the candidates they
        # share, the sweeps before the searches, are the first search's to refine)
        own = s.candidates if s.search == 1 else [c for c in s.candidates if c.search == s.search]
        refiners.whole_path(s, NLP_STAGE, s.best(own) if own else start)
    return sampled.best_error_deg, sampled.best_q


def _result(s: Search, sweep: Optimized, sampled_q: np.ndarray | None = None) -> Optimized:
    """The best candidate as the method's result, with the sweep's per-waypoint statistics
    and the global searches' best samples `sampled_q` (N,n) [rad] where they ran.
    """
    best = s.best() if s.candidates else Candidate(SWEEP_STAGE, sweep.q, axis_errors(s.res, sweep.q, s.kj))
    # where another stage's trajectory is the result, the per-waypoint solves' q are not its:
    # their successes are the pose's
    moved = best.name != SWEEP_STAGE
    waypoints = [replace(w, axis_error_deg=float(best.error_deg[i]),
                         **({"q": best.q[i], "success": True} if moved else {}))
                 for i, w in enumerate(sweep.waypoints)]
    return Optimized(q=best.q, waypoints=waypoints, sampled_q=sampled_q, chosen=best.name,
                     chosen_search=best.search, stages=[st.as_dict() for st in s.stages],
                     budget_ended=s.budget_ended)


__all__ = ["optimize"]
