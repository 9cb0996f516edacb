"""What the bench scripts share: a resolved task with other solver settings, and one timed
run of the trajectory method on it.

The scripts import this from their own folder (`bench/` is on `sys.path` when a script in
it runs).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from gcss_cli.core.evaluate import evaluate
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import Optimized, step_ratios
from gcss_cli.strategy.method import optimize


def with_solver(res: Resolved, **changes) -> Resolved:
    """The same resolved task with some solver settings changed (e.g. strategy="greedy",
    method="slsqp"); `Resolved.solver` is frozen, so this is a copy."""
    return replace(res, solver=replace(res.solver, **changes))


@dataclass
class MethodRun:
    """One run of the trajectory method: its result, the seconds it took and the axis error
    [deg] of its trajectory, recomputed by `evaluate`."""

    opt: Optimized
    seconds: float
    axis_error_deg: np.ndarray  # (N,)
    largest_step: float  # largest joint step over its bound (≤ 1 when executable)

    @property
    def ms_per_waypoint(self) -> float:
        return 1e3 * self.seconds / len(self.axis_error_deg)


def run_method(res: Resolved, kj: np.ndarray, baseline_q: np.ndarray, without: frozenset[str] = frozenset(),
               **solver) -> MethodRun:
    """The trajectory method on `res` with joint stiffness kj (n,) [N·m/rad], started as the
    pipeline starts it (from the baseline IK's first configuration, the baseline IK
    trajectory baseline_q (N,n) [rad] as a candidate); `solver` changes solver settings,
    `without` leaves stages out (`method.STAGES`)."""
    res = with_solver(res, **solver) if solver else res
    t0 = time.perf_counter()
    opt = optimize(res, kj, baseline_q[0], baseline_q=baseline_q, without=without)
    seconds = time.perf_counter() - t0
    e = evaluate(res, opt.q, kj).axis_error_deg
    ratios = step_ratios(res, opt.q) if len(opt.q) > 1 else np.zeros(1)
    return MethodRun(opt, seconds, e, float(ratios.max()))
