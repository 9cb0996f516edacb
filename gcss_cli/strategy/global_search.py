"""The global search of the trajectory method: dense samples of every waypoint's
self-motion manifold, linked over the whole path.

A local method started from one configuration follows one branch of the null space; the
best *continuous* trajectory of a hard task often leaves one branch for another across
configurations no local optimum passes through. Here each waypoint's self-motion
manifold — the configurations that hold the pose — is covered by samples spaced well
below the step bound, and dynamic programming over them picks the path of least total
cost (`core.sweep.dp_cost`) whose every step is within the bound, each sample linked from
its `SearchTuning.neighbours` nearest predecessors within it (a k-nearest graph): a discretised
global search, as in global redundancy resolution. Samples are carried from waypoint to
waypoint by one Gauss–Newton step on the pose (they follow the path through their own
null-space coordinates), thinned to one per cell of `SearchTuning.cell` step bounds, walked one step
bound along their manifold every few waypoints so the carry does not bunch them up, and
topped up with fresh random seeds so branches that open up along the path are found.
All kinematics are batched (`model.batch`).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import MOTION_WEIGHT_DEG_PER_RAD, dp_cost, step_limit
from gcss_cli.model import batch, ellipse
from gcss_cli.model.batch import BatchKinematics
from gcss_cli.model.clearance import Known
from gcss_cli.model.kinematics import free_joints


@dataclass(frozen=True)
class SearchTuning:
    """The global search's knobs; each default with the rule it follows."""

    samples: int = 2500  # largest candidate set per waypoint
    # thinning: one sample per cell of this fraction of the step bound (per joint); coarser
    # cells lost the UR5 arc's and the Kinova circle's branches
    cell: float = 0.25
    fresh: int = 150  # random seeds added every `fresh_every` waypoints…
    fresh_every: int = 10
    first_seeds: int = 1500  # …and at the first waypoint
    seed_steps: int = 25  # Gauss–Newton steps that take a random seed onto the pose
    densify_first: int = 4  # rounds of tangent walking at the first waypoint…
    densify: int = 1  # …and where fresh seeds are added
    # elsewhere, a walk one way every this many waypoints, while below half of `samples`: the
    # carry pulls samples together (each takes the least-norm step onto the next pose) and the
    # thinning merges them; on the Panda CSV path of bench/tasks a 1-D manifold keeps a third
    # of its samples over ten waypoints, and without this walk seeds 0 and 2 lost the better
    # branch (11.6 and 12.6 deg mean against 7.8); with it every seed keeps it
    spread_every: int = 2
    project_steps: int = 3  # Gauss–Newton steps that take a walked sample back onto the pose
    on_pose: float = 1e-5  # residual norm [m, rad] below which a sample counts as holding the pose
    step_margin: float = 0.99  # the linked path's steps stay this far inside the bound: room to project onto the pose
    # the linking joins each sample to the cheapest of its `neighbours` nearest samples at the
    # waypoint before that are within the step bound (a k-nearest graph, as in a PRM): one
    # vectorised k-d tree query, 1.5-2 ms instead of 5-12 for every pair within the bound on
    # 2500 samples. On a manifold of more than one dimension more samples than that lie
    # within the bound, so the path is least-cost over this graph, not over every pair: on
    # the 74 tasks of bench/compare.py's four sets, two results moved, by ≤ 0.016 deg
    neighbours: int = 16
    max_sampled_waypoints: int = 400  # longer paths are sampled at every k-th waypoint (k·step bound between them)


SEARCH = SearchTuning()


@dataclass(frozen=True)
class Coverage:
    """Where the samples' cap dropped cells of a sampled waypoint's self-motion manifold (a
    necessary condition of covering it, not a proof).

    The covering argument: where every cell (`cell` step bounds a side, per joint that
    counts) that a branch passes through holds a sample, every configuration of the
    branch is within `cell` step bounds of a sample on every joint. An executable
    trajectory's configurations then map onto samples whose steps exceed its own by at
    most 2·`cell` step bounds, so every trajectory whose steps stay within
    `SearchTuning.step_margin` − 2·`cell` of their bound (0.49 by default) passes
    within `cell` step bounds of a path the linking allows (given that the sample it maps
    to is among the `SearchTuning.neighbours` nearest). A curve of length L step bounds
    takes about L/`cell` cells; a d-dimensional manifold about (L/`cell`)^d, so from d = 2
    on the `samples` cap can bind. Where it binds, cells were dropped at random and the
    argument does not hold there; where it does not, the argument rests on the seeds and
    walks having reached every branch (not proven).
    """

    dimension: int  # of the self-motion manifold: the joints that count less the held pose components
    cell: float  # the cell's side [step bounds]
    samples: int  # the most samples kept at a waypoint
    cells: np.ndarray  # (K,) the most cells that held a sample at each sampled waypoint

    @property
    def capped(self) -> int:
        """How many sampled waypoints had more cells than samples kept."""
        return int((self.cells > self.samples).sum())

    def note(self) -> str:
        """The stage's note where the samples could not cover a manifold ("" where they did)."""
        if not self.capped:
            return ""
        return (f"the samples could not cover the {self.dimension}-dimensional self-motion manifold: at "
                f"{self.capped} of {len(self.cells)} sampled waypoints more cells of {self.cell:g} step bounds "
                f"held a sample than the {self.samples} kept (up to {int(self.cells.max())}), so a branch may be "
                "missed")

    def as_dict(self) -> dict[str, object]:
        """report.json's `coverage` of the global search's stage."""
        return {"cells_dropped": self.capped > 0, "note": self.note(), "manifold_dimension": self.dimension,
                "cell_step_bounds": self.cell,
                "sampled_waypoints": len(self.cells), "waypoints_capped": self.capped,
                "cells_max": int(self.cells.max(initial=0)), "samples_cap": self.samples}


@dataclass(frozen=True)
class Unlinked:
    """A global search that found no path: why, and the coverage of the waypoints sampled."""

    why: str
    coverage: Coverage


@dataclass
class SampledPath:
    """What the global search found: the linked path and each waypoint's best sample."""

    q: np.ndarray  # (N,n) the linked path [rad]: through samples at `waypoints`, straight in between
    waypoints: np.ndarray  # (K,) the waypoints sampled (all of them up to `max_sampled_waypoints`)
    axis_error_deg: np.ndarray  # (K,) at the path's samples (on the pose to `on_pose`)
    best_q: np.ndarray  # (N,n) the lowest-error sample at each waypoint alone (the nearest sampled one)
    best_error_deg: np.ndarray  # (N,) its axis error
    coverage: Coverage  # whether the samples covered the manifolds


def _measure(res: Resolved, kin: BatchKinematics, qs: np.ndarray,
             waypoints: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every sample (M,n): the pose residual against each of the waypoints' targets
    (T,M,k), its Jacobian (M,k,n) at the first target (used for the next one too: a
    Gauss–Newton step one waypoint ahead), and J_S (M,m,n).
    """
    b = kin(qs)
    path = res.path
    h = np.empty((len(waypoints), len(qs), len(res.pose_idx)))
    a = None
    for t, i in enumerate(waypoints):
        h[t], a_t = batch.pose_residual(b, path.position[i], path.rotation[i], res.pose_idx, jacobian=t == 0)
        a = a_t if t == 0 else a
    assert a is not None  # asked with its Jacobian at the first target
    return h, a, b.jv[:, batch.select_rows(res.sel)]


def _newton(qs: np.ndarray, h: np.ndarray, a: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """One minimum-norm Gauss–Newton step on the pose for every sample, clipped to the limits."""
    aat = a @ a.transpose(0, 2, 1) + 1e-10 * np.eye(a.shape[1])
    step = (a.transpose(0, 2, 1) @ np.linalg.solve(aat, h[..., None]))[..., 0]
    moved: np.ndarray = np.clip(qs - step, lo, hi)
    return moved


def _onto_pose(res: Resolved, kin: BatchKinematics, i: int, seeds: np.ndarray, tuning: SearchTuning) -> np.ndarray:
    """Up to `tuning.seed_steps` Gauss–Newton steps on waypoint i's pose for the seeds still off it;
    returns those that reached it (walked and thinned with the others, the rest would only
    take up room in the sample set).
    """
    seeds = seeds.copy()
    todo = np.arange(len(seeds))
    for step in range(tuning.seed_steps + 1):
        h, a, _ = _measure(res, kin, seeds[todo], (i,))
        off = np.linalg.norm(h[0], axis=1) >= tuning.on_pose
        if not off.any() or step == tuning.seed_steps:
            break
        todo, h, a = todo[off], h[0][off], a[off]
        seeds[todo] = _newton(seeds[todo], h, a, res.arm.lower, res.arm.upper)
    return np.delete(seeds, todo[off], axis=0)


def _first_of_each_row(cells: np.ndarray) -> np.ndarray:
    """Index of the first occurrence of every distinct row of `cells` (M,d) (integer-valued
    floats), as np.unique(..., axis=0, return_index=True), which sorts rows lexicographically:
    here the rows are numbered in mixed radix when the number fits in 62 bits, and sorted as
    one integer (a fifth of the time on 2500 samples of 7 joints).
    """
    if not len(cells):
        return np.zeros(0, dtype=int)
    low = cells.min(axis=0)
    span = cells.max(axis=0) - low + 1
    if float(np.prod(span)) < 2.0**62:
        radix = np.concatenate([np.cumprod(span[::-1])[::-1][1:], [1]]).astype(np.int64)
        return np.unique((cells - low).astype(np.int64) @ radix, return_index=True)[1]
    return np.unique(cells, axis=0, return_index=True)[1]


def _thin(qs: np.ndarray, scale: np.ndarray, keep: np.ndarray, rng: np.random.Generator,
          tuning: SearchTuning) -> tuple[np.ndarray, int]:
    """The rows of qs kept: one sample per cell (`tuning.cell` × the step bound, free joints
    ignored), at most `tuning.samples` (a random subset); and how many cells held a sample
    (more than `tuning.samples`: some were dropped, and the samples no longer cover them).
    """
    cells = np.floor(qs[:, keep] / (tuning.cell * scale[keep]))
    rows = np.sort(_first_of_each_row(cells))
    found = len(rows)
    if found > tuning.samples:
        rows = rows[rng.choice(found, tuning.samples, replace=False)]
    return rows, found


def _densify(res: Resolved, kin: BatchKinematics, i: int, qs: np.ndarray, known: Known | None, scale: np.ndarray,
             keep: np.ndarray, rng: np.random.Generator, rounds: int, tuning: SearchTuning,
             both_ways: bool = True) -> tuple[np.ndarray, Known | None, int]:
    """Walk every sample one step bound along a random direction of its manifold's tangent
    (the null space of the held pose rows, free joints left out), both ways or one, and
    project back onto the pose: fills the gaps between random seeds, so the linking can
    move along the manifold as fast as the step bound allows. Returns the samples, what
    is known of their clearance (`known`, one row a sample: a walked sample inherits its
    origin's) and the cells the last round's samples held (`_thin`; 0 when none ran).
    """
    arm = res.arm
    found = 0
    for _ in range(rounds):
        _, a, _ = _measure(res, kin, qs, (i,))
        ak = a[:, :, keep] * scale[keep]  # in step-bound units
        _, _, vt = np.linalg.svd(ak, full_matrices=True)
        null = vt[:, ak.shape[1]:, :]  # (M, d, |keep|)
        if null.shape[1] == 0:
            return qs, known, found
        t = np.einsum("md,mdk->mk", rng.standard_normal((len(qs), null.shape[1])), null)
        t /= np.maximum(np.abs(t).max(axis=1, keepdims=True), 1e-12)  # one step bound on the largest joint
        step = np.zeros_like(qs)
        step[:, keep] = t * scale[keep]
        new = np.clip(np.vstack([qs + step, qs - step]) if both_ways else qs + step, arm.lower, arm.upper)
        for _ in range(tuning.project_steps):
            hn, an, _ = _measure(res, kin, new, (i,))
            new = _newton(new, hn[0], an, arm.lower, arm.upper)
        both = np.vstack([qs, new])
        rows, found = _thin(both, scale, keep, rng, tuning)
        if known is not None:  # row r of `both` is sample r mod len(qs) or walked from it
            known = known.take(rows % len(qs))
        qs = both[rows]
    return qs, known, found


def _clear_of_scene(res: Resolved, qs: np.ndarray, on: np.ndarray,
                    known: Known | None) -> tuple[np.ndarray, Known | None]:
    """Which samples (M,n) are on the pose (`on`, (M,) bool) and clear of the scene, and what
    the check found of those on the pose (`Clearance.clear_known`; `known` holds a row per sample).
    """
    linkable = on.copy()
    if res.clearance is not None and known is not None and on.any():
        linkable[on], known = res.clearance.clear_known(qs[on], known=known.take(on))
    return linkable, known


def _span_limit(res: Resolved, j: int, i: int) -> np.ndarray:
    """Largest joint change between waypoints j < i: the sum of the step bounds in between [rad]."""
    total: np.ndarray = np.sum([step_limit(res, m) for m in range(j + 1, i + 1)], axis=0)
    return total


def search(res: Resolved, kj: np.ndarray, q_free: np.ndarray, progress: Callable[[int, int], None] | None = None,
           deadline: float | None = None, seed: int = 0, tuning: SearchTuning = SEARCH) -> SampledPath | Unlinked:
    """DP over dense pose-holding samples: the least total cost (`dp_cost`, plus a small
    motion term) with every step within `tuning.step_margin` of the step bound. Paths longer than
    `tuning.max_sampled_waypoints` are sampled at every k-th waypoint, with k step bounds between
    them. The free joints (`kinematics.free_joints`) are not sampled: they take `q_free`'s values.

    Args:
        res: the resolved task.
        kj: joint stiffness (n,) [N·m/rad].
        q_free: the free joints' values (N,n) [rad] (the other columns are not read).
        progress: progress(done, total) of the sampled waypoints.
        deadline: `time.perf_counter()` at which to give up (None: none).
        seed: the random generator's seed.
        tuning: the search's tuning.

    Returns:
        The linked path and each waypoint's best sample; `Unlinked` (why, and the coverage so
        far) when some sampled waypoint has no sample on its pose (clear of the scene), no
        linked path exists, or the deadline passed.
    """
    arm, n_wp = res.arm, res.path.n
    kin = BatchKinematics(arm)
    rng = np.random.default_rng(seed)
    keep = ~free_joints(arm, res.pose_idx)
    lo_f, hi_f = arm.sampling_range
    stride = int(np.ceil(n_wp / tuning.max_sampled_waypoints))
    at = sorted(set(range(0, n_wp, stride)) | {n_wp - 1})
    limits = [np.where(np.isfinite(lim), lim, np.pi) for lim in (_span_limit(res, j, i) for j, i in itertools.pairwise(at))]
    samples: list[np.ndarray] = []
    errors: list[np.ndarray] = []
    cells = np.zeros(len(at), dtype=int)  # the most cells that held a sample at each sampled waypoint
    carried = np.empty((0, arm.n))
    # what the clearance checks found of the carried samples, one row each (None: no scene)
    pairs = len(res.clearance.pairs) if res.clearance is not None else 0
    known = Known.none(carried, pairs) if res.clearance is not None else None
    for k, i in enumerate(at):
        if deadline is not None and time.perf_counter() > deadline:
            return Unlinked("the time budget ended it", _coverage(res, keep, tuning, cells[:k]))
        scale = limits[max(k - 1, 0)] if limits else np.full(arm.n, np.pi)
        fresh = tuning.first_seeds if k == 0 else tuning.fresh if k % tuning.fresh_every == 0 else 0
        if fresh:
            seeds = _onto_pose(res, kin, i, rng.uniform(lo_f, hi_f, size=(fresh, arm.n)), tuning)
            known = None if known is None else Known.stack([known, Known.none(seeds, pairs)])
            carried, known, found = _densify(res, kin, i, np.vstack([carried, seeds]), known, scale, keep, rng,
                                             tuning.densify_first if k == 0 else tuning.densify, tuning)
            cells[k] = max(cells[k], found)
        elif k % tuning.spread_every == 0 and 2 * len(carried) <= tuning.samples:
            carried, known, found = _densify(res, kin, i, carried, known, scale, keep, rng, 1, tuning,
                                             both_ways=False)
            cells[k] = max(cells[k], found)
        ahead = (i, at[k + 1]) if k + 1 < len(at) else (i,)
        h, a, js = _measure(res, kin, carried, ahead)
        off = np.linalg.norm(h[0], axis=1) >= tuning.on_pose
        if off.any():  # one more step for those the carry left off the pose (fast paths)
            carried[off] = _newton(carried[off], h[0][off], a[off], arm.lower, arm.upper)
            h[:, off], a[off], js[off] = _measure(res, kin, carried[off], ahead)
        on = np.linalg.norm(h[0], axis=1) < tuning.on_pose
        # the linking sees only the samples clear of the scene; all are carried on (a sample
        # in collision here can be clear further along the path)
        linkable, known = _clear_of_scene(res, carried, on, known)
        if not linkable.any():
            return Unlinked(f"no sample on the pose and clear of the scene at waypoint {i}",
                            _coverage(res, keep, tuning, cells[:k + 1]))
        samples.append(carried[linkable])
        errors.append(ellipse.axis_error_deg(js[linkable], kj, res.desired[i], res.mode))
        if k + 1 < len(at):  # carried onto the next sampled waypoint's pose (same kinematics), then thinned
            carried = _newton(carried[on], h[1][on], a[on], arm.lower, arm.upper)
            rows, cells[k + 1] = _thin(carried, scale, keep, rng, tuning)
            carried, known = carried[rows], None if known is None else known.take(rows)
        if progress is not None:
            progress(k + 1, len(at))
    linked = _link(res, samples, errors, keep, limits, tuning)
    coverage = _coverage(res, keep, tuning, cells)
    if linked is None:
        return Unlinked("no linked path: no sequence of samples within the step bounds", coverage)
    return _sampled_path(res, kin, np.array(at), stride, samples, errors, linked, q_free, keep, coverage)


def _coverage(res: Resolved, keep: np.ndarray, tuning: SearchTuning, cells: np.ndarray) -> Coverage:
    """The coverage of the sampled waypoints whose most cells held are `cells` (K,)."""
    return Coverage(dimension=int(keep.sum()) - len(res.pose_idx), cell=tuning.cell, samples=tuning.samples,
                    cells=cells)


def _sampled_path(res: Resolved, kin: BatchKinematics, at: np.ndarray, stride: int, samples: list[np.ndarray],
                  errors: list[np.ndarray], linked: tuple[np.ndarray, np.ndarray], q_free: np.ndarray,
                  keep: np.ndarray, coverage: Coverage) -> SampledPath:
    """The search's result from the linked samples at the sampled waypoints `at` (K,, every
    `stride`-th and the last): the path
    interpolated to every waypoint and put on the pose, each waypoint's best sample (of its
    nearest sampled waypoint), the free joints `q_free`'s (N,n) [rad].
    """
    n_wp, n = res.path.n, res.arm.n
    q_at, err_at = linked
    q = np.stack([np.interp(np.arange(n_wp), at, q_at[:, j]) for j in range(n)], axis=1)
    nearest = np.searchsorted(at, np.arange(n_wp) - stride / 2)  # each waypoint's nearest sampled one
    nearest = np.clip(nearest, 0, len(at) - 1)
    best_k = [int(np.argmin(e)) for e in errors]
    best_q = np.stack([samples[k][best_k[k]] for k in nearest])
    best_err = np.array([errors[k][best_k[k]] for k in nearest])
    q[:, ~keep] = q_free[:, ~keep]
    best_q[:, ~keep] = q_free[:, ~keep]
    q = batch.project_onto_pose(kin, q, res.path.position, res.path.rotation, res.pose_idx, res.arm.lower,
                                res.arm.upper)
    return SampledPath(q=q, waypoints=at, axis_error_deg=err_at, best_q=best_q, best_error_deg=best_err,
                       coverage=coverage)


def _link(res: Resolved, samples: list[np.ndarray], errors: list[np.ndarray], keep: np.ndarray,
          limits: list[np.ndarray], tuning: SearchTuning = SEARCH) -> tuple[np.ndarray, np.ndarray] | None:
    """Least-cost path through the samples of consecutive sampled waypoints (lists of (M_k,n)
    [rad] and (M_k,) [deg]; the cost is `dp_cost` plus a small motion term), a step from
    waypoint k−1 to k allowed only within `tuning.step_margin` of limits[k−1] (n,) [rad] and from
    one of the sample's `tuning.neighbours` nearest at k−1. Returns the path's samples (K,n) and
    their errors (K,), or None when no path exists.
    """
    from scipy.spatial import cKDTree  # here: importing it costs more than a task that needs no repair

    count = len(samples)
    limit = res.verify.max_axis_error_deg
    cost = dp_cost(errors[0], limit)
    backs = []
    for i in range(1, count):
        lim = tuning.step_margin * limits[i - 1][keep]
        before, here = samples[i - 1][:, keep], samples[i][:, keep]
        k = min(tuning.neighbours, len(before))
        dist, src = cKDTree(before / lim).query(here / lim, k=k, distance_upper_bound=1.0, p=np.inf)
        dist, src = dist.reshape(len(here), k), src.reshape(len(here), k)  # k = 1 drops the axis
        within = np.isfinite(dist)
        src = np.where(within, src, 0)  # the query marks "none within the bound" by len(before)
        move = MOTION_WEIGHT_DEG_PER_RAD * np.abs(before[src] - here[:, None, :]).sum(axis=2)
        total = np.where(within, cost[src] + move, np.inf)
        pick = np.argmin(total, axis=1)
        rows = np.arange(len(here))
        new = total[rows, pick]
        back = np.where(np.isfinite(new), src[rows, pick], -1)
        cost = new + dp_cost(errors[i], limit)
        backs.append(back)
        if not np.isfinite(cost).any():
            return None
    k = int(np.argmin(cost))
    q = np.zeros((count, res.arm.n))
    err = np.zeros(count)
    for i in range(count - 1, -1, -1):
        q[i], err[i] = samples[i][k], errors[i][k]
        if i:
            k = backs[i - 1][k]
    return q, err
