"""The trajectory method's bookkeeping: its stages, the candidate trajectories they produce,
the state of one run (`Search`), and the checks every candidate passes before it is kept.

A candidate is kept when it is executable (`executable`: the pose held to the solver's
tolerance, every step within its bound, inside the joint limits and the clearance margin);
it is playable when it also keeps a controller's limits at the waypoints. The run's result
is the playable candidate of least total cost (`core.sweep.dp_cost`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcss_cli.core.evaluate import kj_per_waypoint
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import (
    Optimized,
    difference_limits,
    difference_matrix,
    difference_ratio,
    dp_cost,
    step_limit,
    step_ratios,
)
from gcss_cli.core.verify import CLEAR_TOL, LIMIT_TOL, STEP_TOL, axis_distinct
from gcss_cli.errors import index_ranges
from gcss_cli.model import batch, ellipse
from gcss_cli.strategy.global_search import SEARCH, SearchTuning
from gcss_cli.strategy.pathnlp import Frame, PathNLP

# progress(stage, done, total): hears of every stage
Progress = Callable[[str, int, int], None]
# progress(done, total) of one stage's waypoints
StageProgress = Callable[[int, int], None]

SWEEP_STAGE = "sweep"
BASELINE_STAGE = "baseline IK"
EXACT_START_STAGE = "sweep from an exact-axis start"
GLOBAL_STAGE = "global search"
GUIDED_STAGE = "sweep along the global search"
EXACT_STAGE = "whole-path problem, axis held exactly"
NLP_STAGE = "whole-path problem"
# the stages `method.optimize` can leave out (its `without`)
STAGES = (BASELINE_STAGE, EXACT_START_STAGE, GLOBAL_STAGE, GUIDED_STAGE, EXACT_STAGE, NLP_STAGE)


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
    coverage: dict[str, Any] | None = None  # a global search's: did its samples cover the manifolds

    def as_dict(self) -> dict[str, Any]:
        """The stage as report.json's `solver.stages` entry (search, note and coverage only when set)."""
        return {"stage": self.name, **({"search": self.search} if self.search is not None else {}),
                "time_s": self.time_s, "mean_axis_error_deg": self.mean_deg, "max_axis_error_deg": self.max_deg,
                **({"note": self.note} if self.note else {}),
                **({"coverage": self.coverage} if self.coverage is not None else {})}


@dataclass
class Candidate:
    """A trajectory a stage produced that holds the pose and keeps its steps within the bounds."""

    name: str  # the stage that produced it
    q: np.ndarray  # (N,n) [rad]
    error_deg: np.ndarray  # (N,) axis error
    search: int | None = None  # the global search it comes from (1, 2, …)
    # keeps the controller's velocity, acceleration and jerk at the waypoints (timed paths with
    # a controller: `core.sweep.difference_limits`); the best playable candidate wins
    playable: bool = True
    # (N,) whether the major axis is distinct at each waypoint: λ1/λ2 ≥ verify.min_major_ratio
    # for a 3-D ellipsoid along the motion (where they cross the axis is undefined, whatever
    # its error says), True everywhere else; None: True everywhere
    distinct: np.ndarray | None = None

    def judged_deg(self) -> np.ndarray:
        """The axis error [deg] as the task judges it: ∞ where the major axis is not distinct."""
        return self.error_deg if self.distinct is None else np.where(self.distinct, self.error_deg, np.inf)

    @property
    def label(self) -> str:
        """The stage's name, with the search it belongs to when there is one."""
        return self.name if self.search is None else f"{self.name} (search {self.search})"


@dataclass
class Search:
    """The state of one run of the method: the candidates found and the clock."""

    res: Resolved
    kj: np.ndarray  # (n,) joint stiffness [N·m/rad]
    deadline: float | None  # `time.perf_counter()` at which the budget ends; None: no budget
    progress: Progress | None
    candidates: list[Candidate] = field(default_factory=list)
    stages: list[Stage] = field(default_factory=list)
    budget_ended: bool = False
    search: int | None = None  # the global search whose stages are being added (1, 2, …)
    sampling: SearchTuning = SEARCH  # the global search's tuning

    def left_s(self) -> float | None:
        """Seconds left of the budget (None without one)."""
        return None if self.deadline is None else self.deadline - time.perf_counter()

    def stage_progress(self, stage: str) -> StageProgress | None:
        """`progress` for one stage's waypoints, progress(done, total); None without `progress`."""
        progress = self.progress
        if progress is None:
            return None
        return lambda i, n: progress(stage, i, n)

    def out_of_time(self) -> bool:
        """Has the budget ended? (and if so, say so in `budget_ended`)."""
        left = self.left_s()
        if left is not None and left <= 0:
            self.budget_ended = True
            return True
        return False

    def cost(self, c: Candidate) -> float:
        """The candidate's total cost [deg] (`core.sweep.dp_cost` summed over the path)."""
        return float(dp_cost(c.error_deg, self.res.verify.max_axis_error_deg).sum())

    def meets(self, c: Candidate) -> bool:
        """Is the candidate within the axis threshold, its major axis distinct, at every waypoint?"""
        return float(c.judged_deg().max()) <= self.res.verify.max_axis_error_deg

    def best(self, among: list[Candidate] | None = None) -> Candidate:
        """Among the candidates (or `among`) a controller can play (all when none can): one
        that meets the axis everywhere (`meets`) before one that does not, then the least cost.
        """
        pool = self.candidates if among is None else among
        return min([c for c in pool if c.playable] or pool, key=lambda c: (not self.meets(c), self.cost(c)))

    def settled(self) -> bool:
        """Is the best candidate playable and does it meet the axis everywhere (`meets`)?"""
        return bool(self.candidates) and self.best().playable and self.meets(self.best())

    def add_sweep(self, name: str, run: Optimized, t0: float, note: str = "") -> Candidate | None:
        """`add` for a sweep run with `stop_off_pose`: one that stopped where no configuration
        held the pose (`Optimized.off_pose`) is not kept, and its stage says where.
        """
        if run.off_pose is None:
            return self.add(name, run.q, t0, note)
        i, residual = run.off_pose
        why = f"not kept: pose residual {residual:.2g} at waypoint {i} (the sweep stopped there)"
        self.stages.append(Stage(name, time.perf_counter() - t0, note="; ".join(t for t in (note, why) if t),
                                 search=self.search))
        return None

    def add(self, name: str, q: np.ndarray, t0: float, note: str = "",
            coverage: dict[str, Any] | None = None) -> Candidate | None:
        """Keep q as a candidate when it is executable (pose held, steps within bounds); it is
        playable when it also keeps the controller's limits at the waypoints (`difference_ratio`).

        Args:
            name: the stage that produced q.
            q: its trajectory (N,n) [rad].
            t0: `time.perf_counter()` when the stage began.
            note: what the stage says of itself (report.json's stage note).
            coverage: a global search's coverage of the manifolds (`global_search.Coverage`).

        Returns:
            The candidate kept, None when q is not executable (its stage says why).
        """
        ok, why = executable(self.res, q)
        err, distinct = axis_judgement(self.res, q, self.kj)
        over = difference_ratio(self.res, q) if ok else 0.0
        playable = over <= 1.0 + STEP_TOL
        dropped = f"not kept: {why}" if not ok else "" if playable else \
            f"kept, not playable: a velocity, acceleration or jerk at the waypoints is {over:.4g}× its bound"
        self.stages.append(Stage(name, time.perf_counter() - t0, float(err.mean()), float(err.max()),
                                 "; ".join(t for t in (note, dropped) if t), self.search, coverage))
        if not ok:
            return None
        c = Candidate(name, q, err, self.search, playable, distinct)
        self.candidates.append(c)
        return c


def axis_errors(res: Resolved, q: np.ndarray, kj: np.ndarray) -> np.ndarray:
    """Axis error [deg] at every waypoint of q (N,n) with Kj (n,) or (N,n) [N·m/rad], by its
    definition (Eq. 8), batched.
    """
    return axis_judgement(res, q, kj)[0]


def axis_judgement(res: Resolved, q: np.ndarray, kj: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """At every waypoint of q (N,n) [rad] with Kj (n,) or (N,n) [N·m/rad]: the axis error [deg]
    (N,) by its definition (Eq. 8), and whether the major axis is distinct (`distinct_axes`),
    from one batch of kinematics and eigen-decompositions.
    """
    e = ellipses(res, q, kj)
    err: np.ndarray = np.rad2deg(ellipse.axis_error(ellipse.theta(e.major, res.desired), res.mode))
    return err, _distinct(res, e)


def distinct_axes(res: Resolved, q: np.ndarray, kj: np.ndarray) -> np.ndarray | None:
    """(N,) whether the major axis is distinct at each configuration of q (N,n) [rad], λ1/λ2 ≥
    `verify.min_major_ratio` (as verify judges it, `axis_distinct`), for a 3-D ellipsoid
    along the motion; None for every other task (and where the ratio asked is 1), whose axis
    is judged by its error alone.
    """
    return None if not _judges_ratio(res) else _distinct(res, ellipses(res, q, kj))


def _judges_ratio(res: Resolved) -> bool:
    return res.mode == "along" and len(res.sel) == 3 and res.verify.min_major_ratio > 1.0


def _distinct(res: Resolved, e: ellipse.Ellipse) -> np.ndarray | None:
    return axis_distinct(ellipse.major_ratio(e), res.verify.min_major_ratio) if _judges_ratio(res) else None


def ellipses(res: Resolved, q: np.ndarray, kj: np.ndarray) -> ellipse.Ellipse:
    """The stiffness ellipses of the trajectory q (N,n) [rad] with Kj (n,) or (N,n) [N·m/rad]."""
    js = batch.BatchKinematics(res.arm)(q).jv[:, _rows(res)]
    return ellipse.decompose(ellipse.compliance(js, kj_per_waypoint(kj, len(q))))


def _rows(res: Resolved) -> np.ndarray:
    return batch.select_rows(res.sel)


def axis_frames(res: Resolved) -> list[Frame]:
    """Every waypoint's `ellipse.exact_frame`: what the axis is held to exactly."""
    return [ellipse.exact_frame(d, res.mode) for d in res.desired]


def step_bounds(res: Resolved) -> np.ndarray:
    """(N−1, n) largest joint step between consecutive waypoints [rad]: v_max·Δt when timed
    (+inf for a joint the URDF gives no velocity limit), the jump threshold when not.
    """
    return np.stack([step_limit(res, i) for i in range(1, res.path.n)]) if res.path.n > 1 else np.zeros((0, res.arm.n))


def executable(res: Resolved, q: np.ndarray) -> tuple[bool, str]:
    """Whether the trajectory q (N,n) [rad] holds the pose to the solver tolerance at every
    waypoint and keeps every step within its bound, inside the joint limits and the clearance margin.

    Returns:
        (whether it does, the first reason it does not: "" when it does).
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
    """The whole-path problem of a resolved task with joint stiffness kj (n,) [N·m/rad]."""
    return PathNLP(kin=batch.BatchKinematics(res.arm), rows=_rows(res), kj=np.asarray(kj, float),
                   mode=res.mode, alpha=res.alpha, position=res.path.position,
                   rotation=res.path.rotation, desired=res.desired, pose_idx=res.pose_idx,
                   lower=res.arm.lower, upper=res.arm.upper, step=step_bounds(res),
                   clearance=res.clearance,
                   linear=difference_matrix(difference_limits(res), res.arm.n), major_ratio=res.major_ratio)
