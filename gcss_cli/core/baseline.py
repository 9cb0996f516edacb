"""Stage 2 — baseline: the paper's "non-optimal" inverse-kinematic controller.

Tracks the path with damped-least-squares IK from q0, no stiffness objective. Also the
reachability check: a waypoint that IK cannot reach stops the run (exit 2) before any
optimisation, with the waypoint indices and distances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcss_cli.core.setting import Resolved
from gcss_cli.errors import PathError, index_ranges
from gcss_cli.model.ik import solve_ik
from gcss_cli.model.kinematics import kinematics
from gcss_cli.model.reach import beyond_reach

REACH_TOL = 1e-8  # [m, rad] residual below which a waypoint counts as reached
RESTARTS = 8


@dataclass
class Baseline:
    """The plain IK's joint trajectory: what the arm does without null-space reconfiguration."""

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
    # Waypoints outside the arm's reach ball cannot be held: no IK needed to know (fast refusal).
    too_far, beyond, ball = np.zeros(path.n, dtype=bool), np.zeros(path.n), None
    if all(c in res.held for c in ("x", "y", "z")):
        too_far, beyond, ball = beyond_reach(arm, path.position)
    for i in range(path.n):
        if too_far[i]:
            unreachable.append((i, float(beyond[i]), float("nan")))
            q[i], resid[i] = q_prev, np.inf
            continue
        qi, ok, err = solve_ik(arm, q_prev, path.position[i], path.rotation[i], res.pose_idx)
        tries = 0
        while not ok and tries < RESTARTS:
            # local minimum or limit: restart near the previous configuration, then wider
            spread = 0.3 * (tries + 1)
            lo, hi = arm.sampling_range
            start = np.clip(q_prev + spread * rng.standard_normal(arm.n), lo, hi)
            qj, ok, ej = solve_ik(arm, start, path.position[i], path.rotation[i], res.pose_idx)
            if ej < err:
                qi, err = qj, ej
            tries += 1
        if not ok and err > REACH_TOL:
            miss = float(np.linalg.norm(kinematics(arm, qi).position - path.position[i]))
            unreachable.append((i, miss, err))
        q[i], resid[i] = qi, err
        q_prev = qi
    if unreachable:
        raise PathError(unreachable_message(res, unreachable, ball), field="trajectory", file=res.task_file)
    return Baseline(q=q, residual=resid)


def unreachable_message(res: Resolved, unreachable: list[tuple[int, float, float]],
                        ball: tuple[np.ndarray, float] | None) -> str:
    """Which waypoints, where, and how far the arm stays from them."""
    path = res.path
    idx = [i for i, _, _ in unreachable]
    lines = []
    for i, miss, err in unreachable[:3]:
        at = [round(float(v), 4) for v in path.position[i]]
        if np.isnan(err):
            assert ball is not None  # a NaN error marks a waypoint refused by the reach ball
            lines.append(f"waypoint {i} at {at} m lies {miss:.3g} m beyond the arm's reach "
                         f"(at most {ball[1]:.3g} m from {[round(float(v), 3) for v in ball[0]]})")
        else:
            lines.append(f"waypoint {i} at {at} m: the closest IK solution is {miss:.3g} m away "
                         f"(pose residual {err:.3g}, metres and radians of the held components)")
    more = f"; … and {len(unreachable) - 3} more" if len(unreachable) > 3 else ""
    reach = "" if ball is None else (f" (the arm reaches at most {ball[1]:.3g} m from "
                                     f"{[round(float(v), 3) for v in ball[0]]} m)")
    return (f"{len(unreachable)} of {path.n} waypoints cannot be reached from q0 with the held pose components "
            f"{', '.join(res.held)}: waypoint(s) {index_ranges(idx)}. " + "; ".join(lines) + more
            + f". Move the path closer to the robot{reach}, or hold fewer pose components (constraints.pose)")
