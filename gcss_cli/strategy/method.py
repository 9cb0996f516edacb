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
   summed over the path (then β), from the best candidate.

Steps 2–5 run `res.solver.searches` times from different random seeds (the global
search is randomised, and on hard tasks which branch it starts the refinements on
decides the result), side by side in forked processes where there are cores.

Every candidate — the sweep, the baseline IK trajectory when it is executable, the
global searches and their refinements — holds the pose and keeps its steps within
the bounds; the result is the one of least total cost (`core.sweep.dp_cost`), so it is
never worse than any of them. An optional time budget stops the search early with the
best candidate so far.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from gcss_cli import host
from gcss_cli.core.evaluate import kj_per_waypoint
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import (
    Optimized,
    difference_limits,
    difference_matrix,
    difference_ratio,
    dp_cost,
    greedy,
    problem_at,
    solve_waypoint,
    step_limit,
    step_ratios,
)
from gcss_cli.core.verify import CLEAR_TOL, LIMIT_TOL, STEP_TOL
from gcss_cli.errors import index_ranges
from gcss_cli.model import batch, ellipse
from gcss_cli.strategy import wholepath
from gcss_cli.strategy.pathnlp import PathNLP


@dataclass
class Stage:
    """What one stage of the method produced: its name, seconds and the axis error [deg]
    of its trajectory (mean, max), or why it was skipped.
    """

    name: str
    time_s: float
    mean_deg: float = float("nan")
    max_deg: float = float("nan")
    note: str = ""
    search: int | None = None  # which of the global searches (1, 2, …) the stage belongs to

    def as_dict(self) -> dict:
        return {"stage": self.name, **({"search": self.search} if self.search is not None else {}),
                "time_s": self.time_s, "mean_axis_error_deg": self.mean_deg, "max_axis_error_deg": self.max_deg,
                **({"note": self.note} if self.note else {})}


@dataclass
class Candidate:
    name: str
    q: np.ndarray  # (N,n) [rad]
    error_deg: np.ndarray  # (N,) axis error
    search: int | None = None  # the global search it comes from (1, 2, …)
    # keeps the controller's velocity, acceleration and jerk at the waypoints (timed paths with
    # a controller: `core.sweep.difference_limits`); the best playable candidate wins
    playable: bool = True

    @property
    def label(self) -> str:
        return self.name if self.search is None else f"{self.name} (search {self.search})"


@dataclass
class Search:
    """The state of one run of the method: the candidates found and the clock."""

    res: Resolved
    kj: np.ndarray
    deadline: float | None
    progress: Callable[[str, int, int], None] | None
    candidates: list[Candidate] = field(default_factory=list)
    stages: list[Stage] = field(default_factory=list)
    budget_ended: bool = False
    search: int | None = None  # the global search whose stages are being added (1, 2, …)

    def left_s(self) -> float | None:
        return None if self.deadline is None else self.deadline - time.perf_counter()

    def out_of_time(self) -> bool:
        left = self.left_s()
        if left is not None and left <= 0:
            self.budget_ended = True
            return True
        return False

    def cost(self, c: Candidate) -> float:
        return float(dp_cost(c.error_deg, self.res.verify.max_axis_error_deg).sum())

    def best(self) -> Candidate:
        """The candidate of least cost among those a controller can play (all when none can)."""
        return min([c for c in self.candidates if c.playable] or self.candidates, key=self.cost)

    def settled(self) -> bool:
        """Is the best candidate playable and within the axis threshold everywhere?"""
        return bool(self.candidates) and self.best().playable and \
            float(self.best().error_deg.max()) <= self.res.verify.max_axis_error_deg

    def add(self, name: str, q: np.ndarray, t0: float, note: str = "") -> Candidate | None:
        """Keep q as a candidate when it is executable (pose held, steps within bounds); it is
        playable when it also keeps the controller's limits at the waypoints (`difference_ratio`).
        """
        ok, why = executable(self.res, q)
        err = axis_errors(self.res, q, self.kj)
        over = difference_ratio(self.res, q) if ok else 0.0
        playable = over <= 1.0 + STEP_TOL
        dropped = f"not kept: {why}" if not ok else "" if playable else \
            f"kept, not playable: a velocity, acceleration or jerk at the waypoints is {over:.4g}× its bound"
        self.stages.append(Stage(name, time.perf_counter() - t0, float(err.mean()), float(err.max()),
                                 "; ".join(t for t in (note, dropped) if t), self.search))
        if not ok:
            return None
        c = Candidate(name, q, err, self.search, playable)
        self.candidates.append(c)
        return c


def axis_errors(res: Resolved, q: np.ndarray, kj: np.ndarray) -> np.ndarray:
    """Axis error [deg] at every waypoint of q (N,n) with Kj (n,) or (N,n) [N·m/rad], by its
    definition (Eq. 8), batched.
    """
    js = batch.BatchKinematics(res.arm)(q).jv[:, _rows(res)]
    return ellipse.axis_error_deg(js, kj_per_waypoint(kj, len(q)), res.desired, res.mode)


def _rows(res: Resolved) -> np.ndarray:
    return batch.select_rows(res.sel)


def step_bounds(res: Resolved) -> np.ndarray:
    """(N−1, n) largest joint step between consecutive waypoints [rad]: v_max·Δt when timed
    (+inf for a joint the URDF gives no velocity limit), the jump threshold when not.
    """
    return np.stack([step_limit(res, i) for i in range(1, res.path.n)]) if res.path.n > 1 else np.zeros((0, res.arm.n))


def executable(res: Resolved, q: np.ndarray) -> tuple[bool, str]:
    """Does q (N,n) hold the pose to the solver tolerance at every waypoint and keep every
    step within its bound? (and if not, why)
    """
    b = batch.BatchKinematics(res.arm)(q)
    h, _ = batch.pose_residual(b, res.path.position, res.path.rotation, res.pose_idx, jacobian=False)
    worst = float(np.abs(h).max(initial=0.0))
    if worst > res.solver.ctol:
        return False, f"pose residual {worst:.2g} at waypoint {int(np.abs(h).max(axis=1).argmax())}"
    ratio = step_ratios(res, q)
    if ratio.size and ratio.max() > 1.0 + STEP_TOL:
        return False, f"a joint step is {ratio.max():.6g}× its bound"
    lo, hi = res.arm.lower, res.arm.upper
    if np.any(q < lo - LIMIT_TOL) or np.any(q > hi + LIMIT_TOL):
        return False, "outside the joint limits"
    if res.clearance is not None:
        clear = res.clearance.clear(q, tol=CLEAR_TOL)
        if not clear.all():
            return False, f"closer than the clearance margin at waypoint(s) {index_ranges(np.flatnonzero(~clear))}"
    return True, ""


def path_nlp(res: Resolved, kj: np.ndarray) -> PathNLP:
    """The whole-path problem of a resolved task with joint stiffness kj (n,)."""
    return PathNLP(kin=batch.BatchKinematics(res.arm), rows=_rows(res), kj=np.asarray(kj, float),
                   mode=res.mode, alpha=res.alpha, position=res.path.position,
                   rotation=res.path.rotation, desired=res.desired, pose_idx=res.pose_idx,
                   lower=res.arm.lower, upper=res.arm.upper, step=step_bounds(res),
                   clearance=res.clearance,
                   linear=difference_matrix(difference_limits(res), res.arm.n))


BASELINE_STAGE = "baseline IK"
EXACT_START_STAGE = "sweep from an exact-axis start"
GLOBAL_STAGE = "global search"
GUIDED_STAGE = "sweep along the global search"
EXACT_STAGE = "whole-path problem, axis held exactly"
NLP_STAGE = "whole-path problem"
STAGES = (BASELINE_STAGE, EXACT_START_STAGE, GLOBAL_STAGE, GUIDED_STAGE, EXACT_STAGE, NLP_STAGE)


def optimize(res: Resolved, kj: np.ndarray, q_start: np.ndarray, baseline_q: np.ndarray | None = None,
             progress: Callable[[str, int, int], None] | None = None,
             without: frozenset[str] = frozenset()) -> Optimized:
    """The trajectory of the task (see the module's docstring). `progress(stage, done,
    total)` hears of every stage; `res.solver.time_limit_s` bounds the search. `without`
    names stages to leave out (STAGES; for ablation studies, bench/ablation.py).
    """
    t_start = time.perf_counter()
    limit_s = res.solver.time_limit_s
    s = Search(res, kj, None if limit_s is None else t_start + limit_s, progress)
    sweep = greedy(res, kj, q_start, (lambda i, n: progress("sweep", i, n)) if progress else None)
    s.add("sweep", sweep.q, t_start)
    done = s.settled()
    if res.solver.strategy == "greedy" or done:
        return _result(s, sweep)
    if baseline_q is not None and BASELINE_STAGE not in without:
        s.add(BASELINE_STAGE, baseline_q, time.perf_counter())
    starts = _exact_start_sweeps(s, sweep, baseline_q) if EXACT_START_STAGE not in without else []
    if EXACT_STAGE not in without and not s.settled():
        _exact_from_sweeps(s, starts)
    if s.settled():
        return _result(s, sweep)
    sampled_q = _searches(s, sweep, without)
    out = _result(s, sweep)
    out.sampled_q = sampled_q
    return out


# Random starts of the exact-axis solve at the first waypoint, after the sweep's and the
# baseline's configurations (`exact.exact_starts`), and the most sweeps run from what they find
EXACT_STARTS = 6
EXACT_SWEEPS = 4


def _exact_start_sweeps(s: Search, sweep: Optimized, baseline_q: np.ndarray | None) -> list[np.ndarray]:
    """Sweeps started from configurations that hold the axis exactly at the first waypoint
    (`exact.exact_starts`: smooth conditions with a margin, so a start is never at a
    crossing of the two stiffest directions), until one meets the threshold everywhere;
    each joins the candidates. Returns the starts found (none where the mode has no single
    axis, perpendicular in 3-D).
    """
    from gcss_cli.strategy.exact import SAME_START_RAD, exact_starts

    res, t0 = s.res, time.perf_counter()
    if s.out_of_time() or ellipse.axis_frame(res.desired[0], res.mode) is None:
        return []
    guesses = [sweep.q[0]] + ([baseline_q[0]] if baseline_q is not None else [])
    starts = exact_starts(res, s.kj, guesses, EXACT_STARTS, seed=res.solver.seed)
    if not starts:
        s.stages.append(Stage(EXACT_START_STAGE, time.perf_counter() - t0,
                              note="no configuration holds the axis exactly at waypoint 0 (from the starts tried)"))
    # a start where the sweep began is the sweep again
    fresh = [q0 for q0 in starts if np.abs(q0 - sweep.q[0]).max() > SAME_START_RAD]
    for k, q0 in enumerate(fresh[:EXACT_SWEEPS]):
        if s.settled() or s.out_of_time():
            break
        progress = (lambda i, n: s.progress(EXACT_START_STAGE, i, n)) if s.progress else None
        s.add(EXACT_START_STAGE, greedy(res, s.kj, q0, progress).q, t0,
              note=f"start {k + 1} of {len(fresh)} new ones")
        t0 = time.perf_counter()
    return starts


def _exact_from_sweeps(s: Search, starts: list[np.ndarray]) -> None:
    """The whole-path problem with the axis held exactly, from the best sweep, where every
    waypoint alone can hold the axis exactly (`exact.each_holds_exactly`, from several
    starts a waypoint) and some start holds it at the first: the refiner runs on what the
    waypoints can do, not on whether one local solve from a sample missed.
    """
    from gcss_cli.strategy.exact import each_holds_exactly

    res = s.res
    frames = [ellipse.axis_frame(d, res.mode) for d in res.desired]
    if not starts or any(f is None for f in frames) or not s.candidates or s.out_of_time():
        return
    best, t0 = s.best(), time.perf_counter()
    if not each_holds_exactly(res, s.kj, best.q, best.error_deg, starts):
        s.stages.append(Stage(EXACT_STAGE, time.perf_counter() - t0,
                              note=f"not run from {best.label}: a waypoint holds the axis exactly from none of "
                                   "the starts tried"))
        return
    _whole_path(s, EXACT_STAGE, best, frames)


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


_FORKED: tuple | None = None  # what a forked search starts from (inherited by fork, not pickled)


def _search_alone(base: Search, sweep: Optimized, index: int, without: frozenset[str], progress=None):
    """Search `index` (0, 1, …; random seed `solver.seed` + index) on a copy of `base` (the
    sweep's and the baseline's candidates only, so every search sees the same start
    wherever it runs): (its candidates, its stages, its best samples, whether the budget
    ended it).
    """
    s = replace(base, candidates=list(base.candidates), stages=[], progress=progress, search=index + 1)
    best = _search(s, sweep, base.res.solver.seed + index, without)
    return s.candidates[len(base.candidates):], s.stages, best, s.budget_ended


def _search_forked(index: int):
    base, sweep, without = _FORKED
    return _search_alone(base, sweep, index, without)


def _searches(s: Search, sweep: Optimized, without: frozenset[str]) -> np.ndarray | None:
    """Every search of `res.solver.searches`, each with its refinements from the same
    start; their candidates join `s`. The searches after the first run in forked processes
    beside it, as many at once as there are cores beyond this one; with one core, no fork
    or in a daemonic worker process, one after the other (the same result either way).
    Returns each waypoint's lowest-error sample over the searches (N,n) [rad], None when
    none found a linked path.
    """
    global _FORKED
    count = s.res.solver.searches
    side = min(count - 1, _cores() - 1)
    # a daemonic process (a Dask or multiprocessing worker) may not start processes of its own
    if side > 0 and host.fork_available() and not multiprocessing.current_process().daemon:
        _FORKED = (s, sweep, without)
        try:
            # the forked searches end with this process, and at once when it is interrupted
            with host.stopped_with(host.forked_pool(side, start=None)) as pool:
                jobs = [host.submit_forking(pool, _search_forked, index) for index in range(1, count)]
                results = [_search_alone(s, sweep, 0, without, s.progress)] + [job.result() for job in jobs]
        finally:
            _FORKED = None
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


def _search(s: Search, sweep: Optimized, seed: int, without: frozenset[str]) -> tuple[np.ndarray, np.ndarray] | None:
    """One global search (random seed `seed`) and the stages that refine it; their
    candidates join `s`. Returns each waypoint's best sample (error [deg] (N,),
    configuration (N,n)), None when it found no linked path.
    """
    from gcss_cli.strategy.global_search import search as global_search

    res, kj, progress = s.res, s.kj, s.progress
    sampled = found = None
    if GLOBAL_STAGE not in without and not s.out_of_time():
        t0 = time.perf_counter()
        sampled = global_search(res, kj, sweep.q, (lambda i, n: progress(GLOBAL_STAGE, i, n)) if progress else None,
                                deadline=s.deadline, seed=seed)
        if sampled is not None:
            found = s.add(GLOBAL_STAGE, sampled.q, t0)
        else:
            s.stages.append(Stage(GLOBAL_STAGE, time.perf_counter() - t0, note="no linked path", search=s.search))
    if sampled is None:
        return None
    limit = res.verify.max_axis_error_deg
    # the search's path starts a refinement where no candidate is kept (the refinements hold the bounds)
    start = found or Candidate(GLOBAL_STAGE, sampled.q, axis_errors(res, sampled.q, kj), s.search)

    def worst() -> float:  # the best candidate's largest axis error [deg]; ∞ while none is playable
        return float(s.best().error_deg.max()) if s.candidates and s.best().playable else np.inf

    frames = [ellipse.axis_frame(d, res.mode) for d in res.desired]
    # read only by the two stages below: not worth its solves where neither can run
    each_can_meet = (bool({EXACT_STAGE, GUIDED_STAGE} - without) and not s.out_of_time()
                     and _each_can_meet(res, kj, sampled.best_q, sampled.best_error_deg))
    # Where each waypoint alone can hold the axis (the global search's best samples say so),
    # hold it exactly at all of them at once: smooth constraints even where the ellipse is
    # round, so the axis can turn through a corner as fast as the joints allow
    exact = None
    if (EXACT_STAGE not in without and each_can_meet and all(f is not None for f in frames)
            and worst() > limit and not s.out_of_time()):
        exact = _whole_path(s, EXACT_STAGE, found or (s.best() if s.candidates else start), frames)
    # The per-waypoint solves from the global search's configurations, where each waypoint
    # can meet the axis: they polish a path that meets the threshold and give the whole-path
    # problem a start on the search's branch. Not where the axis is already held exactly
    # (they would only run to their iteration limit), nor where some waypoint cannot meet it
    # (there Eq. 9/10's division by β trades axis error for elongation: on the bolt path
    # across the motion they end 10° above the search they started from)
    if (GUIDED_STAGE not in without and each_can_meet
            and (exact is None or exact.error_deg.max() > limit) and not s.out_of_time()):
        t0 = time.perf_counter()
        guided = greedy(res, kj, sampled.q[0], (lambda i, n: progress(GUIDED_STAGE, i, n)) if progress else None,
                        guide=sampled.q)
        s.add(GUIDED_STAGE, guided.q, t0)
    if NLP_STAGE not in without and worst() > limit and not s.out_of_time():
        _whole_path(s, NLP_STAGE, s.best() if s.candidates else start)
    return sampled.best_error_deg, sampled.best_q


def _each_can_meet(res: Resolved, kj: np.ndarray, q: np.ndarray, error_deg: np.ndarray) -> bool:
    """Can every waypoint alone (joint limits only) meet the axis threshold? Where its best
    sample q[i] (error_deg[i] [deg]) does not, the waypoint's optimum from it is tried,
    the worst first, and where that misses too (it can end where the two stiffest
    directions cross), the exact-axis solve from the sample (`exact.exact_step`); the first
    waypoint that both miss answers no (on an infeasible task, after two solves instead of
    two per waypoint).
    """
    from gcss_cli.strategy.exact import exact_step

    limit = res.verify.max_axis_error_deg
    for i in np.argsort(-error_deg):
        if error_deg[i] <= limit:
            return True
        prob = problem_at(res, int(i), kj)
        w = solve_waypoint(prob, q[i], res.arm.lower, res.arm.upper, res.solver)
        missed = w.constraint_violation > res.solver.ctol or prob.axis_error_deg(w.q) > limit
        if missed and exact_step(res, kj, int(i), q[i], q[i]) is None:
            return False
    return True


def _whole_path(s: Search, name: str, start: Candidate, exact_axis: list | None = None) -> Candidate | None:
    """The whole-path problem from `start`; its solution, on the pose, joins the candidates
    (and is returned; None when it is not executable).
    """
    res = s.res
    t0 = time.perf_counter()
    if s.progress:
        s.progress(name, 0, 1)
    sol = wholepath.solve(path_nlp(res, s.kj), start.q, time_limit_s=s.left_s(), exact_axis=exact_axis)
    if sol.status == "Maximum_WallTime_Exceeded":
        s.budget_ended = True
    # where IPOPT stopped short of its tolerance, a few Newton steps restore the pose exactly
    q = batch.project_onto_pose(batch.BatchKinematics(res.arm), sol.q, res.path.position, res.path.rotation,
                                res.pose_idx, res.arm.lower, res.arm.upper)
    note = f"from {start.label}: {sol.status}, {sol.iterations} iterations"
    if exact_axis is not None and sol.status == "Infeasible_Problem_Detected":
        # not a solution of the problem asked: said so, and judged only as a trajectory like any other
        note += (" (IPOPT found the axis held exactly, with its margin, infeasible from this "
                 "start; the result is kept only as an executable trajectory)")
    c = s.add(name, q, t0, note=note)
    if s.progress:
        s.progress(name, 1, 1)
    return c


def _result(s: Search, sweep: Optimized) -> Optimized:
    """The best candidate as the method's result, with the sweep's per-waypoint statistics."""
    best = s.best() if s.candidates else Candidate("sweep", sweep.q, axis_errors(s.res, sweep.q, s.kj))
    for i, w in enumerate(sweep.waypoints):
        w.axis_error_deg = float(best.error_deg[i])
    if best.name != "sweep":  # the per-waypoint solves' q are not the result's: their successes are the pose's
        for i, w in enumerate(sweep.waypoints):
            w.q = best.q[i]
            w.success = True
    out = Optimized(q=best.q, waypoints=sweep.waypoints)
    out.chosen, out.chosen_search = best.name, best.search
    out.stages = [st.as_dict() for st in s.stages]
    out.budget_ended = s.budget_ended
    return out


__all__ = ["STAGES", "axis_errors", "executable", "optimize", "path_nlp", "step_bounds"]
