"""Screening a placement before it is solved: what can be had cheaply and soundly.

A placement's full solve (`gcss optimize`'s stages) costs seconds where the sweep meets the
threshold and tens of seconds where the global search and the whole-path problem run. Two
things decide much sooner whether that solve is needed:

* **Reachability**: the baseline IK from `robot.q0` (`core.baseline.track`), the stage that
  makes a full solve stop with `PathError`; the same function, so the same answer.
* **A per-waypoint bound**: every configuration of every trajectory at waypoint i holds the
  pose there, so no trajectory's axis error at i is below the least axis error over all
  configurations that hold the pose at i (joint limits only: no step bound, no clearance).
  That least error is searched for at a few waypoints by dense samples of each one's
  self-motion manifold (random seeds taken onto the pose by Gauss–Newton steps, as the
  global search does) and local solves from the best of them. When it is above the axis
  threshold at one waypoint, no trajectory meets the threshold: the placement cannot pass.

The cheap part (`ESTIMATE_SEEDS` samples carried along `SCREEN_WAYPOINTS` waypoints, with
local solves where they miss) only picks the waypoints worth a dense search; a placement
is screened out on the dense search (`CONFIRM_SEEDS` seeds and `REFINE` local solves) at a
waypoint it picked, never on the cheap estimate. Screening does not apply (every placement is solved) where the axis check
is not on a constant Kj's passive ellipse: a Kj schedule or an active stiffness term.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from gcss_cli.core.setting import Resolved
from gcss_cli.errors import PathError

if TYPE_CHECKING:
    from gcss_cli.model.batch import BatchKinematics

SCREEN_WAYPOINTS = 12  # waypoints estimated cheaply, evenly spaced, both ends included
ESTIMATE_SEEDS = 200  # random seeds of the cheap estimate at the first of them (carried on to the others)
CONFIRM_SEEDS = 1500  # random seeds of the dense search at a picked waypoint (the global search's first waypoint)
CONFIRM_AT = 2  # waypoints searched densely at most: the worst estimates above the threshold
REFINE = 3  # local solves (`core.sweep.solve_waypoint`) from the lowest-error samples of a dense search
SEED_STEPS = 25  # Gauss–Newton steps that take a random seed onto the pose
CARRY_STEPS = 4  # …and that take a sample on to the next estimated waypoint's pose
ON_POSE = 1e-5  # pose residual norm [m, rad] below which a sample holds the pose
SCREEN_SEED = 0  # the screen's random state: a placement's screen depends on its task only


@dataclass(frozen=True)
class Screen:
    """What a placement's screen found. `bound_deg` [deg] is a lower bound on the max axis
    error of every trajectory of the placement (at `waypoint`), from the dense search; None
    where no dense search ran (every estimate within the threshold) or the bound does not
    apply. `estimate_deg` orders the full solves (the cheap estimate's max, not a bound).
    """

    index: int
    reachable: bool
    note: str = ""
    estimate_deg: float = 0.0
    bound_deg: float | None = None
    waypoint: int | None = None
    seconds: float = 0.0

    def could_pass(self, threshold_deg: float) -> bool:
        """Reachable, and no waypoint is shown to miss `threshold_deg` [deg] on its own."""
        return self.reachable and (self.bound_deg is None or self.bound_deg <= threshold_deg)


def screen_waypoints(n: int, count: int = SCREEN_WAYPOINTS) -> list[int]:
    """`count` waypoints of n, evenly spaced, both ends included (all of them when n ≤ count)."""
    return sorted({round(float(v)) for v in np.linspace(0, n - 1, min(n, count))})


def bound_setting(res: Resolved) -> Resolved:
    """The task as the bound's searches see it: no clearance (a least error over more
    configurations is still a bound on the trajectory's, and the local solves skip its
    constraints) and α = 1, so that β = min(λmax/λmin, α) is 1 everywhere and the local
    solves (`core.sweep.solve_waypoint`, Eq. 9/10's surrogate over β) minimise the axis
    error itself instead of trading it for elongation.
    """
    return replace(res, clearance=None, alpha=1.0)


def _on_pose(res: Resolved, kin: BatchKinematics, i: int, q: np.ndarray, steps: int) -> np.ndarray:
    """The configurations q (M,n) taken onto waypoint i's pose by `steps` Gauss–Newton steps
    (`batch.project_onto_pose`), those that reach it within ON_POSE.
    """
    from gcss_cli.model import batch

    arm, path = res.arm, res.path
    q = batch.project_onto_pose(kin, q, path.position[i], path.rotation[i], res.pose_idx, arm.lower, arm.upper,
                                steps=steps)
    h, _ = batch.pose_residual(kin(q), path.position[i], path.rotation[i], res.pose_idx, jacobian=False)
    on: np.ndarray = q[np.linalg.norm(h, axis=1) < ON_POSE]
    return on


def _errors(res: Resolved, kin: BatchKinematics, kj: np.ndarray, i: int, q: np.ndarray) -> np.ndarray:
    """Axis error [deg] (M,) of configurations q (M,n) at waypoint i (`ellipse.axis_error_deg`)."""
    from gcss_cli.model import batch, ellipse

    if not len(q):
        return np.zeros(0)
    return ellipse.axis_error_deg(kin(q).jv[:, batch.select_rows(res.sel)], kj, res.desired[i], res.mode)


def _estimate_at(res: Resolved, kin: BatchKinematics, kj: np.ndarray, i: int, q: np.ndarray) -> tuple[float, np.ndarray]:
    """The cheap estimate at waypoint i: the least axis error [deg] over configurations q
    (M,n) on its pose and, where that misses the threshold, over local solves from the best
    of them and from the last; with q and those solves, the lowest-error first. ∞ where none
    holds the pose.
    """
    from gcss_cli.core.sweep import problem_at, solve_waypoint

    arm = res.arm
    err = _errors(res, kin, kj, i, q)
    if len(err) and err.min() > res.verify.max_axis_error_deg:
        prob = problem_at(res, i, kj)
        starts = {int(np.argmin(err)), len(q) - 1}
        solved = [solve_waypoint(prob, q[k], arm.lower, arm.upper, res.solver).q for k in sorted(starts)]
        solved = [x for x in solved if np.abs(prob.constraint(x)).max() <= res.solver.ctol]
        if solved:
            q = np.vstack([q, solved])
            err = np.concatenate([err, [prob.axis_error_deg(x) for x in solved]])
    return (float(err.min()) if len(err) else float("inf")), q[np.argsort(err)]


def dense_bound(res: Resolved, kj: np.ndarray, i: int, start: np.ndarray, rng: np.random.Generator, seeds: int = CONFIRM_SEEDS,
                refine: int = REFINE) -> float:
    """The least axis error [deg] found at waypoint i alone: over `start` (M,n) (configurations
    on its pose) and `seeds` random seeds taken onto it, and over `refine` local solves from
    the lowest-error of them, each counted where it holds the pose. ∞ where nothing holds
    the pose. `res` as `bound_setting` gives it (the local solves minimise the axis error).
    """
    from gcss_cli.core.sweep import problem_at, solve_waypoint
    from gcss_cli.model.batch import BatchKinematics

    arm = res.arm
    kin = BatchKinematics(arm)
    lo, hi = arm.sampling_range
    q = np.vstack([start, _on_pose(res, kin, i, rng.uniform(lo, hi, size=(seeds, arm.n)), SEED_STEPS)])
    err = _errors(res, kin, kj, i, q)
    if not len(err):
        return float("inf")
    best = float(err.min())
    prob = problem_at(res, i, kj)
    for k in np.argsort(err)[:refine]:
        w = solve_waypoint(prob, q[k], arm.lower, arm.upper, res.solver)
        if np.abs(prob.constraint(w.q)).max() <= res.solver.ctol:
            best = min(best, float(prob.axis_error_deg(w.q)))
    return best


def screen_resolved(res: Resolved, kj: np.ndarray, baseline_q: np.ndarray, index: int = 0,
                    seeds: int = ESTIMATE_SEEDS) -> Screen:
    """The bound part of a placement's screen on a resolved task with its Kj and baseline IK
    trajectory (N,n). Along `screen_waypoints`, the cheap estimate (`seeds` random seeds
    taken onto the first waypoint's pose and carried on from waypoint to waypoint with the
    previous waypoints' local solves, and the baseline IK's configuration, `_estimate_at`); at the first
    CONFIRM_AT waypoints whose estimate misses the threshold, the dense search
    (`dense_bound`), and the first of those that misses it too ends the screen: one waypoint
    that no configuration brings within the threshold is enough.
    """
    from gcss_cli.model.batch import BatchKinematics

    res = bound_setting(res)
    threshold, arm = res.verify.max_axis_error_deg, res.arm
    rng = np.random.default_rng(SCREEN_SEED)
    kin = BatchKinematics(arm)
    lo, hi = arm.sampling_range
    carried = _on_pose(res, kin, 0, rng.uniform(lo, hi, size=(seeds, arm.n)), SEED_STEPS)
    worst, dense = 0.0, 0
    for i in screen_waypoints(res.path.n):
        # the baseline's configuration last: `_estimate_at` solves from it too
        est, q = _estimate_at(res, kin, kj, i, _on_pose(res, kin, i, np.vstack([carried, baseline_q[i][None]]),
                                                        CARRY_STEPS))
        worst, carried = max(worst, est), q
        if est > threshold and dense < CONFIRM_AT:
            dense += 1
            bound = dense_bound(res, kj, i, q, rng)
            if bound > threshold:
                return Screen(index=index, reachable=True, estimate_deg=worst, bound_deg=bound, waypoint=i)
    return Screen(index=index, reachable=True, estimate_deg=worst)


def screen_placement(index: int, task: dict[str, Any], base_dir: str) -> Screen:
    """Screen one placement's task (what a Dask worker runs): its reachability by the
    baseline IK, then, where a constant Kj's passive ellipse is checked, its bound. The Kj is
    the one the full solve uses (the task's, or Eq. 13's from the baseline IK).
    """
    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.core.baseline import track
    from gcss_cli.core.initial_stiffness import task_kj
    from gcss_cli.model.robots import cache_arms

    cache_arms()
    t0 = time.perf_counter()
    try:
        loaded, _, res = load_and_resolve(task, base_dir=base_dir)
        base = track(res)
    except PathError as e:
        return Screen(index=index, reachable=False, note=unreachable_note(e), seconds=time.perf_counter() - t0)
    if res.scheduled or loaded.stiffness.active is not None:  # the axis check is not on a constant Kj's ellipse
        return Screen(index=index, reachable=True, seconds=time.perf_counter() - t0)
    kj = task_kj(res, base.q)
    found = screen_resolved(res, kj, base.q, index)
    return Screen(index=index, reachable=True, estimate_deg=found.estimate_deg, bound_deg=found.bound_deg,
                  waypoint=found.waypoint, seconds=time.perf_counter() - t0)


def unreachable_note(e: PathError) -> str:
    """The first sentence of the baseline IK's refusal: how many waypoints, which."""
    return " ".join(p.reason for p in e.problems).split(". ")[0]
