"""Diagnostics of a trajectory that misses the axis threshold, as one stage of its own.

What each waypoint alone can reach (the per-waypoint bound), whether the best
configurations per waypoint form one executable path, and, where waypoints that alone
meet the threshold are missed, what the path needs: a corner of the path next to them
(and how far apart the configurations holding the axis exactly there are), or how fast
the exact-axis configurations move over them. Reports and the CLI read the result; no
writer computes anything.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import Optimized
from gcss_cli.diagnose.reachable import (
    DIAGNOSE,
    AxisTurn,
    BranchJumps,
    DiagnoseTuning,
    ExactBranch,
    branch_jumps,
    corner_near_misses,
    exact_branch_speed,
    room_for_exact_pair,
    room_for_steps,
    waypoint_bound,
)


@dataclass
class Diagnosis:
    """What the report says of a missed axis: the per-waypoint bound, branch jumps, the sharpest
    corner and the exact-axis branch, each with the setting that would make room (or None).
    """

    bound_deg: np.ndarray  # (N,) lowest axis error found for each waypoint alone [deg]
    bound_q: np.ndarray  # (N,n) where [rad]
    bound_jumps: BranchJumps | None
    axis_turn: AxisTurn | None
    corner_room: tuple[str, float, float] | None  # (setting, value that makes room, the task's)
    exact_branch: ExactBranch | None
    exact_branch_room: tuple[str, float, float] | None


def diagnose(res: Resolved, kj: np.ndarray, opt: Optimized, axis_error_deg: np.ndarray,
             baseline_q: np.ndarray, tuning: DiagnoseTuning = DIAGNOSE) -> Diagnosis:
    """Everything the report says about a missed axis (see the module's docstring). The
    bound is the best of the trajectory's and the baseline IK's configurations and of each
    waypoint solved alone from the global search's best sample (`opt.sampled_q`; random
    seeds where there is none) and from its neighbours' best (`waypoint_bound`).
    """
    found = waypoint_bound(res, kj, [opt.q, baseline_q], starts=4, seeds=opt.sampled_q, tuning=tuning)
    jumps = branch_jumps(res, found.q) if len(found.q) > 1 else None
    turn = corner_near_misses(res, kj, opt.q, axis_error_deg, found.best_axis_error_deg, [baseline_q, found.q],
                              tuning)
    corner_room = None if turn is None else room_for_exact_pair(res, turn)
    branch = None
    if turn is None:
        branch = exact_branch_speed(res, kj, opt.q, axis_error_deg, found.best_axis_error_deg, tuning)
    branch_room = None if branch is None else room_for_steps(res, branch.times_bound)
    return Diagnosis(bound_deg=found.best_axis_error_deg, bound_q=found.q, bound_jumps=jumps, axis_turn=turn,
                     corner_room=corner_room, exact_branch=branch, exact_branch_room=branch_room)
