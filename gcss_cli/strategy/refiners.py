"""The trajectory method's starts and refiners (`method.optimize` runs them in order): sweeps
from configurations that hold the axis exactly at the first waypoint, the test of whether
every waypoint alone can meet the axis, and the whole-path problem from a candidate.
"""

from __future__ import annotations

import time

import numpy as np

from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import Optimized, greedy, problem_at, solve_waypoint
from gcss_cli.model import batch, ellipse
from gcss_cli.strategy import wholepath
from gcss_cli.strategy.candidates import (
    EXACT_STAGE,
    EXACT_START_STAGE,
    Candidate,
    Search,
    Stage,
    axis_frames,
    ellipses,
    path_nlp,
)
from gcss_cli.strategy.pathnlp import Frame

# Random starts of the exact-axis solve at the first waypoint, after the sweep's and the
# baseline's configurations (`exact.exact_starts`), and the most sweeps run from what they find
EXACT_STARTS = 6
EXACT_SWEEPS = 4


def exact_start_sweeps(s: Search, sweep: Optimized, baseline_q: np.ndarray | None) -> list[np.ndarray]:
    """Sweeps started from configurations that hold the axis exactly at the first waypoint
    (`exact.exact_starts`: smooth conditions with a margin, so a start is never at a
    crossing of the two stiffest directions), until one meets the threshold everywhere;
    each joins the candidates.

    Args:
        s: the run; the sweeps join its candidates and stages.
        sweep: the first sweep's result (its start is not tried again).
        baseline_q: the baseline IK trajectory (N,n) [rad], its first configuration a guess.

    Returns:
        The starts found (n,) [rad].
    """
    from gcss_cli.strategy.exact import SAME_START_RAD, exact_starts

    res, t0 = s.res, time.perf_counter()
    if s.out_of_time():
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
        # a candidate only: where it loses the pose it would not be kept, so it stops there
        s.add_sweep(EXACT_START_STAGE, greedy(res, s.kj, q0, s.stage_progress(EXACT_START_STAGE), stop_off_pose=True),
                    t0, note=f"start {k + 1} of {len(fresh)} new ones")
        t0 = time.perf_counter()
    return starts


def exact_from_sweeps(s: Search, starts: list[np.ndarray]) -> None:
    """The whole-path problem with the axis held exactly, from the best sweep, where every
    waypoint alone can hold the axis exactly (`exact.each_holds_exactly`, from several
    starts a waypoint) and some start holds it at the first: the refiner runs on what the
    waypoints can do, not on whether one local solve from a sample missed.

    Args:
        s: the run; the solution joins its candidates and stages.
        starts: the exact-axis starts at the first waypoint (`exact_start_sweeps`).
    """
    from gcss_cli.strategy.exact import each_holds_exactly

    res = s.res
    frames = axis_frames(res)
    if not starts or not s.candidates or s.out_of_time():
        return
    best, t0 = s.best(), time.perf_counter()
    if not each_holds_exactly(res, s.kj, best.q, best.judged_deg(), starts):
        s.stages.append(Stage(EXACT_STAGE, time.perf_counter() - t0,
                              note=f"not run from {best.label}: a waypoint holds the axis exactly from none of "
                                   "the starts tried"))
        return
    whole_path(s, EXACT_STAGE, best, frames)


def each_can_meet(res: Resolved, kj: np.ndarray, q: np.ndarray, error_deg: np.ndarray) -> bool:
    """Can every waypoint alone (joint limits only) meet the axis threshold? Where its best
    sample q[i] (error_deg[i] [deg]) does not, the waypoint's optimum from it is tried,
    and where that misses too (it can end where the two stiffest directions cross), the
    exact-axis solve from it (`exact.exact_step`); then the same from the neighbours by
    continuation (`exact.each_reached`): no single local solve answers no.

    Args:
        res: the resolved task.
        kj: joint stiffness (n,) [N·m/rad].
        q: each waypoint's best sample (N,n) [rad].
        error_deg: its axis error (N,) [deg].

    Returns:
        True when every waypoint meets `verify.max_axis_error_deg`.
    """
    from gcss_cli.strategy.exact import each_reached, exact_step

    limit = res.verify.max_axis_error_deg

    def reach(i: int, start: np.ndarray) -> np.ndarray | None:
        prob = problem_at(res, i, kj)
        w = solve_waypoint(prob, start, res.arm.lower, res.arm.upper, res.solver)
        if w.constraint_violation <= res.solver.ctol and prob.axis_error_deg(w.q) <= limit:
            return w.q
        return exact_step(res, kj, i, start, start)

    return each_reached(q, error_deg, limit, reach)


def whole_path(s: Search, name: str, start: Candidate, exact_axis: list[Frame] | None = None) -> Candidate | None:
    """The whole-path problem from `start`; its solution, on the pose, joins the candidates.

    Args:
        s: the run (its budget bounds the solve).
        name: the stage's name.
        start: the candidate the solve starts from.
        exact_axis: a frame per waypoint to hold the axis exactly (`wholepath.solve`), or None.

    Returns:
        The candidate kept, None when the solution is not executable.
    """
    res = s.res
    t0 = time.perf_counter()
    if s.progress:
        s.progress(name, 0, 1)
    if exact_axis is not None and exact_axis[0].in_plane:  # a plane's frame faces the start's axis (`ellipse.facing`)
        exact_axis = [ellipse.facing(f, u) for f, u in zip(exact_axis, ellipses(res, start.q, s.kj).major)]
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
    if sol.status == wholepath.STALLED:
        note += (f" (the constraints' violation fell less than {1 / wholepath.IPOPT.stall_factor:g}-fold in "
                 f"{wholepath.IPOPT.stall_window} iterations: the axis held exactly is not reached from this start; "
                 "the result is kept only as an executable trajectory)")
    c = s.add(name, q, t0, note=note)
    if s.progress:
        s.progress(name, 1, 1)
    return c
