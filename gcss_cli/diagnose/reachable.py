"""What each waypoint alone can reach: a multi-start estimate of the least axis error
(the best found, not a proven bound; the code and the report keep the name `bound`).

Shown next to the trajectory's axis error when a task fails, so the user sees
whether the limit is the robot and Kj (the estimate itself is high) or the trajectory
(continuity and velocity limits keep it above a low estimate).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from gcss_cli.core.problem import WaypointProblem, asked, project_to_pose, stack_blocks
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import problem_at, solve_waypoint, step_limit, step_ratios
from gcss_cli.model import ellipse
from gcss_cli.model.kinematics import free_joints
from gcss_cli.strategy.exact import exact_step


@dataclass
class WaypointBound:
    """The lowest axis error found for each waypoint solved alone, and where."""

    best_axis_error_deg: np.ndarray  # (N,) lowest axis error found for each waypoint alone
    q: np.ndarray  # (N,n) where it was found


@dataclass(frozen=True)
class DiagnoseTuning:
    """The diagnose stage's knobs; each default with the rule it follows."""

    random_every: int = 4  # random restarts at every 4th waypoint (and the ends); continuation links the rest
    corner_deg: float = 5.0  # a turn of the desired axis between neighbouring waypoints above this is a corner…
    kink: float = 3.0  # …when it is also this many times the mean turn of the steps around it (a smooth curve is none)
    near_corner: int = 10  # [waypoints] a miss this close to a corner is put down to it
    exact_bound_deg: float = 1e-3  # a waypoint whose bound is below this holds the axis exactly on its own
    pair_starts: int = 30  # multi-start of the closest exact pair (`closest_exact_pair` says how they are spread)
    # SLSQP iterations a start of the closest exact pair: the starts that find a pair converge
    # within it, and those that do not stop sooner (`bench/studies/pair_maxiter.py`: the same
    # pairs as with 100 on every task it runs)
    pair_maxiter: int = 40


DIAGNOSE = DiagnoseTuning()


def waypoint_bound(res: Resolved, kj: np.ndarray, guesses: list[np.ndarray], starts: int = 8,
                   seed: int = 0, seeds: np.ndarray | None = None,
                   tuning: DiagnoseTuning = DIAGNOSE) -> WaypointBound:
    """Per waypoint, within the joint limits only (no step bounds): the best of the given
    trajectories' q_i, one start per waypoint from `seeds` (N,n) — the best of the sampled
    self-motion manifold (`strategy.global_search`) — or, where none are given, `starts`
    random null-space seeds (at every `tuning.random_every`-th waypoint and the ends), and
    continuation — a forward pass seeded by the previous waypoint's best and a backward
    pass seeded by the next one's, so a good solution found anywhere spreads along its
    branch. The manifold is sampled far more densely than a few random seeds: after it,
    they change no bound of `make bench` or `make bench-hard`. Every start counts
    once it holds the pose, not only the optimum reached from it: the optimum minimises
    θ/β (Eq. 9/10), so it can trade a little axis error for a higher β.
    """
    arm, s = res.arm, res.solver
    rng = np.random.default_rng(seed)
    lo_f, hi_f = arm.sampling_range
    n_wp = res.path.n
    best = np.full(n_wp, np.inf)
    best_q = np.zeros((n_wp, arm.n))
    probs = [problem_at(res, i, kj) for i in range(n_wp)]

    def keep_if_better(i: int, q: np.ndarray) -> None:
        if np.abs(probs[i].constraint(q)).max() <= s.ctol:
            e = probs[i].axis_error_deg(q)
            if e < best[i]:
                best[i], best_q[i] = e, q

    def consider(i: int, q0: np.ndarray) -> None:
        prob = probs[i]
        q0 = project_to_pose(prob, np.clip(q0, arm.lower, arm.upper), arm.lower, arm.upper, steps=20)
        # the start itself holds the pose too: the solver's optimum trades the axis against
        # β (Eq. 9/10), so a start can have the lower axis error (a sampled manifold point)
        keep_if_better(i, q0)
        keep_if_better(i, solve_waypoint(prob, q0, arm.lower, arm.upper, s).q)

    for i in range(n_wp):
        for g in guesses:  # the given trajectories count as found: never above them
            keep_if_better(i, g[i])
    for i in range(n_wp):
        if best[i] < 1e-6:
            continue
        if seeds is not None:
            consider(i, seeds[i])
        if i > 0 and np.isfinite(best[i - 1]):
            consider(i, best_q[i - 1])
        if seeds is None and (i % tuning.random_every == 0 or i == n_wp - 1):
            anchor = guesses[0][i] if guesses else best_q[i]
            for k in range(starts):
                if best[i] < 1e-6:
                    break
                consider(i, rng.uniform(lo_f, hi_f) if k % 2 else
                         np.clip(anchor + 0.7 * rng.standard_normal(arm.n), lo_f, hi_f))
    for i in range(n_wp - 2, -1, -1):
        if best[i] > best[i + 1] + 1e-9 and np.isfinite(best[i + 1]):
            consider(i, best_q[i + 1])
    return WaypointBound(best_axis_error_deg=best, q=best_q)


@dataclass
class BranchJumps:
    """Where the per-waypoint best configurations are not one executable path."""

    count: int  # steps between consecutive best configurations above the step bound
    waypoint: int  # the largest is from this waypoint to the next
    joint: str
    step_rad: float
    times_bound: float  # the largest step over its bound


def branch_jumps(res: Resolved, bound_q: np.ndarray) -> BranchJumps:
    """Steps between consecutive per-waypoint best configurations, against the step bound
    (v_max·Δt when timed, the jump threshold when not), joints that move neither the
    position nor a held rotation left out. Many large ones: the bound lies on branches
    a continuous trajectory cannot follow, so the trajectory stays above it. A continuous
    (unbounded) joint's step is taken modulo one turn: a configuration and the same one a
    turn further are the same pose, not a jump.
    """
    q = unwrapped(res, bound_q)
    ratio = step_ratios(res, q)
    ratio[:, free_joints(res.arm, res.pose_idx)] = 0.0
    i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return BranchJumps(count=int((ratio.max(axis=1) > 1.0).sum()), waypoint=int(i), joint=res.arm.joint_names[j],
                       step_rad=float(abs(q[i + 1, j] - q[i, j])), times_bound=float(ratio[i, j]))


def unwrapped(res: Resolved, q: np.ndarray) -> np.ndarray:
    """Q (N,n) with each continuous joint's values shifted by whole turns so that no step of
    it exceeds half a turn (np.unwrap); bounded joints unchanged.
    """
    out = np.array(q, dtype=float)
    continuous = ~np.isfinite(res.arm.lower) & ~np.isfinite(res.arm.upper)
    if continuous.any():
        out[:, continuous] = np.unwrap(out[:, continuous], axis=0)
    return out


@dataclass
class AxisTurn:
    """A sharp turn of the desired axis next to waypoints the trajectory misses."""

    waypoint: int  # the desired axis turns from this waypoint to the next
    turn_deg: float
    missed: int  # waypoints within `near_corner` of it that miss although each alone meets the threshold
    # filled in by `exact_pair_gap`: the widest of the closest exact pairs at the corner
    # (`closest_exact_pair`), as the largest joint step over its bound, and where
    pair_step_bounds: float | None = None
    pair_waypoint: int | None = None


def limited_by_trajectory(axis_error_deg: np.ndarray, bound_deg: np.ndarray, limit_deg: float) -> np.ndarray:
    """The waypoints (N,) bool that the trajectory misses (axis error [deg] above limit_deg)
    although each alone meets the threshold (its per-waypoint bound [deg] does): what the
    trajectory, not the robot and Kj, limits.
    """
    limited: np.ndarray = (axis_error_deg > limit_deg) & (bound_deg <= limit_deg)
    return limited


def sharpest_turn(desired: np.ndarray, axis_error_deg: np.ndarray, bound_deg: np.ndarray,
                  limit_deg: float, tuning: DiagnoseTuning = DIAGNOSE, in_plane: bool = False) -> AxisTurn | None:
    """The sharpest turn the desired axes (N,m; sign irrelevant) ask of the major axis
    (`ellipse.required_turns_deg`; `in_plane`: anywhere in the plane normal to them) between
    neighbouring waypoints within `tuning.near_corner` of a waypoint that the trajectory misses
    although it alone meets the threshold; None when there is no such miss or no corner there
    (a turn above `tuning.corner_deg` and `tuning.kink` times the turns around it).
    The axis turns only as fast as the joints let it, so a corner of the path is where a
    timed trajectory misses first.
    """
    missed = np.flatnonzero(limited_by_trajectory(axis_error_deg, bound_deg, limit_deg))
    if missed.size == 0 or len(desired) < 2:
        return None
    turn = ellipse.required_turns_deg(desired, in_plane)
    near = np.zeros(len(turn), dtype=bool)
    for i in missed:
        near[max(0, i - tuning.near_corner):i + tuning.near_corner] = True
    # a corner is where the path's tangent turns at once: sharper than the steps around it
    # (a sine or an arc sampled coarsely turns as much per step, but everywhere)
    kernel = np.r_[np.ones(3), 0.0, np.ones(3)] / 6.0
    around = np.convolve(np.pad(turn, 3, mode="edge"), kernel, mode="valid")
    corner = (turn > tuning.corner_deg) & (turn > tuning.kink * around)
    if not np.any(near & corner):
        return None
    k = int(np.argmax(np.where(near & corner, turn, -1.0)))
    close = int(np.sum(np.abs(missed - k - 0.5) <= tuning.near_corner))
    return AxisTurn(waypoint=k, turn_deg=float(turn[k]), missed=close)


Conditions = Callable[[np.ndarray], np.ndarray]  # x ↦ values, or x ↦ their Jacobian


def pair_conditions(res: Resolved, kj: np.ndarray, k: int,
                    width: int) -> tuple[Conditions, Conditions, Conditions, Conditions]:
    """The pose and the major axis held exactly (`ellipse.exact_axis_conditions`) at waypoints
    k and k+1, on x = (q_k, q_k+1, …) of `width` entries: (eq, eq_jac, margins,
    margins_jac), the margins ≥ 0.
    """
    frames = tuple(ellipse.exact_frame(res.desired[i], res.mode) for i in (k, k + 1))
    n = res.arm.n
    probs = [problem_at(res, i, kj) for i in (k, k + 1)]

    def each(x: np.ndarray) -> Iterator[tuple[WaypointProblem, ellipse.ExactFrame, np.ndarray]]:
        return zip(probs, frames, (x[:n], x[n:2 * n]))

    def eq(x: np.ndarray) -> np.ndarray:
        return np.concatenate([part for p, f, q in each(x)
                               for part in (p.constraint(q), p.exact_axis(q, f, grad=False)[0])])

    def eq_jac(x: np.ndarray) -> np.ndarray:
        return stack_blocks([np.vstack([p.constraint_jac(q), asked(p.exact_axis(q, f)[2])]) for p, f, q in each(x)],
                            n, width=width)

    def margins(x: np.ndarray) -> np.ndarray:
        return np.concatenate([p.exact_axis(q, f, grad=False)[1] for p, f, q in each(x)])

    def margins_jac(x: np.ndarray) -> np.ndarray:
        return stack_blocks([asked(p.exact_axis(q, f)[3]) for p, f, q in each(x)], n, width=width)

    return eq, eq_jac, margins, margins_jac


def closest_exact_pair(res: Resolved, kj: np.ndarray, k: int, q_near: np.ndarray, seed: int = 0,
                       tuning: DiagnoseTuning = DIAGNOSE,
                       pairs: Sequence[tuple[np.ndarray, np.ndarray]] = ()) -> tuple[float, np.ndarray, np.ndarray] | None:
    """The closest two configurations that hold the pose and the major axis exactly
    (`ellipse.exact_axis_conditions`) at waypoints k and k+1, by multi-start SLSQP from
    `pairs` ((n,) at k and k+1; one holding the axis at both counts as found itself), then
    around `q_near` ((n,) or (m, n)) and anywhere within the joint limits: their distance as
    the largest joint step over its step bound (v_max·Δt, or the jump threshold), and the
    two. Above 1, no executable trajectory holds the axis exactly at both (as far as the
    starts find). None when none is found.
    """
    from scipy.optimize import minimize

    arm, n = res.arm, res.arm.n
    eq, eq_jac, margins, margins_jac = pair_conditions(res, kj, k, 2 * n + 1)
    # joints without a velocity limit, or that move nothing that counts (`free_joints`), are left out
    scale = np.where(free_joints(arm, res.pose_idx), np.inf, step_limit(res, k + 1))

    def parts(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return x[:n], x[n:2 * n]

    # x = (q_k, q_k+1, t): minimise t with |q_k − q_k+1| ≤ t · step bound, per joint
    d = np.zeros((n, 2 * n + 1))
    d[:, :n], d[:, n:2 * n] = np.diag(1 / scale), -np.diag(1 / scale)

    def ineq(x: np.ndarray) -> np.ndarray:
        return np.concatenate([margins(x), x[-1] - d @ x, x[-1] + d @ x])

    t_col = np.zeros((n, 2 * n + 1))
    t_col[:, -1] = 1.0
    t_grad = t_col[0]  # ∂t/∂x

    def ineq_jac(x: np.ndarray) -> np.ndarray:
        return np.vstack([margins_jac(x), t_col - d, t_col + d])

    lo = np.r_[arm.lower, arm.lower, 0.0]
    hi = np.r_[arm.upper, arm.upper, np.inf]
    rng = np.random.default_rng(seed)
    near = np.atleast_2d(q_near)
    lo_f, hi_f = arm.sampling_range
    best = None
    starts = tuning.pair_starts

    def gap(qa: np.ndarray, qb: np.ndarray) -> float:
        return float(np.max(np.abs(qa - qb) / scale))

    def start(s: int) -> np.ndarray:
        if s < len(pairs):  # a given pair, its gap as t
            qa, qb = pairs[s]
            return np.concatenate([qa, qb, [gap(qa, qb)]])
        s -= len(pairs)
        # a third each: around the given configurations (each once as it is), farther from
        # them, and anywhere within the joint limits (the exact-axis set has several branches)
        centre = near[s % len(near)]
        if s < len(near):
            q0 = centre
        elif s < starts // 3:
            q0 = centre + rng.normal(0.0, 0.3, n)
        elif s < 2 * starts // 3:
            q0 = centre + rng.normal(0.0, 1.0, n)
        else:
            q0 = rng.uniform(lo_f, hi_f)
        return np.concatenate([q0, q0, [10.0]])

    for s in range(len(pairs) + starts):
        x0 = np.clip(start(s), lo, np.where(np.isfinite(hi), hi, 1e9))
        x = minimize(lambda x: (x[-1], t_grad.copy()), x0, jac=True, method="SLSQP",
                     bounds=list(zip(lo, hi)), options={"maxiter": tuning.pair_maxiter},
                     constraints=[{"type": "eq", "fun": eq, "jac": eq_jac},
                                  {"type": "ineq", "fun": ineq, "jac": ineq_jac}]).x
        for y in (x, x0) if s < len(pairs) else (x,):  # a given pair holding the axis counts as found
            if np.abs(eq(y)).max() > res.solver.ctol or ineq(y).min() < -1e-9:
                continue
            qa, qb = parts(y)
            if best is None or gap(qa, qb) < best[0]:
                best = (gap(qa, qb), qa.copy(), qb.copy())
    return best


def exact_pair_gap(res: Resolved, kj: np.ndarray, q: np.ndarray, turn: AxisTurn, bound_deg: np.ndarray,
                   seeds: Sequence[np.ndarray] = (), tuning: DiagnoseTuning = DIAGNOSE) -> AxisTurn:
    """`turn` with the widest closest exact pair (`closest_exact_pair`) over the steps into,
    across and out of it (waypoints k−1 → k, k → k+1, k+1 → k+2), searched around the
    trajectory q (N,n) and the trajectories `seeds` (each (N,n), e.g. the baseline IK),
    at the steps whose two waypoints the per-waypoint search found to hold the axis exactly
    on their own (`bound_deg` (N,) at most `tuning.exact_bound_deg`): a pair needs both.
    Above 1: no executable trajectory holds the axis exactly through the corner.
    Unchanged where no pair is found.
    """
    widest = None
    for k in range(max(0, turn.waypoint - 1), min(res.path.n - 1, turn.waypoint + 2)):
        if max(bound_deg[k], bound_deg[k + 1]) > tuning.exact_bound_deg:
            continue
        # the seeds' configurations at k and k+1 start a pair each (where each alone holds the
        # axis there, as the per-waypoint bound's do, the start is a pair already)
        found = closest_exact_pair(res, kj, k, np.stack([q[k]] + [t[k] for t in seeds]), tuning=tuning,
                                   pairs=[(t[k], t[k + 1]) for t in seeds])
        if found is not None and (widest is None or found[0] > widest[0]):
            widest = (found[0], k)
    if widest is None:
        return turn
    return AxisTurn(waypoint=turn.waypoint, turn_deg=turn.turn_deg, missed=turn.missed, pair_step_bounds=widest[0],
                    pair_waypoint=widest[1])


def room_for_steps(res: Resolved, times_bound: float | None) -> tuple[str, float, float] | None:
    """What brings steps of `times_bound` × the step bound within one: the step bound scales
    with the path's duration when timed (every Δt with it) and is the jump threshold when
    not, so either times that factor. (setting, that value, the task's); None when the
    steps are within the bound already or unknown.
    """
    if times_bound is None or times_bound <= 1.0:
        return None
    if res.path.timed:
        now = float(res.path.t[-1] - res.path.t[0])
        return "duration_s", now * times_bound, now
    now = res.solver.jump_threshold_rad
    return "jump_threshold_rad", now * times_bound, now


def room_for_exact_pair(res: Resolved, turn: AxisTurn) -> tuple[str, float, float] | None:
    """What would bring the closest exact pair found at the corner (`exact_pair_gap`) within
    one step bound (`room_for_steps`). A closer pair may need less; the steps into and out
    of the corner may need more.
    """
    return room_for_steps(res, turn.pair_step_bounds)


@dataclass
class ExactBranch:
    """An exact-axis track over the misses: how fast the configurations that hold the axis
    exactly move there.
    """

    start: int  # the track starts at this waypoint (next to the misses)…
    end: int  # …and holds the axis exactly up to this one
    times_bound: float  # its largest joint step over the step bound (v_max·Δt, or the jump threshold)
    waypoint: int  # that step is from this waypoint to the next
    joint: str
    q: np.ndarray  # (end − start + 1, n) the track [rad]
    set_dims: int  # the exact-axis configurations' dimension at a waypoint: 0 = isolated points (one per branch)


def _exact_track_untimed(res: Resolved, kj: np.ndarray, q_start: np.ndarray, order: list[int]) -> np.ndarray | None:
    """From q_start at order[0], the configurations that hold the axis exactly at order[1:],
    each the one nearest the previous (joints scaled by their step bounds, no step bound
    kept): where the exact-axis configurations are isolated points per waypoint (a Panda
    with 5 pose components held and rz free), this follows its branch. None where a step
    finds none.
    """
    track = [q_start]
    for i in order[1:]:
        start = track[-1] if len(track) < 2 else 2.0 * track[-1] - track[-2]  # extrapolated along the branch
        x = exact_step(res, kj, i, start, track[-1])
        if x is None:
            return None
        track.append(x)
    return np.array(track)


def exact_branch_speed(res: Resolved, kj: np.ndarray, q: np.ndarray, axis_error_deg: np.ndarray,
                       bound_deg: np.ndarray, tuning: DiagnoseTuning = DIAGNOSE) -> ExactBranch | None:
    """How fast the axis, held exactly, makes the joints move over the stretch from the first
    to the last miss of trajectory q (N,n) that each waypoint alone can hold exactly: from
    the trajectory's configuration just before it (or just after it, backward, when it starts
    the path), projected onto the exact-axis set, then the exact-axis configuration nearest
    the previous one at every waypoint through it (`_exact_track_untimed`). Its largest
    step over the step bound, when above 1, says that this track is faster than the joints
    may move (from a duration that many times longer on, it fits). Where the exact-axis
    configurations are isolated points at each waypoint (`set_dims` 0), the track is their
    branch, and a slower one would have to be another branch; where they form a set of
    higher dimension, a slower track through it may exist. None when there is no such run
    or the track is lost on the way.
    """
    limit = res.verify.max_axis_error_deg
    missed = (axis_error_deg > limit) & (bound_deg <= tuning.exact_bound_deg)
    if not missed.any():
        return None
    a = int(np.argmax(missed))
    b = len(missed) - 1 - int(np.argmax(missed[::-1]))  # the stretch from the first miss to the last
    if a > 0:
        order = list(range(a - 1, b + 1))
    elif b + 1 < res.path.n:
        order = list(range(b + 1, a - 1, -1))
    else:
        return None  # every waypoint misses: no configuration of the trajectory to start from
    first = exact_step(res, kj, order[0], q[order[0]], q[order[0]])
    track = None if first is None else _exact_track_untimed(res, kj, first, order)
    if track is None:
        return None
    if order[0] > order[-1]:  # backward: as a path in waypoint order
        order, track = order[::-1], track[::-1]
    full = q.copy()
    full[order] = track
    ratio = step_ratios(res, full)[order[0]:order[-1]]
    free = free_joints(res.arm, res.pose_idx)
    ratio[:, free] = 0.0
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    # joints that count, less the held pose components and the exact-axis conditions
    dims = int((~free).sum()) - len(res.pose_idx) - ellipse.exact_frame(res.desired[0], res.mode).equalities
    return ExactBranch(start=order[0], end=order[-1], times_bound=float(ratio[k, j]), waypoint=order[0] + int(k),
                       joint=res.arm.joint_names[j], q=track, set_dims=max(dims, 0))


def corner_near_misses(res: Resolved, kj: np.ndarray, q: np.ndarray, axis_error_deg: np.ndarray,
                       bound_deg: np.ndarray, seeds: Sequence[np.ndarray] = (),
                       tuning: DiagnoseTuning = DIAGNOSE) -> AxisTurn | None:
    """The report's corner check on trajectory q (N,n): `sharpest_turn` next to the misses at
    the task's threshold, with `exact_pair_gap` there (also searched around `seeds`); None
    when there is no such corner. Across the motion in 3-D the turn is the one the plane
    normal to the motion asks for (`ellipse.required_turns_deg`): none at a single vertex.
    """
    in_plane = ellipse.exact_frame(res.desired[0], res.mode).in_plane
    turn = sharpest_turn(res.desired, axis_error_deg, bound_deg, res.verify.max_axis_error_deg, tuning, in_plane)
    return None if turn is None else exact_pair_gap(res, kj, q, turn, bound_deg, seeds, tuning)
