"""Stage 2 — baseline: the paper's "non-optimal" inverse-kinematic controller.

Tracks the path with damped-least-squares IK from q0, no stiffness objective. Also the
reachability check: a waypoint that IK cannot reach stops the run (exit 2) before any
optimisation, with the waypoint indices and distances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import PathError
from .ik import solve_ik
from .resolve import Resolved

REACH_TOL = 1e-8  # [m, rad] residual below which a waypoint counts as reached
RESTARTS = 8


@dataclass
class Baseline:
    q: np.ndarray  # (N,n) [rad]
    residual: np.ndarray  # (N,) final IK residual norm


def track(res: Resolved, seed: int = 0) -> Baseline:
    """Track every waypoint by DLS IK, each warm-started from the previous one."""
    arm, path = res.arm, res.path
    q = np.zeros((path.n, arm.n))
    resid = np.zeros(path.n)
    q_prev = arm.q0
    rng = np.random.default_rng(seed)
    unreachable = []
    for i in range(path.n):
        qi, ok, err = solve_ik(arm, q_prev, path.position[i], path.rotation[i], res.pose_idx)
        tries = 0
        while not ok and tries < RESTARTS:
            # local minimum or limit: restart near the previous configuration, then wider
            spread = 0.3 * (tries + 1)
            lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
            hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
            start = np.clip(q_prev + spread * rng.standard_normal(arm.n), lo, hi)
            qj, ok, ej = solve_ik(arm, start, path.position[i], path.rotation[i], res.pose_idx)
            if ej < err:
                qi, err = qj, ej
            tries += 1
        if not ok and err > REACH_TOL:
            unreachable.append((i, err))
        q[i], resid[i] = qi, err
        q_prev = qi
    if unreachable:
        shown = "; ".join(f"waypoint {i} at {res.path.position[i].round(4).tolist()} misses by {e:.3g}"
                          for i, e in unreachable[:6])
        more = f" (and {len(unreachable) - 6} more)" if len(unreachable) > 6 else ""
        raise PathError(
            f"{len(unreachable)} of {path.n} waypoints cannot be reached with the held pose components "
            f"{', '.join(res.task.constraints.pose)}: {shown}{more}",
            field="trajectory", file=res.task_file)
    return Baseline(q=q, residual=resid)
