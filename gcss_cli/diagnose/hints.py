"""The changes to a task that a run's diagnosis suggests, as values: the CLI words them after a
FAIL line and report.json keeps them (`hints`). Each names the task key to change in words its
path type takes (`task.path.path_keys`), and, where the diagnosis knows one, the value that
makes room.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from gcss_cli.core.setting import Resolved
from gcss_cli.core.verify import Check
from gcss_cli.diagnose.diagnosis import Diagnosis
from gcss_cli.diagnose.reachable import DIAGNOSE, limited_by_trajectory
from gcss_cli.model.ellipse import desired_axes, exact_frame, guaranteed_ratio, required_turns_deg
from gcss_cli.model.kinematics import kinematics
from gcss_cli.task.path import path_keys, sample_path
from gcss_cli.task.schema import CsvPath, Trajectory

# a failing timed run whose largest joint step is this close to v_max·Δt gets the duration hint
VELOCITY_BINDS = 0.95
# twice the samples halve the turn per step of a smooth bend and leave a polyline's vertex
# within one step: an untimed corner is hinted more samples only where its turn falls below this
SPREAD_BY_SAMPLES = 0.75

HintKind = Literal["velocity_binds", "corner", "corner_pair", "exact_branch", "kj_fixed"]


@dataclass(frozen=True)
class Room:
    """The value of a setting from which what a hint names fits (`diagnose.reachable.room_for_steps`)."""

    key: str  # the setting, in words the task's path type takes (e.g. trajectory.duration)
    value: float  # from this value on [unit]
    now: float  # the task's value [unit]
    unit: str  # "s" or "rad"


@dataclass(frozen=True)
class Hint:
    """One suggestion of the diagnosis: of what kind, the setting it names (`key`, in words the
    task's path type takes; that of `room` where there is one) and the change (`change`, e.g.
    "a longer trajectory.duration"; None where the hint states a finding), the value that makes room where one is known, and the figures it
    rests on (`facts`).
    """

    kind: HintKind
    key: str | None
    change: str | None = None
    room: Room | None = None
    facts: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The hint as report.json writes it."""
        return asdict(self)


def failure_hints(res: Resolved, trajectory: Trajectory, checks: list[Check], diagnosis: Diagnosis | None,
                  axis_error_deg: np.ndarray, axis_missed: bool) -> list[Hint]:
    """The hints for a run whose axis check failed (`axis_missed`; none otherwise), on its axis
    error (N,) [deg]: the velocity limits binding on a timed path where some waypoint that
    misses could meet the threshold alone (more time cannot help one that cannot), the
    corner next to misses and its closest exact pair, the exact-axis branch faster than the
    joints, and a fixed Kj the initial-stiffness stage could choose.
    """
    if not axis_missed:
        return []
    keys = path_keys(trajectory)
    out = []
    steps = next((c for c in checks if c.name == "joint_step_ratio"), None)
    limit = res.verify.max_axis_error_deg
    by_trajectory = (axis_error_deg > limit if diagnosis is None
                     else limited_by_trajectory(axis_error_deg, diagnosis.bound_deg, limit))
    if res.path.timed and steps is not None and steps.value >= VELOCITY_BINDS and by_trajectory.any():
        out.append(Hint("velocity_binds", keys.duration, keys.more_time,
                        facts={"times_step_bound": steps.value, "waypoints_limited_by_trajectory":
                               int(by_trajectory.sum())}))
    if diagnosis is not None:
        out += (_corner_hints(res, trajectory, diagnosis, _clearance_binds(checks, axis_error_deg, limit))
                + _branch_hints(trajectory, diagnosis))
    if res.kj is not None and res.kj_bounds is None:
        # the fixed Kj's range as the bounds to try (Eq. 13 then chooses within it)
        bounds = [float(res.kj.min()), float(res.kj.max())]
        out.append(Hint("kj_fixed", "stiffness.joint_bounds", "stiffness.joint_bounds instead of stiffness.joint",
                        facts={"suggested_bounds": bounds}))
    return out


def _room(room: tuple[str, float, float] | None, trajectory: Trajectory) -> Room | None:
    """A `room_for_steps` result with the setting named for the task's path type."""
    if room is None:
        return None
    if room[0] == "duration_s":
        return Room(path_keys(trajectory).duration, room[1], room[2], "s")
    return Room("solver.jump_threshold_rad", room[1], room[2], "rad")


def _clearance_binds(checks: list[Check], axis_error_deg: np.ndarray, limit_deg: float) -> dict[str, list[int]]:
    """The scene's pairs that bind (at their clearance margin) at waypoints that miss the axis
    threshold `limit_deg` [deg]: pair name → those waypoints ({} without a scene).
    """
    check = next((c for c in checks if c.name == "collision_clearance_m"), None)
    binding = [] if check is None else check.extra.get("binding", [])
    missed = {b["pair"]: [int(i) for i in b["waypoints"] if axis_error_deg[i] > limit_deg] for b in binding}
    return {pair: wps for pair, wps in missed.items() if wps}


def _corner_hints(res: Resolved, trajectory: Trajectory, d: Diagnosis,
                  clearance_binds: dict[str, list[int]]) -> list[Hint]:
    """The corner next to misses that each waypoint alone meets, and what its closest exact
    pair needs (`Diagnosis.axis_turn`, `Diagnosis.corner_room`). Where the scene's clearance
    binds at missed waypoints near the corner (`clearance_binds`, pair → waypoints), the
    hint names the pair and promises nothing of a rounder corner: the corner is then not
    the only limit (on stress task 44 of bench/stress.py, rounding the corner that binds
    against the mounting plane lost more waypoints).
    """
    turn = d.axis_turn
    if turn is None:
        return []
    keys = path_keys(trajectory)
    timed = res.path.timed
    facts: dict[str, Any] = {"turn_deg": turn.turn_deg, "waypoint": turn.waypoint, "missed": turn.missed}
    near = {pair: [i for i in wps if abs(i - turn.waypoint - 0.5) <= DIAGNOSE.near_corner]
            for pair, wps in clearance_binds.items()}
    near = {pair: wps for pair, wps in near.items() if wps}
    if near:
        facts["clearance_binds"] = near
    change: str | None = keys.more_time if timed else keys.more_samples
    if not timed:  # followed: the sharpest turn with twice the samples
        facts["turn_deg_twice_samples"] = twice = _turn_with_twice_the_samples(res, trajectory, turn.waypoint)
        if twice is not None and twice > SPREAD_BY_SAMPLES * turn.turn_deg:
            change = None  # more samples leave the turn within one step
    out = [Hint("corner", keys.duration if timed else keys.samples, change, facts=facts)]
    if turn.pair_step_bounds is not None and turn.pair_step_bounds > 1.0:
        room = _room(d.corner_room, trajectory)
        out.append(Hint("corner_pair", None if room is None else room.key, None, room,
                        facts={"waypoint": turn.pair_waypoint, "times_step_bound": turn.pair_step_bounds,
                               "min_ratio": guaranteed_ratio()}))
    return out


def _turn_with_twice_the_samples(res: Resolved, trajectory: Trajectory, waypoint: int) -> float | None:
    """The sharpest turn [deg] of the desired axis between neighbouring waypoints of the path
    sampled at twice its `samples`, over the stretch from a step before the turn from
    `waypoint` to the next to a step after it (None for a CSV file's path).
    """
    if isinstance(trajectory, CsvPath):
        return None
    k0 = kinematics(res.arm, res.arm.q0)
    n = trajectory.samples
    dense = sample_path(trajectory.model_copy(update={"samples": 2 * n}), k0.position, k0.rotation, Path("."))
    desired = desired_axes(dense.tangent, res.sel)[0]
    # step j: path parameter j/(2n−1) to (j+1)/(2n−1)
    turn = required_turns_deg(desired, exact_frame(desired[0], res.mode).in_plane)
    scale = (2 * n - 1) / (n - 1)
    first, last = max(int(np.floor((waypoint - 1) * scale)), 0), int(np.ceil((waypoint + 2) * scale))
    return float(turn[first:last].max())


def _branch_hints(trajectory: Trajectory, d: Diagnosis) -> list[Hint]:
    """How fast the exact-axis configurations move over misses that no corner explains, and
    what fits them (`Diagnosis.exact_branch`, `Diagnosis.exact_branch_room`).
    """
    branch = d.exact_branch
    if branch is None:
        return []
    facts = {"start": branch.start, "end": branch.end, "waypoint": branch.waypoint, "joint": branch.joint,
             "times_step_bound": branch.times_bound, "set_dims": branch.set_dims}
    room = _room(d.exact_branch_room, trajectory) if branch.times_bound > 1.0 else None
    return [Hint("exact_branch", None if room is None else room.key, None, room, facts=facts)]
