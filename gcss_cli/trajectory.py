"""Trajectory-level strategy `dp` (default): repair a greedy result where it falls short.

Per-waypoint SLSQP warm-started from the previous waypoint is greedy: it can drift
into a poor null-space branch, or lag where the velocity bounds bind. When the
`tracks` result misses the axis threshold somewhere, this stage first tries the
sharpest corner of the desired axis next to the misses, before any sampling: a track
through the closest pair of configurations that hold the axis exactly at the corner's
two waypoints (`reachable.closest_exact_pair`), grown outward waypoint by waypoint
holding the axis exactly within the step bounds, back onto the `tracks` result
(`_exact_track`). When that meets the threshold everywhere it is the result; else it

1. computes what each waypoint alone can reach (multi-start, `reachable.py`);
2. starts full-length tracks from the best single-waypoint solutions at a few
   anchors where the gap to that bound is largest, sweeping backward and forward
   under the same step bounds;
3. where two tracks cross (one better before, the other after), builds transition
   tracks from one onto the other (pose held, step bounds kept): steering through the
   null space, started at the crossing and one transition length ahead of it; and
   bridges centred on the crossing, as short as the step bound allows and a few
   longer — straight in joint space, or along a way round found by coarse null-space
   steering at the crossing and spread over as many waypoints as the bound needs;
4. adds two tracks that follow the dynamic program over dense samples of each
   waypoint's self-motion manifold (`sampled.py`): a discretised global search that
   finds branch switches no track's optimum passes through;
5. links all tracks by dynamic programming over (waypoint, track): the cost is
   `optimize.dp_cost` of the axis error [deg] plus a small joint-motion term, and a
   switch between tracks is allowed only where the joint step stays within the step
   bound — so the result is still continuous and executable; where the link still
   misses at waypoints that alone meet the threshold, tracks from there (with
   transitions onto and off the linked ones) join a second link; where it still
   misses next to a corner, the corner tracks (above) join a third, now from the
   linked result and searched over the steps into, across and out of the corner;
6. where the result still misses the threshold although the waypoints alone could
   meet it (typically where the velocity bounds bind: a greedy sweep cannot look
   ahead), optimises that stretch of the path as a whole — all its configurations at
   once, pose constraints at every waypoint and the joint increments as linear
   inequality constraints, ends joined to the rest (scipy SLSQP): first with the
   major axis held exactly where each waypoint alone reaches it (`refine_exact`: the
   axis can turn quickly only through a nearly round ellipse, as at a polyline's
   corner), then with the surrogate summed over the stretch.
"""

from __future__ import annotations

import numpy as np

from . import ellipse
from .evaluate import evaluate
from .kinematics import free_joints
from .problem import stack_blocks
from .optimize import (MOTION_WEIGHT_DEG_PER_RAD, Optimized, WaypointResult, dp_cost, problem_at, solve_waypoint,
                       step_limit, sweep, waypoint_bounds)
from .reachable import (EXACT_BOUND_DEG, EXACT_STEP_MAXITER, closest_exact_pair, exact_step, pair_conditions,
                        sharpest_turn, step_weights, waypoint_bound)
from .sampled import sampled_path
from .resolve import Resolved

ANCHORS = 6
GAIN_DEG = 0.5  # a gap or a crossing smaller than this is not worth a new track
STEP_SLACK = 1e-9


def _anchors(gap: np.ndarray, count: int) -> list[int]:
    """Indices of the largest gaps, at least N/(2·count) apart."""
    order = np.argsort(-gap)
    spacing = max(1, len(gap) // (2 * count))
    chosen: list[int] = []
    for i in order:
        if gap[i] <= GAIN_DEG:
            break
        if all(abs(int(i) - c) >= spacing for c in chosen):
            chosen.append(int(i))
        if len(chosen) == count:
            break
    return chosen


def _link(res: Resolved, errs: np.ndarray, qs: np.ndarray) -> np.ndarray:
    """DP over tracks: errs (T,N) [deg], qs (T,N,n) → chosen track per waypoint (N,);
    the cost is `dp_cost` plus a small joint-motion term."""
    t_count, n_wp = errs.shape
    errs = dp_cost(errs, res.task.verify.max_axis_error_deg)
    cost = errs[:, 0].copy()
    back = np.zeros((t_count, n_wp), dtype=int)
    for i in range(1, n_wp):
        lim = step_limit(res, i) * (1 + STEP_SLACK) + STEP_SLACK
        step = np.abs(qs[:, None, i - 1, :] - qs[None, :, i, :])  # (from, to, n)
        ok = np.all(step <= lim, axis=2)
        np.fill_diagonal(ok, True)  # staying on a track is always feasible
        move = MOTION_WEIGHT_DEG_PER_RAD * step.sum(axis=2)
        total = np.where(ok, cost[:, None] + move, np.inf)
        back[:, i] = np.argmin(total, axis=0)
        cost = total[back[:, i], np.arange(t_count)] + errs[:, i]
    path = np.zeros(n_wp, dtype=int)
    path[-1] = int(np.argmin(cost))
    for i in range(n_wp - 1, 0, -1):
        path[i - 1] = back[path[i], i]
    return path


def _add_track(res: Resolved, kj: np.ndarray, track_q: list, track_res: list, errs: list, q: np.ndarray,
               results: dict) -> None:
    """Append a track (joint angles, solver results) and its axis errors to the lists."""
    track_q.append(q)
    track_res.append(results)
    errs.append(evaluate(res, q, kj).axis_error_deg)


def _relink(res: Resolved, track_q: list, errs: list):
    """`_link` over all tracks: (qs (T,N,n), their errors (T,N), track chosen per waypoint,
    the linked result's axis errors (N,))."""
    qs, e = np.stack(track_q), np.stack(errs)
    choice = _link(res, e, qs)
    return qs, e, choice, e[choice, np.arange(len(choice))]


class _TowardProblem:
    """Null-space steering: min ‖q − q_target‖² with the waypoint's pose held."""

    def __init__(self, prob, target: np.ndarray):
        self.prob, self.target = prob, target

    def residual(self, q):
        return q - self.target, np.eye(len(q))

    def constraint(self, q):
        return self.prob.constraint(q)

    def constraint_jac(self, q):
        return self.prob.constraint_jac(q)


STALL_WAYPOINTS = 10  # a steering that gets no closer to its target for this long is abandoned


def _transition(res: Resolved, kj: np.ndarray, qa: np.ndarray, qb: np.ndarray, start: int):
    """Track qa up to `start`, then steer onto qb, joining it when within 1e-6 rad.
    Returns (q, the steering solves by waypoint, the joining waypoint) or None — also
    when the distance to qb has not shrunk for STALL_WAYPOINTS (steering is stuck)."""
    n_wp = res.path.n
    q = qa.copy()
    steered: dict[int, WaypointResult] = {}
    closest, since = np.inf, 0
    for i in range(start + 1, n_wp):
        prob = problem_at(res, i, kj)
        lo, hi = waypoint_bounds(res, i, q[i - 1])
        w = solve_waypoint(_TowardProblem(prob, qb[i]), np.clip(q[i - 1], lo, hi), lo, hi, res.task.solver)
        if w.constraint_violation > res.task.solver.ctol:
            return None
        q[i] = w.q
        distance = float(np.abs(q[i] - qb[i]).max())
        if distance < 1e-6:
            q[i:] = qb[i:]
            return q, steered, i
        steered[i] = w
        closest, since = (distance, 0) if distance < closest - 1e-3 else (closest, since + 1)
        if since >= STALL_WAYPOINTS:
            return None
    return None


def _bridge(res: Resolved, kj: np.ndarray, qa: np.ndarray, qb: np.ndarray, via: np.ndarray, c: int, i: int,
            j: int):
    """qa up to waypoint i, a bridge to qb at waypoint j, then qb. The bridge runs along
    `via` — configurations at waypoint c from qa[c] to qb[c] — at a uniform pace, shifted
    by how the two tracks move between i and j (two points: straight from qa[i] to
    qb[j]), each point projected onto its pose. Returns (q, the bridge's points as
    solver results), or None where a projection fails or a step exceeds the step bound."""
    from .problem import project_to_pose

    arm, s = res.arm, res.task.solver
    seg = np.abs(np.diff(via, axis=0)).max(axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.concatenate([qa[:i + 1], qb[i + 1:]])
    bridged: dict[int, WaypointResult] = {}
    for k in range(i + 1, j):
        t = (k - i) / (j - i)
        m = min(int(np.searchsorted(cum, t * cum[-1], side="right")) - 1, len(seg) - 1)
        u = (t * cum[-1] - cum[m]) / max(seg[m], 1e-12)
        if len(via) == 2:  # straight: from qa[i] to qb[j]
            guess = (1 - t) * qa[i] + t * qb[j]
        else:
            guess = (1 - u) * via[m] + u * via[m + 1] + (1 - t) * (qa[k] - qa[c]) + t * (qb[k] - qb[c])
        prob = problem_at(res, k, kj)
        q[k] = project_to_pose(prob, np.clip(guess, arm.lower, arm.upper), arm.lower, arm.upper, steps=10, tol=s.ctol)
        viol = float(np.abs(prob.constraint(q[k])).max())
        if viol > s.ctol:
            return None
        bridged[k] = WaypointResult(q=q[k], success=True, message="bridge between two tracks", iterations=0,
                                    constraint_violation=viol, time_s=0.0)
    for k in range(i + 1, j + 1):
        if np.any(np.abs(q[k] - q[k - 1]) > step_limit(res, k) * (1 + STEP_SLACK) + STEP_SLACK):
            return None
    return q, bridged


VIA_STEP_RAD = 0.5  # the coarse steering at a crossing that finds a way round for a bridge
VIA_STEPS = 40


def _via_path(res: Resolved, prob, qa: np.ndarray, qb: np.ndarray) -> np.ndarray | None:
    """Null-space steering from qa to qb at one waypoint's pose in steps of up to
    VIA_STEP_RAD: larger steps than a timed path allows step over what blocks the fine
    steering; `_bridge` then spreads the way over as many waypoints as the bound needs."""
    arm = res.arm
    points = [qa]
    q = qa
    for _ in range(VIA_STEPS):
        lo, hi = np.maximum(arm.lower, q - VIA_STEP_RAD), np.minimum(arm.upper, q + VIA_STEP_RAD)
        w = solve_waypoint(_TowardProblem(prob, qb), np.clip(q, lo, hi), lo, hi, res.task.solver)
        if w.constraint_violation > res.task.solver.ctol or np.abs(w.q - q).max() < 1e-9:
            return None
        q = w.q
        points.append(q)
        if np.abs(q - qb).max() < 1e-6:
            return np.array(points)
    return None


BRIDGE_EXTRA = (0, 1, 2, 4)  # waypoints added to the shortest bridge a crossing allows…
BRIDGE_STRETCH = (1.25, 1.5, 2.0)  # …and longer ones, as multiples of it


def _crossings(ea: np.ndarray, eb: np.ndarray) -> list[int]:
    """Indices where track b becomes better than track a by more than GAIN_DEG."""
    better = eb < ea - GAIN_DEG
    return [int(i) for i in np.flatnonzero(better[1:] & ~better[:-1]) + 1]


SEGMENT_PAD = 10  # waypoints added on each side of a stretch that is refined as a whole
SEGMENT_MAX = 60  # longest stretch refined at once (variables = length × joints)
# SLSQP iterations per stretch: at 60 waypoints × 7 joints an iteration costs ~0.2 s. On
# bench/feasible_tasks.py --pose x,y,z --count 1, dp takes 58 s with 300 and 41 s with
# 100, to the same axis errors
REFINE_MAXITER = 100


def _bad_segments(err: np.ndarray, bound: np.ndarray, limit: float) -> list[tuple[int, int]]:
    """Stretches [a, b] where the trajectory misses the limit but each waypoint alone meets it."""
    fixable = (err > limit) & (bound <= limit)
    idx = np.flatnonzero(fixable)
    if idx.size == 0:
        return []
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > SEGMENT_PAD) + 1)
    n_wp = len(err)
    return [(max(0, int(r[0]) - SEGMENT_PAD), min(n_wp - 1, int(r[-1]) + SEGMENT_PAD)) for r in runs]


def _increments(res: Resolved, q: np.ndarray, a: int, b: int):
    """The joint increments of q[a..b] as linear rows: D·x + const (x = q[a..b] flattened),
    one row per joint and step, including the steps to the fixed neighbours q[a−1] and
    q[b+1]; and their step bounds lim. Rows of joints without a velocity limit are left out."""
    n, k = res.arm.n, b - a + 1
    pairs = [(i, i - 1) for i in range(max(a, 1), b + 1)]
    if b + 1 < res.path.n:
        pairs.append((b + 1, b))
    lim = np.concatenate([step_limit(res, i, j) for i, j in pairs])
    d_mat = np.zeros((len(pairs) * n, k * n))
    const = np.zeros(len(pairs) * n)
    for r, (i, j) in enumerate(pairs):
        rows = slice(r * n, (r + 1) * n)
        for idx, sign in ((i, 1.0), (j, -1.0)):
            if a <= idx <= b:
                d_mat[rows, (idx - a) * n:(idx - a + 1) * n] = sign * np.eye(n)
            else:
                const[rows] += sign * q[idx]
    finite = np.isfinite(lim)
    return d_mat[finite], const[finite], lim[finite]


def _stretch_slsqp(res: Resolved, q: np.ndarray, a: int, b: int, fun, eq, eq_jac, extra_ineq=None,
                   maxiter: int = REFINE_MAXITER, pose=None) -> np.ndarray | None:
    """SLSQP over q[a..b] with the equalities `eq` (the pose, and more), the step bounds
    (`_increments`) and `extra_ineq` = (fun, jac) ≥ 0; the new trajectory, or None when the
    pose (`pose(x)`, default `eq`) is off by more than ctol or a step exceeds its bound."""
    from scipy.optimize import minimize

    d_mat, const, lim = _increments(res, q, a, b)
    k = b - a + 1
    ineq_jac = np.vstack([-d_mat, d_mat])

    def ineq(x):
        return np.concatenate([lim - (d_mat @ x + const), lim + (d_mat @ x + const)])

    cons = [{"type": "eq", "fun": eq, "jac": eq_jac},
            {"type": "ineq", "fun": ineq, "jac": lambda x: ineq_jac}]
    if extra_ineq is not None:
        cons.append({"type": "ineq", "fun": extra_ineq[0], "jac": extra_ineq[1]})
    bounds = list(zip(np.tile(res.arm.lower, k), np.tile(res.arm.upper, k)))
    x = minimize(fun, q[a:b + 1].ravel(), jac=True, method="SLSQP", bounds=bounds, constraints=cons,
                 options={"maxiter": maxiter, "ftol": 1e-12}).x
    if np.abs((pose or eq)(x)).max() > res.task.solver.ctol or (d_mat @ x + const - lim).max() > 1e-9 * (1 + lim.max()):
        return None
    out = q.copy()
    out[a:b + 1] = x.reshape(k, res.arm.n)
    return out


def refine_segment(res: Resolved, kj: np.ndarray, q: np.ndarray, a: int, b: int) -> np.ndarray | None:
    """Optimise q[a..b] jointly: Σ surrogate, pose held at each waypoint, |Δq| ≤ step bound
    (also to the fixed neighbours q[a−1] and q[b+1]). Returns the new trajectory or None."""
    n = res.arm.n
    probs = [problem_at(res, i, kj) for i in range(a, b + 1)]

    def raw(x):
        g, grad = 0.0, np.zeros_like(x)
        for j, pr in enumerate(probs):
            gj, dj = pr.value_and_grad(x[j * n:(j + 1) * n])
            g += gj
            grad[j * n:(j + 1) * n] = dj
        return g, grad

    scale = 1.0 / max(raw(q[a:b + 1].ravel())[0], 1e-12)  # SLSQP stops early on a tiny objective

    def fun(x):
        g, grad = raw(x)
        return scale * g, scale * grad

    def eq(x):
        return np.concatenate([pr.constraint(x[j * n:(j + 1) * n]) for j, pr in enumerate(probs)])

    def eq_jac(x):
        return stack_blocks([pr.constraint_jac(x[j * n:(j + 1) * n]) for j, pr in enumerate(probs)], n)

    return _stretch_slsqp(res, q, a, b, fun, eq, eq_jac)


# the exact-axis stretches are shorter and capped lower than the surrogate's: where no such
# trajectory exists, SLSQP keeps iterating on an inconsistent subproblem whose cost grows
# with the cube of the stretch's variables
EXACT_MAX = 40
EXACT_MAXITER = 50


def refine_exact(res: Resolved, kj: np.ndarray, q: np.ndarray, a: int, b: int, exact: np.ndarray) -> np.ndarray | None:
    """Find q[a..b] with the major axis exactly on the desired one at the waypoints marked
    `exact` (N,) bool (`ellipse.exact_axis_conditions` as constraints), the pose held and
    |Δq| within the step bounds, as close to q as possible (least squares in joint space).
    The conditions stay smooth where the ellipse is nearly round, so the trajectory can
    turn the axis there (a polyline's corner) faster than θ's surrogate lets a solver see.
    Returns the new trajectory, None where it is not found or the mode has no single axis
    (perpendicular in 3-D)."""
    n = res.arm.n
    idx = [i for i in range(a, b + 1) if exact[i]]
    frames = {i: ellipse.axis_frame(res.desired[i], res.mode) for i in idx}
    if not idx or any(f is None for f in frames.values()):
        return None
    probs = {i: problem_at(res, i, kj) for i in range(a, b + 1)}
    x0 = q[a:b + 1].ravel().copy()

    def at(x, i):
        return x[(i - a) * n:(i - a + 1) * n]

    def conditions(x, grad):
        return {i: probs[i].exact_axis(at(x, i), frames[i], grad=grad) for i in idx}

    def fun(x):
        r = x - x0
        return 0.5 * float(r @ r), r

    def pose(x):
        return np.concatenate([probs[i].constraint(at(x, i)) for i in probs])

    def eq(x):
        held = conditions(x, False)
        return np.concatenate([pose(x)] + [held[i][0] for i in idx])

    cols = [i - a for i in idx]

    def eq_jac(x):
        held = conditions(x, True)
        return np.vstack([stack_blocks([probs[i].constraint_jac(at(x, i)) for i in probs], n),
                          stack_blocks([held[i][2] for i in idx], n, cols, len(x))])

    def ineq(x):
        return np.concatenate([c[1] for c in conditions(x, False).values()])

    def ineq_jac(x):
        held = conditions(x, True)
        return stack_blocks([held[i][3] for i in idx], n, cols, len(x))

    return _stretch_slsqp(res, q, a, b, fun, eq, eq_jac, (ineq, ineq_jac), maxiter=EXACT_MAXITER, pose=pose)


def _pair_toward(res: Resolved, kj: np.ndarray, k: int, qa: np.ndarray, qb: np.ndarray,
                 target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pair (qa at waypoint k, qb at k+1) moved as near the trajectory `target` (N,n) as
    it can go while it still holds the pose and the axis exactly at both and stays within
    one step bound of itself (SLSQP from the pair, joints scaled by their step bounds):
    the closest pair may lie far from the trajectory, and a track grown from it then takes
    long to get back. The pair unchanged where SLSQP ends outside those conditions."""
    from scipy.optimize import minimize

    n = res.arm.n
    eq, eq_jac, margins, margins_jac = pair_conditions(res, kj, k, 2 * n)
    lim = step_limit(res, k + 1)
    w = np.tile(step_weights(lim), 2)
    goal = target[k:k + 2].ravel()
    finite = np.isfinite(lim)
    d = np.zeros((n, 2 * n))
    d[:, :n], d[:, n:] = np.eye(n), -np.eye(n)
    d = d[finite]

    def fun(x):
        r = x - goal
        return 0.5 * float(r @ (w * r)), w * r

    def ineq(x):
        return np.concatenate([margins(x), lim[finite] - d @ x, lim[finite] + d @ x])

    def ineq_jac(x):
        return np.vstack([margins_jac(x), -d, d])

    x = minimize(fun, np.r_[qa, qb], jac=True, method="SLSQP", bounds=list(zip(np.tile(res.arm.lower, 2),
                                                                                 np.tile(res.arm.upper, 2))),
                 constraints=[{"type": "eq", "fun": eq, "jac": eq_jac},
                              {"type": "ineq", "fun": ineq, "jac": ineq_jac}],
                 options={"maxiter": EXACT_STEP_MAXITER, "ftol": 1e-12}).x
    if np.abs(eq(x)).max() > res.task.solver.ctol or ineq(x).min() < -1e-9:
        return qa, qb
    return x[:n], x[n:]


def _exact_track(res: Resolved, kj: np.ndarray, k: int, qa: np.ndarray, qb: np.ndarray, exact: np.ndarray,
                 target: np.ndarray, target_err: np.ndarray, free: np.ndarray):
    """A full-length track through a pair (qa at waypoint k, qb at k+1, within one step
    bound) that holds the axis exactly across a corner, grown outward from it back onto the
    trajectory `target` (N,n; its axis errors target_err [deg]): at each waypoint marked
    `exact`, the configuration nearest the target's that holds the axis exactly
    (`reachable.exact_step`), until the target is one step away where it meets the axis
    (≤ EXACT_BOUND_DEG), and the target from there on. Where a step fails or the waypoint
    alone cannot hold the axis, swept on under the step bounds. Free joints follow the target."""
    n_wp = res.path.n
    q = target.copy()
    q[k], q[k + 1] = qa, qb

    def held(i: int, how: str) -> WaypointResult:
        return WaypointResult(q=q[i], success=True, message=f"{EXACT_HOW} ({how})", iterations=0,
                              constraint_violation=float(np.abs(problem_at(res, i, kj).constraint(q[i])).max()),
                              time_s=0.0)

    results = {i: held(i, "a corner pair") for i in (k, k + 1)}
    for order, prev in ((list(range(k + 2, n_wp)), k + 1), (list(range(k - 1, -1, -1)), k)):
        before = None
        grown = 0
        for i in order:
            reach = (np.abs(target[i] - q[prev]) <= step_limit(res, i, prev)) | free  # free joints follow the target
            if target_err[i] <= EXACT_BOUND_DEG and np.all(reach):
                rest = [j for j in order if (j - i) * (i - prev) >= 0]  # i and beyond
                q[rest] = target[rest]
                results.update({j: held(j, "back on its track") for j in rest})
                grown = len(order)
                break
            x = None
            if exact[i]:
                start = q[prev] if before is None else 2.0 * q[prev] - before
                x = exact_step(res, kj, i, start, target[i], q[prev], prev)
            if x is None:
                break
            q[i] = x
            results[i] = held(i, "grown from a corner")
            before, prev = q[prev], i
            grown += 1
        rest = order[grown:]
        if rest:
            sweep(res, kj, rest, q[prev], q, results, q[prev], prev)
    q[:, free] = target[:, free]
    return q, results


def _corner_tracks(res: Resolved, kj: np.ndarray, q: np.ndarray, err: np.ndarray, bound: np.ndarray,
                   exact: np.ndarray, free: np.ndarray, spread: int = 1, progress=None, seeds=()) -> list:
    """Tracks through the sharpest corner next to the misses of trajectory q (N,n), err (N,)
    [deg], where each waypoint alone meets the axis (`reachable.sharpest_turn`): from the
    closest pair holding it exactly at neighbouring waypoints there
    (`reachable.closest_exact_pair`), when that pair is within one step bound; over the
    steps up to `spread` waypoints before and after the turn's, searched around q and the
    trajectories `seeds` (N,n). `progress(done, total)` hears of each pair searched for."""
    turn = sharpest_turn(res.desired, err, bound, res.task.verify.max_axis_error_deg)
    if turn is None:
        return []
    steps = range(max(0, turn.waypoint - spread), min(res.path.n - 1, turn.waypoint + spread + 1))
    found = []
    for done, k in enumerate(steps):
        if not (exact[k] and exact[k + 1]) or exact_step(res, kj, k, q[k], q[k]) is None:
            continue  # a pair is searched for only where the waypoint alone holds the axis exactly
        if progress is not None:
            progress(done, len(steps))
        pair = closest_exact_pair(res, kj, k, np.stack([q[k]] + [t[k] for t in seeds]))
        if pair is not None and pair[0] <= 1.0:
            qa, qb = _pair_toward(res, kj, k, pair[1], pair[2], q)
            found.append(_exact_track(res, kj, k, qa, qb, exact, q, err, free))
        if progress is not None:
            progress(done + 1, len(steps))
    return found


def _connect(res: Resolved, kj: np.ndarray, track_q: list, track_res: list, errs: list, a: int, b: int) -> None:
    """Transition and bridge tracks from track a onto track b where b becomes better
    (`_crossings`), appended to the lists (joint angles, solver results, axis errors)."""
    n_wp = res.path.n
    for c in _crossings(errs[a], errs[b])[:2]:
        steps = np.abs(track_q[a][c] - track_q[b][c]) / np.maximum(step_limit(res, max(c, 1)), 1e-12)
        length = int(np.ceil(steps.max()))
        best = None
        for start in sorted({max(0, c - k * max(1, length)) for k in range(2)}):
            found = _transition(res, kj, track_q[a], track_q[b], start)
            if found is None:
                continue
            e = evaluate(res, found[0], kj).axis_error_deg
            if best is None or e.sum() < best[1].sum():
                best = (found, e)
        if best is not None:
            (q, steered, joined), e = best
            results = dict(track_res[a])  # qa before the transition, the steering, then qb
            results.update(steered)
            results.update({i: track_res[b][i] for i in range(joined, n_wp)})
            track_q.append(q)
            track_res.append(results)
            errs.append(e)
        # bridges across the crossing, straight or along a coarse null-space way round,
        # as short as the step bound allows and a few longer
        bridges = []
        ways = [np.array([track_q[a][c], track_q[b][c]])]
        way = _via_path(res, problem_at(res, c, kj), track_q[a][c], track_q[b][c])
        if way is not None:
            ways.append(way)
        for via in ways:
            need = (np.abs(np.diff(via, axis=0)) / np.maximum(step_limit(res, max(c, 1)), 1e-12)).max(axis=1).sum()
            shortest = int(np.ceil(need)) + 1
            for span in sorted({shortest + e for e in BRIDGE_EXTRA} |
                               {int(shortest * f) for f in BRIDGE_STRETCH}):
                i = max(0, c - span // 2 - 1)
                j = min(n_wp - 1, i + span)
                found = _bridge(res, kj, track_q[a], track_q[b], via, c, i, j) if j > i + 1 else None
                if found is not None:
                    bridges.append((found, i, j, evaluate(res, found[0], kj).axis_error_deg))
        if bridges:
            (q, bridged), i, j, e = min(bridges, key=lambda bq: bq[3].sum())
            results = {k: track_res[a][k] for k in range(i + 1)}
            results.update(bridged)
            results.update({k: track_res[b][k] for k in range(j, n_wp)})
            track_q.append(q)
            track_res.append(results)
            errs.append(e)


def _anchor_track(res: Resolved, kj: np.ndarray, q_anchor: np.ndarray, a: int, q_first: np.ndarray,
                  free: np.ndarray):
    """A full-length track through waypoint a from q_anchor: swept forward and backward
    under the step bounds. Its free joints follow q_first, so a switch never waits for them."""
    n_wp = res.path.n
    q = np.zeros_like(q_first)
    results: dict[int, WaypointResult] = {}
    sweep(res, kj, [a], q_anchor, q, results)  # re-solve the anchor itself (records its result)
    sweep(res, kj, range(a + 1, n_wp), q[a], q, results, q[a], a)
    sweep(res, kj, range(a - 1, -1, -1), q[a], q, results, q[a], a)
    q[:, free] = q_first[:, free]
    return q, results


def _follow(res: Resolved, kj: np.ndarray, guide: np.ndarray, optimise: bool):
    """A track that follows `guide` (N,n; near the pose, e.g. the sampled dp's path), each
    step within the step bound: with `optimise`, each waypoint's objective minimised
    within one step bound of the guide, so the track keeps the guide's global course;
    else the configuration on the pose nearest the guide (the guide's own axis errors).
    Returns (q, results) or None where no configuration on the pose is found."""
    s = res.task.solver
    q = np.zeros_like(guide)
    results: dict[int, WaypointResult] = {}
    for i in range(res.path.n):
        prob = problem_at(res, i, kj)
        lo, hi = waypoint_bounds(res, i, q[i - 1] if i else None)
        reach = step_limit(res, max(i, 1))
        boxes = [(np.maximum(lo, guide[i] - reach), np.minimum(hi, guide[i] + reach)), (lo, hi)]
        goal = prob if optimise else _TowardProblem(prob, guide[i])
        tries = [(goal, guide[i], b) for b in boxes] + ([(prob, q[i - 1], boxes[1])] if i else [])
        for problem, start, (b_lo, b_hi) in tries:  # last: plain continuation, rejoining the guide later
            if np.any(b_lo > b_hi):
                continue
            w = solve_waypoint(problem, np.clip(start, b_lo, b_hi), b_lo, b_hi, s)
            if w.constraint_violation <= s.ctol:
                break
        else:
            return None
        w.success = True
        w.axis_error_deg = prob.axis_error_deg(w.q)
        q[i], results[i] = w.q, w
    return q, results


CORNER_STAGE = "dp: a track through the corner"
SAMPLE_STAGE = "dp: sampling each waypoint's null space"
REPAIR_STAGE = "dp repair (bound, tracks, transitions)"
REFINE_STAGE = "dp: refining stretches as a whole"
EXACT_HOW = "the axis held exactly"


def _if_better(res: Resolved, kj: np.ndarray, refined: np.ndarray | None, err: np.ndarray):
    """(refined, its axis errors) when it costs less than err (`dp_cost` summed), else None."""
    if refined is None:
        return None
    limit = res.task.verify.max_axis_error_deg
    e_new = evaluate(res, refined, kj).axis_error_deg
    return (refined, e_new) if dp_cost(e_new, limit).sum() < dp_cost(err, limit).sum() else None


def _refine_exact_widening(res: Resolved, kj: np.ndarray, q: np.ndarray, err: np.ndarray, a: int, b: int,
                           exact: np.ndarray):
    """`refine_exact` on q[a..b]; where that finds nothing better, on the stretch widened by
    SEGMENT_PAD waypoints on each side, and again, while it stays within EXACT_MAX: where the
    velocity bounds bind, the trajectory has to start moving towards the exact-axis
    configurations earlier than the misses show (a fast arc misses only at its last 7
    waypoints, and only a stretch from 18 before them finds the exact trajectory). Each
    improvement is kept and widened on from while the stretch still misses.
    (q, axis errors, first, last waypoint refined: the widest improved stretch) or None."""
    n_wp, limit = res.path.n, res.task.verify.max_axis_error_deg
    lo_i, hi_i = a, b
    best = None
    while hi_i - lo_i + 1 <= EXACT_MAX:
        better = _if_better(res, kj, refine_exact(res, kj, q, lo_i, hi_i, exact), err)
        if better is not None:  # kept, and widened on from it while the stretch still misses
            q, err = better
            best = (q, err, lo_i, hi_i)
            if err[a:b + 1].max() <= limit:
                break
        if lo_i == 0 and hi_i == n_wp - 1:
            break
        lo_i, hi_i = max(0, lo_i - SEGMENT_PAD), min(n_wp - 1, hi_i + SEGMENT_PAD)
    return best


def repair(res: Resolved, kj: np.ndarray, first: Optimized, progress=None) -> Optimized:
    """Return `first` when it meets the axis threshold, else the DP-linked best of several
    tracks. `progress(stage, done, total)` hears of the pairs searched for at a corner
    (CORNER_STAGE), of the sampled waypoints (SAMPLE_STAGE), of each track pair looked at
    (REPAIR_STAGE) and of each stretch refined as a whole (REFINE_STAGE)."""
    limit = res.task.verify.max_axis_error_deg
    e_first = np.array([w.axis_error_deg for w in first.waypoints])
    if not np.all(np.isfinite(e_first)):
        e_first = evaluate(res, first.q, kj).axis_error_deg
    if e_first.max() <= limit:
        return first
    n_wp = res.path.n
    free = free_joints(res.arm, res.pose_idx)

    def heard(stage: str):
        return None if progress is None else (lambda i, n: progress(stage, i, n))

    # a corner first (cheap, before any sampling): a track through the closest pair that holds
    # the axis exactly there, grown outward; when it meets the threshold everywhere, it is the result
    for q, results in _corner_tracks(res, kj, first.q, e_first, np.zeros(n_wp), np.ones(n_wp, dtype=bool), free,
                                     spread=0, progress=heard(CORNER_STAGE)):
        if evaluate(res, q, kj).axis_error_deg.max() <= limit:
            return Optimized(q=q, waypoints=[results[i] for i in range(n_wp)])

    pairs_heard = heard(REPAIR_STAGE)
    sampled = sampled_path(res, kj, first.q, progress=heard(SAMPLE_STAGE))
    guided = [] if sampled is None else [g for g in (_follow(res, kj, sampled.q, o) for o in (False, True)) if g]
    bound = waypoint_bound(res, kj, [first.q] + [g[0] for g in guided], starts=4,
                           seeds=sampled.best_q if sampled is not None else None,
                           seed_errors=sampled.best_error_deg if sampled is not None else None)
    gap = e_first - bound.best_axis_error_deg
    track_q = [first.q]
    track_res = [{i: w for i, w in enumerate(first.waypoints)}]
    for a in _anchors(gap, ANCHORS):
        q, results = _anchor_track(res, kj, bound.q[a], a, first.q, free)
        track_q.append(q)
        track_res.append(results)
    # anchors on the same branch give the same track: keep one of each
    kept = [t for t in range(len(track_q))
            if all(np.abs(track_q[t] - track_q[u]).max() > 1e-3 for u in range(t))]
    track_q = [track_q[t] for t in kept]
    track_res = [track_res[t] for t in kept]
    errs = [evaluate(res, q, kj).axis_error_deg for q in track_q]
    base_tracks = len(track_q)
    pairs = [(a, b) for a in range(base_tracks) for b in range(base_tracks) if a != b]
    # transitions between every two tracks, where one becomes better than the other
    for done, (a, b) in enumerate(pairs):
        if pairs_heard is not None:
            pairs_heard(done, len(pairs))
        _connect(res, kj, track_q, track_res, errs, a, b)
    for q, results in guided:
        _add_track(res, kj, track_q, track_res, errs, q, results)
    if pairs_heard is not None:
        pairs_heard(len(pairs), len(pairs))
    qs, e_all, choice, err = _relink(res, track_q, errs)
    # where the link still misses although the waypoint alone meets the threshold: tracks
    # from there too (the first anchors sat where the first result was worst), linked again
    missed = np.where((err > limit) & (bound.best_axis_error_deg <= limit), err - bound.best_axis_error_deg, 0.0)
    again = _anchors(missed, ANCHORS)
    if again:
        linked = sorted(set(choice.tolist()))
        for a in again:
            _add_track(res, kj, track_q, track_res, errs, *_anchor_track(res, kj, bound.q[a], a, first.q, free))
            t = len(track_q) - 1
            for u in linked:  # onto and off the tracks the link uses
                _connect(res, kj, track_q, track_res, errs, u, t)
                _connect(res, kj, track_q, track_res, errs, t, u)
        qs, e_all, choice, err = _relink(res, track_q, errs)
    exact = bound.best_axis_error_deg <= EXACT_BOUND_DEG
    # where it still misses next to a corner: tracks through the closest exact pair there
    corner = _corner_tracks(res, kj, qs[choice, np.arange(n_wp)], err, bound.best_axis_error_deg, exact, free,
                            progress=heard(CORNER_STAGE), seeds=[bound.q, first.q])
    if corner:
        for q, results in corner:
            _add_track(res, kj, track_q, track_res, errs, q, results)
        qs, e_all, choice, err = _relink(res, track_q, errs)
    q = qs[choice, np.arange(n_wp)]
    waypoints = [track_res[choice[i]][i] for i in range(n_wp)]
    # each stretch first with the axis held exactly where the bound is 0 (it can turn through
    # a nearly round ellipse at a corner), then with the surrogate summed where it still
    # misses; long stretches in consecutive pieces
    plan = [(how, lo_i, min(b, lo_i + longest - 1))
            for a, b in _bad_segments(err, bound.best_axis_error_deg, limit)
            for how, longest in ((EXACT_HOW, EXACT_MAX), ("the surrogate", SEGMENT_MAX))
            for lo_i in range(a, b + 1, longest)]
    refine_heard = heard(REFINE_STAGE)
    for done, (how, lo_i, hi_i) in enumerate(plan):
        if refine_heard is not None:
            refine_heard(done, len(plan))
        if err[lo_i:hi_i + 1].max() <= limit:
            continue
        if how == EXACT_HOW:
            better = _refine_exact_widening(res, kj, q, err, lo_i, hi_i, exact)
        else:
            better = _if_better(res, kj, refine_segment(res, kj, q, lo_i, hi_i), err)
            better = None if better is None else (*better, lo_i, hi_i)
        if better is None:
            continue
        q, err, lo_i, hi_i = better
        for i in range(lo_i, hi_i + 1):
            w = waypoints[i]
            waypoints[i] = WaypointResult(
                q=q[i], success=True, message=f"refined with its stretch ({how})", iterations=w.iterations,
                constraint_violation=float(np.abs(problem_at(res, i, kj).constraint(q[i])).max()), time_s=w.time_s)
    if plan and refine_heard is not None:
        refine_heard(len(plan), len(plan))
    out = Optimized(q=q, waypoints=waypoints)
    # every track's waypoint is a solution found for that waypoint too: the bound is the best of all
    found_e = np.concatenate([bound.best_axis_error_deg[None], e_all, err[None]])
    found_q = np.concatenate([bound.q[None], qs, q[None]])
    best = np.argmin(found_e, axis=0)
    out.bound_deg = found_e[best, np.arange(n_wp)]
    out.bound_q = found_q[best, np.arange(n_wp)]
    return out

