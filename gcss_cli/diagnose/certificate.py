"""A certified lower bound on the mean axis error of any executable trajectory.

Where each waypoint's self-motion is a curve (the joints that move something that counts
are one more than the held pose components), every waypoint's curve is sampled densely
and a dynamic programme over the samples bounds what any executable trajectory (every
step within v_max·Δt, or within the jump threshold when untimed) can reach on average:

- **Covering.** From seeds (random ones, the previous waypoint's samples carried over, the
  given trajectory), every sample walks both ways along the curve's tangent by `walk` step
  bounds (largest joint) and is projected back onto the pose; a walked point farther than
  `cell` step bounds from every sample becomes a sample and walks in turn, until every walk
  ends near a sample ("closed") or leaves the joint limits. Then every point of a found
  branch lies within r = arc·walk/2 + cell step bounds of a sample (per joint): it lies on
  the arc from a sample to its walked point (at most arc·walk long, so within half of it
  of one of the two ends) or between a walked point and the sample near it.
- **Error.** A point p of a curve within r of a sample a lies within r, along the curve, of
  some sample b (the covering), and b is within 2r of a; so p's axis error is at least
  e_b − r·(the largest rate |de/ds| of the samples within 2r of a, s the curve's length in
  step bounds). The least of these over the samples within 2r of a is a's error bound
  (`covered_error`).
- **Steps.** A trajectory's configuration at each waypoint is within r of a sample, so its
  steps are steps between samples within the step bound plus both radii; the programme over
  those steps and the per-sample error bounds is at most the trajectory's mean.

The same samples, linked with the true step bounds, give an executable trajectory (its
mean is an upper bound on the optimum), which `refined` hands to the whole-path problem.
The bound rests on the assumptions in ASSUMPTIONS (the report lists them): they are
checked where they can be (the walks closed), not proven.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import Optimized, difference_ratio, dp_cost, step_limit
from gcss_cli.core.verify import STEP_TOL, verify
from gcss_cli.model import batch, ellipse
from gcss_cli.model.kinematics import free_joints


@dataclass(frozen=True)
class CertifySettings:
    """The certificate's resolution and effort (defaults: the bolt path's gap within 0.5°)."""

    walk: float = 0.02  # walk along the curve [step bounds, largest joint]
    cell: float = 0.01  # a walked point within this of a sample is covered [step bounds]
    seeds: int = 300  # random seeds at the first waypoint and every `seed_every`-th
    seed_every: int = 10
    max_rounds: int = 2000  # walking rounds per waypoint at most (then the walk is not closed)
    max_samples: int = 20000  # samples per waypoint at most (then no certificate: the cost would run away)
    newton_steps: int = 12  # Gauss–Newton steps onto the pose
    on_pose: float = 1e-9  # a projected point holds the pose when its residual is below this [m, rad]
    arc: float = 1.01  # the curve between a sample and its walked point is at most this × their distance
    seed: int = 0


ASSUMPTIONS = (
    ("every branch of each waypoint's self-motion curve within the joint limits is reached from a seed "
     "(random seeds, the previous waypoint's samples, the trajectory)"),
    "two branches never pass within the cell spacing of each other",
    "between a sample and its walked neighbour the curve is at most `arc` times their distance long",
    ("near a sample, the axis error changes along the curve no faster than the fastest rate at the samples "
     "within twice the covering radius"),
    ("Kj constant along the path; a step between waypoints is bounded per joint by v_max·Δt (timed) or the "
     "jump threshold (untimed); further constraints (clearance, controller limits) only raise the optimum"),
)


@dataclass
class Certificate:
    """The certified lower bound (see the module's docstring), or why there is none."""

    computed: bool
    reason: str = ""  # why it was not computed ("" when it was)
    lower_bound_deg: float = float("nan")  # no executable trajectory has a lower mean axis error
    closed: bool = False  # every waypoint's walk closed (else the bound is an estimate)
    covering_radius: float = float("nan")  # r [step bounds]
    samples_per_waypoint: float = float("nan")
    feasible_q: np.ndarray | None = None  # (N,n) the best executable path through the samples [rad]
    feasible_mean_deg: float = float("nan")
    time_s: float = 0.0
    settings: CertifySettings = field(default_factory=CertifySettings)

    def summary(self, trajectory_mean_deg: float) -> dict[str, object]:
        """report.json's `reachable.certificate`, against the result's mean axis error [deg]."""
        if not self.computed:
            return {"computed": False, "reason": self.reason}
        s = self.settings
        bound = self.lower_bound_deg if np.isfinite(self.lower_bound_deg) else None  # None: no path links the samples
        return {"computed": True, "lower_bound_deg": bound, "trajectory_mean_deg": trajectory_mean_deg,
                "gap_deg": None if bound is None else trajectory_mean_deg - bound, "walks_closed": self.closed,
                "covering_radius_step_bounds": self.covering_radius, "step_slack": 1.0 + 2.0 * self.covering_radius,
                "walk_step_bounds": s.walk, "cell_step_bounds": s.cell,
                "samples_per_waypoint": self.samples_per_waypoint, "sampled_path_mean_deg": self.feasible_mean_deg if self.feasible_q is not None else None,
                "time_s": self.time_s, "assumptions": list(ASSUMPTIONS)}


def curve_joints(res: Resolved) -> tuple[np.ndarray | None, str]:
    """(mask (n,) of the joints that move something that counts, "") where the self-motion
    is a curve in them; (None, why not) otherwise.
    """
    arm = res.arm
    rel = ~free_joints(arm, res.pose_idx)
    dims = int(rel.sum()) - len(res.pose_idx)
    if dims != 1:
        return None, f"the self-motion has {dims} dimensions in the joints that count (the certificate needs 1)"
    if res.scheduled:
        return None, "Kj is scheduled along the path"
    if not np.all(np.isfinite(arm.lower[rel]) & np.isfinite(arm.upper[rel])):
        return None, "a joint that counts is continuous"
    return rel, ""


class _Curve:
    """One waypoint's pose and the joints that count: projection and tangents, batched."""

    def __init__(self, res: Resolved, kin: batch.BatchKinematics, i: int, rel: np.ndarray, s: CertifySettings):
        self.res, self.kin, self.i, self.rel, self.s = res, kin, i, rel, s

    def _residual(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.res.path
        h, a = batch.pose_residual(self.kin(q), p.position[self.i], p.rotation[self.i], self.res.pose_idx)
        assert a is not None
        return h, a[:, :, self.rel]

    def project(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gauss–Newton on the joints that count (the others kept) from q (M,n): the
        configurations reached, whether each holds the pose, whether each is within the
        joint limits.
        """
        q = np.array(q, dtype=float)
        lo, hi = self.res.arm.lower, self.res.arm.upper
        for _ in range(self.s.newton_steps):
            h, a = self._residual(q)
            if np.abs(h).max(initial=0.0) < self.s.on_pose:
                break
            aat = a @ np.swapaxes(a, 1, 2) + 1e-12 * np.eye(a.shape[1])
            dq = (np.swapaxes(a, 1, 2) @ np.linalg.solve(aat, h[..., None]))[..., 0]
            q[:, self.rel] -= np.clip(dq, -0.3, 0.3)
        h, _ = self._residual(q)
        return q, np.abs(h).max(axis=1) < self.s.on_pose, np.all((q >= lo) & (q <= hi), axis=1)

    def tangents(self, q: np.ndarray) -> np.ndarray:
        """(M, count) unit tangents of the curve at q, in the joints that count."""
        return np.linalg.svd(self._residual(q)[1])[2][:, -1]

    def error_rates(self, q: np.ndarray, kj: np.ndarray, scale: np.ndarray, step: float = 1e-6) -> np.ndarray:
        """(M,) |de/ds| [deg per step bound] of the axis error e along the curve at q, s its
        length measured by the largest joint's motion over its step bound (central
        differences along the tangent).
        """
        t = self.tangents(q)
        t = t / np.abs(t / scale).max(axis=1, keepdims=True)  # one step bound on the largest joint
        rows = batch.select_rows(self.res.sel)
        ends = []
        for sign in (1.0, -1.0):
            x = q.copy()
            x[:, self.rel] += sign * step * t
            ends.append(ellipse.axis_error_deg(self.kin(x).jv[:, rows], kj, self.res.desired[self.i], self.res.mode))
        rate: np.ndarray = np.abs(ends[0] - ends[1]) / (2.0 * step)
        return rate


def _thin(x: np.ndarray, cell: float) -> np.ndarray:
    """Indices of one point per cell of side `cell` (x scaled, M×d), the first in each."""
    _, first = np.unique(np.floor(x / cell), axis=0, return_index=True)
    return np.sort(first)


def sample_curve(curve: _Curve, seeds: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, float, bool]:
    """Samples (M,n) of the waypoint's self-motion curve from `seeds` (K,n), scale (count,)
    the step bound of the joints that count [rad]; the covering radius r [step bounds]; whether
    every walk closed (module's docstring: it did not where a walked point lost the pose
    inside the joint limits, or after `max_rounds`).
    """
    s, rel = curve.s, curve.rel
    q, on, inside = curve.project(seeds)
    qs = q[on & inside]
    if not len(qs):
        return qs, float("nan"), False
    qs = qs[_thin(qs[:, rel] / scale, s.cell)]
    frontier, longest, ends = qs, 0.0, 0.0
    for _ in range(s.max_rounds):
        t = curve.tangents(frontier)
        t = s.walk * t / np.abs(t / scale).max(axis=1, keepdims=True)  # [rad]: `walk` step bounds, largest joint
        starts = np.vstack([frontier, frontier])
        walked = starts.copy()
        walked[:, rel] += np.vstack([t, -t])
        q, on, inside = curve.project(walked)
        if not on.all():  # a walk lost the curve: nothing says the arc beyond it is covered
            return qs, float("nan"), False
        dist = np.abs((q - starts)[:, rel] / scale).max(axis=1)
        if np.any(dist[inside] <= s.arc * s.cell):  # a walk that does not get past its cell proves nothing further
            return qs, float("nan"), False
        longest = max(longest, float(dist.max()))
        if (~inside).any():  # the branch leaves the limits within this walk: covered by its start
            ends = max(ends, float(dist[~inside].max()))
        q = q[inside]
        radius = max(s.arc * longest / 2 + s.cell, s.arc * ends)
        if not len(q):
            return qs, radius, True
        d, _ = cKDTree(qs[:, rel] / scale).query(q[:, rel] / scale, p=np.inf)
        fresh = q[d > s.cell]
        if not len(fresh):
            return qs, radius, True
        fresh = fresh[_thin(fresh[:, rel] / scale, s.cell)]
        qs, frontier = np.vstack([qs, fresh]), fresh
        if len(qs) > s.max_samples:
            break
    return qs, float("nan"), False


def covered_error(x: np.ndarray, err: np.ndarray, rate: np.ndarray, radius: float) -> np.ndarray:
    """(M,) the least axis error [deg] a point of the curve within `radius` of each sample can
    have: samples x (M,d) in step bounds, their errors err [deg] and rates along the curve
    [deg per step bound]. Such a point is within `radius` of a sample b within 2·radius of
    the sample (covering), so its error is at least e_b − radius·(the largest rate of the
    samples within 2·radius), the rate between samples taken to be at most that largest.
    """
    if not np.isfinite(radius):
        return np.zeros(len(err))
    tree = cKDTree(x)
    pairs = tree.sparse_distance_matrix(tree, 2.0 * radius, p=np.inf, output_type="coo_matrix")
    row, col = np.r_[pairs.row, np.arange(len(x))], np.r_[pairs.col, np.arange(len(x))]  # each sees itself too
    least, fastest = err.astype(float).copy(), rate.astype(float).copy()
    np.minimum.at(least, row, err[col])
    np.maximum.at(fastest, row, rate[col])
    return np.maximum(least - radius * fastest, 0.0)


def _least_path(samples: list[np.ndarray], costs: list[np.ndarray], limits: list[np.ndarray]
                ) -> tuple[float, list[int]] | None:
    """The least summed cost over one sample per waypoint with every step within its limit
    (limits[i−1] (d,) [rad] per joint between waypoints i−1 and i; samples (M_i, d)): the
    sum and the samples' indices; None when no path links the waypoints.
    """
    cost = costs[0].astype(float).copy()
    back = []
    for i in range(1, len(samples)):
        a, b = samples[i - 1] / limits[i - 1], samples[i] / limits[i - 1]
        pairs = cKDTree(a).sparse_distance_matrix(cKDTree(b), 1.0, p=np.inf, output_type="coo_matrix")
        row, col = pairs.row, pairs.col
        if not len(row):
            return None
        best, prev = np.full(len(b), np.inf), np.full(len(b), -1)
        np.minimum.at(best, col, cost[row])
        hit = cost[row] == best[col]  # a predecessor of least cost (the last of them)
        prev[col[hit]] = row[hit]
        cost = best + costs[i]
        back.append(prev)
        if not np.isfinite(cost).any():
            return None
    k = int(np.argmin(cost))
    path = [k]
    for prev in reversed(back):
        k = int(prev[k])
        path.append(k)
    return float(cost.min()), path[::-1]


@dataclass
class SampledCurves:
    """Every waypoint's samples (M_i,n) [rad], their axis errors and covered-error bounds
    [deg] (`covered_error`), covering radii [step bounds] and scales (the step bound of the
    joints that count there [rad]), and whether each waypoint's walk closed.
    """

    rel: np.ndarray  # (n,) the joints that count
    q: list[np.ndarray]
    error_deg: list[np.ndarray]
    lower_deg: list[np.ndarray]
    radius: np.ndarray
    scale: list[np.ndarray]
    closed: np.ndarray


def sample_curves(res: Resolved, kj: np.ndarray, q: np.ndarray, rel: np.ndarray, s: CertifySettings) -> SampledCurves:
    """Samples of every waypoint's self-motion curve (`sample_curve`), seeded by the previous
    waypoint's samples, the trajectory q (N,n) [rad] (whose free joints' values every sample
    takes) and, at the first waypoint and every `seed_every`-th, random seeds.
    """
    arm, n_wp = res.arm, res.path.n
    kin = batch.BatchKinematics(arm)
    rows = batch.select_rows(res.sel)
    rng = np.random.default_rng(s.seed)
    lo_f, hi_f = arm.sampling_range
    steps = [step_limit(res, i)[rel] for i in range(1, n_wp)] or [np.ones(int(rel.sum()))]
    out = SampledCurves(rel, [], [], [], np.zeros(n_wp), [], np.zeros(n_wp, dtype=bool))
    carried = np.empty((0, arm.n))
    for i in range(n_wp):
        scale = np.minimum(steps[max(i - 1, 0)], steps[min(i, len(steps) - 1)])
        seeds = [carried, q[i:i + 1]]
        if i % s.seed_every == 0 or i == n_wp - 1:
            fresh = rng.uniform(lo_f, hi_f, (s.seeds, arm.n))
            fresh[:, ~rel] = q[i, ~rel]
            seeds.append(fresh)
        curve = _Curve(res, kin, i, rel, s)
        qs, radius, ok = sample_curve(curve, np.vstack(seeds), scale)
        if not len(qs):
            raise ValueError(f"no configuration holds the pose at waypoint {i}")
        if len(qs) > s.max_samples:
            raise ValueError(f"waypoint {i}'s self-motion needs more than {s.max_samples} samples at its step bound "
                             f"({float(scale.min()):.3g} rad)")
        if not ok:  # an estimate only (`closed` says so): the radius the walks would give
            radius = s.arc * s.walk / 2 + s.cell
        qs[:, ~rel] = q[i, ~rel]
        err = ellipse.axis_error_deg(kin(qs).jv[:, rows], kj, res.desired[i], res.mode)
        out.q.append(qs)
        out.error_deg.append(err)
        out.lower_deg.append(covered_error(qs[:, rel] / scale, err, curve.error_rates(qs, kj, scale), radius))
        out.radius[i], out.scale[i:], out.closed[i] = radius, [scale], ok
        carried = qs
    return out


def certify(res: Resolved, kj: np.ndarray, q: np.ndarray, settings: CertifySettings | None = None) -> Certificate:
    """The certified lower bound on the mean axis error of any executable trajectory of the
    task with Kj kj (n,) [N·m/rad] (module's docstring), sampled from the trajectory q
    (N,n) [rad] and random seeds, and the best executable path through the samples (its
    free joints' values q's).
    """
    s = settings or CertifySettings()
    t0 = time.perf_counter()
    rel, why = curve_joints(res)
    if rel is None:
        return Certificate(computed=False, reason=why, settings=s)
    if not all(np.isfinite(step_limit(res, i)[rel]).all() for i in range(1, res.path.n)):
        return Certificate(computed=False, reason="a joint that counts has no velocity limit", settings=s)
    try:
        sc = sample_curves(res, kj, q, rel, s)
    except ValueError as e:
        return Certificate(computed=False, reason=str(e), time_s=time.perf_counter() - t0, settings=s)
    n_wp = res.path.n
    x = [v[:, rel] for v in sc.q]
    steps = [step_limit(res, i)[rel] for i in range(1, n_wp)]
    widened = [steps[i - 1] + sc.radius[i - 1] * sc.scale[i - 1] + sc.radius[i] * sc.scale[i] for i in range(1, n_wp)]
    bound = _least_path(x, sc.lower_deg, widened)
    limit = res.verify.max_axis_error_deg
    best = _least_path(x, [dp_cost(e, limit) for e in sc.error_deg], steps)
    cert = Certificate(computed=True, lower_bound_deg=np.nan if bound is None else bound[0] / n_wp,
                       closed=bool(sc.closed.all()), covering_radius=float(sc.radius.max()),
                       samples_per_waypoint=float(np.mean([len(v) for v in sc.q])), settings=s)
    if best is not None:
        cert.feasible_q = np.stack([sc.q[i][k] for i, k in enumerate(best[1])])
        cert.feasible_mean_deg = float(np.mean([sc.error_deg[i][k] for i, k in enumerate(best[1])]))
    cert.time_s = time.perf_counter() - t0
    return cert


CERTIFICATE_STAGE = "certificate's path, whole-path problem"


def refined(res: Resolved, kj: np.ndarray, opt: Optimized, cert: Certificate) -> Optimized:
    """opt, or the certificate's best path through its samples refined by the whole-path
    problem where that is executable (and playable by a controller at the waypoints) and
    costs less (`core.sweep.dp_cost`), as a new `Optimized`; the stage is added to its
    stages either way.
    """
    from gcss_cli.strategy import wholepath
    from gcss_cli.strategy.candidates import axis_errors, executable, path_nlp

    if cert.feasible_q is None:
        return opt
    t0 = time.perf_counter()
    sol = wholepath.solve(path_nlp(res, kj), cert.feasible_q)
    arm = res.arm
    q = batch.project_onto_pose(batch.BatchKinematics(arm), sol.q, res.path.position, res.path.rotation,
                                res.pose_idx, arm.lower, arm.upper)
    ok, why = executable(res, q)
    if not ok:  # the samples' path itself is executable: keep it then
        q = cert.feasible_q
        ok, why = executable(res, q)
    if ok and difference_ratio(res, q) > 1.0 + STEP_TOL:  # a controller could not play it at the waypoints
        ok, why = False, "a velocity, acceleration or jerk at the waypoints is above its bound"
    err = axis_errors(res, q, kj)
    better = ok and _verified_better(res, kj, q, opt.q)
    opt = opt.with_stage({"stage": CERTIFICATE_STAGE, "time_s": time.perf_counter() - t0,
                          "mean_axis_error_deg": float(err.mean()), "max_axis_error_deg": float(err.max()),
                          "note": f"{sol.status}, {sol.iterations} iterations" + ("" if ok else f"; not kept: {why}")})
    return opt.with_trajectory(q, err, CERTIFICATE_STAGE, success=True) if better else opt


def _verified_better(res: Resolved, kj: np.ndarray, q: np.ndarray, q_now: np.ndarray) -> bool:
    """Does verify's independent recomputation find q (N,n) of less cost (`dp_cost`) than
    q_now, passing every check other than the axis that q_now passes?
    """
    new, now = verify(res, q, kj), verify(res, q_now, kj)
    kept = {c.name for c in now.checks if c.passed and c.name != "axis_error_deg"}
    if any(c.name in kept and not c.passed for c in new.checks):
        return False
    limit = res.verify.max_axis_error_deg
    return bool(dp_cost(new.evaluation.axis_error_deg, limit).sum() < dp_cost(now.evaluation.axis_error_deg,
                                                                                 limit).sum())
