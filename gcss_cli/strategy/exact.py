"""Configurations that hold the major axis exactly, found with conditions that stay smooth
through eigenvalue crossings.

Where the two stiffest directions cross (λ₁ = λ₂), the major axis is undefined and the
axis error θ is discontinuous; a solver minimising θ (or Eq. 9/10's surrogate) from a
random start ends there often (on the xArm7 holding only the position, 3-D ellipsoid:
about half the starts). The conditions of `ellipse.exact_axis_conditions` — the desired
axis an eigenvector of the compliance, and the margin between it and the next stiffness
as inequalities — are smooth there and exclude the crossing, so a solve either finds a
configuration that holds the axis with a distinct major axis or reports that it found
none.

`exact_step` is that solve at one waypoint (the configuration nearest a target);
`exact_starts` runs it from several starts at the first waypoint, so the sweep can start
on a branch that holds the axis instead of at a crossing.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence

import numpy as np

from gcss_cli.core.problem import ExactAxis, asked, project_to_pose
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import problem_at, step_limit, waypoint_bounds
from gcss_cli.model import ellipse

# SLSQP iterations of one exact-axis solve. A solve that reaches the exact axis converges well
# within it, and one that does not runs to it: with 100, on the Panda corner, tilted arc and
# xArm7 polyline and lift of bench/tasks, stress tasks 22 and 44 of bench/stress.py (their
# scene off), the solves that succeeded took at most 27 iterations, while those that failed
# mostly ran all 100, about 1 s each (15 s of the 26 s optimise stage of stress task 22).
# The starts of `exact_starts` had 40 already (on a task where no start holds the axis, 10
# starts at 100 iterations took half as long as a global search), as have the closest exact
# pair's (`diagnose.reachable.DiagnoseTuning.pair_maxiter`)
EXACT_STEP_MAXITER = 40
# Two exact-axis configurations closer than this [rad] (largest joint difference) are one
# start: a sweep from either follows the same branch
SAME_START_RAD = 1e-3


def step_weights(lim: np.ndarray) -> np.ndarray:
    """1/step bound² per joint (0 where a joint has no velocity limit): a joint-space
    distance in step bounds.
    """
    return np.where(np.isfinite(lim), 1.0 / np.maximum(lim, 1e-12), 0.0) ** 2


def exact_step(res: Resolved, kj: np.ndarray, i: int, start: np.ndarray, target: np.ndarray,
               q_prev: np.ndarray | None = None, prev: int | None = None,
               margin: float = ellipse.EXACT_MARGIN, ratio: float | None = None,
               maxiter: int = EXACT_STEP_MAXITER) -> np.ndarray | None:
    """The configuration at waypoint i nearest `target` (joints scaled by their step bounds)
    that holds the pose and the major axis exactly (`ellipse.exact_axis_conditions` with
    `margin` in a plane, `ratio` in 3-D), within one step bound of q_prev at waypoint `prev` when given (perpendicular in 3-D:
    the major axis anywhere in the plane normal to the desired axis, `ellipse.exact_frame`); None
    where SLSQP from `start` finds none.

    Args:
        res: the resolved task.
        kj: joint stiffness (n,) [N·m/rad].
        i: the waypoint.
        start: where SLSQP starts (n,) [rad].
        target: the configuration to stay near (n,) [rad].
        q_prev: the neighbour's configuration (n,) [rad] whose step bound applies, if any.
        prev: the neighbour's waypoint index.
        margin: in a plane, the least (σmax − σmin)/tr C.
        ratio: in 3-D, the least λ1/λ2 of the two largest stiffnesses (None: `res.major_ratio`).
        maxiter: SLSQP's iteration limit.
    """
    from scipy.optimize import minimize

    prob = problem_at(res, i, kj)
    frame = ellipse.exact_frame(res.desired[i], res.mode)
    if frame.in_plane:  # a plane's frame faces the start's axis (`ellipse.facing`)
        frame = ellipse.facing(frame, prob.decomposition(start).major)
    ratio = res.major_ratio if ratio is None else ratio
    lo, hi = waypoint_bounds(res, i, q_prev, prev)
    w = step_weights(step_limit(res, i if prev is not None else max(i, 1), prev))

    def conditions(x: np.ndarray, grad: bool) -> ExactAxis:
        return prob.exact_axis(x, frame, grad=grad, margin=margin, ratio=ratio)

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        r = x - target
        return 0.5 * float(r @ (w * r)), w * r

    def eq(x: np.ndarray) -> np.ndarray:
        return np.concatenate([prob.constraint(x), conditions(x, False)[0]])

    def eq_jac(x: np.ndarray) -> np.ndarray:
        return np.vstack([prob.constraint_jac(x), asked(conditions(x, True)[2])])

    cons = [{"type": "eq", "fun": eq, "jac": eq_jac},
            {"type": "ineq", "fun": lambda x: conditions(x, False)[1], "jac": lambda x: asked(conditions(x, True)[3])}]
    x = minimize(fun, np.clip(start, lo, hi), jac=True, method="SLSQP", bounds=list(zip(lo, hi)), constraints=cons,
                 options={"maxiter": maxiter, "ftol": 1e-12}).x
    x = np.clip(x, lo, hi)
    if np.abs(eq(x)).max() > res.solver.ctol or conditions(x, False)[1].min() < -1e-9:
        return None
    return np.asarray(x)


def exact_starts(res: Resolved, kj: np.ndarray, guesses: list[np.ndarray], count: int, seed: int,
                 i: int = 0) -> list[np.ndarray]:
    """Distinct configurations at waypoint i that hold the pose and the major axis exactly
    with its margin (`exact_step`), from each of `guesses` (n,) and then from `count`
    random configurations within the arm's sampling range (projected onto the pose),
    in the order found; [] where none is found.

    Args:
        res: the resolved task.
        kj: joint stiffness (n,) [N·m/rad].
        guesses: configurations (n,) [rad] tried first (the sweep's, the baseline's).
        count: random starts after the guesses.
        seed: their random seed (the same starts on every run).
        i: the waypoint.
    """
    arm = res.arm
    rng = np.random.default_rng(seed)
    lo, hi = arm.sampling_range
    prob = problem_at(res, i, kj)
    tries = list(guesses) + [project_to_pose(prob, rng.uniform(lo, hi), arm.lower, arm.upper, steps=20)
                             for _ in range(count)]
    found: list[np.ndarray] = []
    for start in tries:
        x = exact_step(res, kj, i, start, start)
        if x is not None and all(np.abs(x - f).max() > SAME_START_RAD for f in found):
            found.append(x)
    return found


Reach = Callable[[int, np.ndarray], "np.ndarray | None"]  # (waypoint, start) ↦ a configuration that meets, or None


def each_reached(q: np.ndarray, error_deg: np.ndarray, limit_deg: float, reach: Reach,
                 starts: Sequence[np.ndarray] = ()) -> bool:
    """Does every waypoint alone (joint limits only) have a configuration that meets? Waypoint
    i is met where error_deg[i] ≤ limit_deg (by q[i] itself), else where `reach(i, start)`
    finds one from q[i] or one of `starts`, else by continuation: from the nearest met
    waypoint on either side, each waypoint between reached from the one before it — the way
    the per-waypoint bound spreads a solution along its branch — so no single local solve
    answers no. The worst waypoint first; one that no met waypoint reaches by continuation
    answers no (a walk stops at its first miss). While no waypoint is met at all, the one of
    least error is tried next, to start the continuation from; where its own starts miss too,
    the answer is no (after four solves on a task whose samples all miss, as an infeasible
    one's do).

    Args:
        q: a configuration per waypoint (N,n) [rad] (a trajectory, or each waypoint's best sample).
        error_deg: their axis errors (N,) [deg].
        limit_deg: the threshold [deg].
        reach: the local solve at one waypoint from a start.
        starts: further starts (n,) [rad] tried at every waypoint above the threshold.
    """
    n_wp = len(q)
    at: list[np.ndarray | None] = [q[i] if error_deg[i] <= limit_deg else None for i in range(n_wp)]

    def walk(i: int, step: int) -> bool:
        j = i - step  # the nearest met waypoint on the side the walk comes from
        while 0 <= j < n_wp and at[j] is None:
            j -= step
        if not 0 <= j < n_wp:
            return False
        for w in range(j + step, i + step, step):  # none of these is met yet: j is the nearest
            prev = at[w - step]
            assert prev is not None  # met, or reached by this walk
            x = reach(w, prev)
            if x is None:
                return False
            at[w] = x
        return True

    queue = deque(int(k) for k in np.argsort(-error_deg, kind="stable") if at[k] is None)
    seed = int(np.argmin(error_deg))  # with none met, the likeliest start of a continuation
    tried: set[int] = set()
    while queue:
        i = queue.popleft()
        if at[i] is not None:
            continue
        if i not in tried:
            tried.add(i)
            at[i] = next((x for x in (reach(i, t) for t in [q[i], *starts]) if x is not None), None)
            if at[i] is not None:
                continue
        if any(x is not None for x in at):
            if not walk(i, 1) and not walk(i, -1):
                return False
        elif seed not in tried:
            queue.extendleft([i, seed])  # the seed first, then i again
        else:
            return False
    return True


def each_holds_exactly(res: Resolved, kj: np.ndarray, q: np.ndarray, error_deg: np.ndarray,
                       starts: list[np.ndarray]) -> bool:
    """Can every waypoint alone (joint limits only) hold the pose and the major axis exactly
    (`exact_step`)? A waypoint of q (N,n) whose axis error error_deg[i] [deg] is above the
    threshold is tried from q[i], from each of `starts` (n,), then by continuation from the
    nearest waypoints that hold it (`each_reached`).
    """
    return each_reached(q, error_deg, res.verify.max_axis_error_deg,
                        lambda i, t: exact_step(res, kj, i, t, t), starts)


__all__ = ["each_holds_exactly", "each_reached", "exact_starts", "exact_step", "step_weights"]
