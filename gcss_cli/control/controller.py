"""Stage 6 — controller: the optimised waypoints as a trajectory a joint controller can play.

The stage's parts, each pure functions on arrays (no task schema inside the math):

- `control.limits`: the arm's velocity, acceleration and jerk limits and the task's scales.
- `control.planning`: the approach from q0 and the path, timed within the limits and sampled
  at the controller rate.
- `control.targets`: the task's pose and desired axis (and the stiffness) at every sample.
- `control.checks`: the limit and held-pose checks on the samples.
- `control.csvfile`: controller.csv and result.npz's arrays, written, read back and verified.

`run_controller(res, task, q, kj)` is the adapter the pipeline calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from gcss_cli.control.checks import (
    joint_limit_check,
    limit_checks,
    pose_checks,
    timing_need,
    waypoint_timing_check,
)
from gcss_cli.control.hold import corner_stops, hold_pose, holder
from gcss_cli.control.limits import ControllerSettings, settings_for
from gcss_cli.control.phases import APPROACH
from gcss_cli.control.planning import ControllerFailure, Samples, plan
from gcss_cli.control.targets import evaluate_samples, sample_kj
from gcss_cli.core.sweep import difference_limits, difference_need
from gcss_cli.core.verify import LIMIT_TOL, Check
from gcss_cli.task.path import path_keys

if TYPE_CHECKING:
    from gcss_cli.core.setting import Resolved
    from gcss_cli.task.schema import Task


# what a clearance failure during the approach from q0 adds: that move is not planned around the scene
APPROACH_NOT_CLEAR = ("it is in the approach from robot.q0, a straight joint-space move that is not planned around "
                      "the scene: give a robot.q0 from which that move is clear, or set controller.approach: false "
                      "and bring the arm to the first waypoint with a motion planner")


@dataclass
class ControllerResult:
    """The controller-rate trajectory, what the task asks of it at every sample, and its checks.

    Attributes:
        settings: the limits and options it was planned with.
        samples: the trajectory at the controller rate.
        position_error_m: (M,) the held position components' error, norm [m].
        rotation_error_rad: (M,) the held rotation components' error, max |.| [rad].
        axis_error_deg: (M,) the axis error against the desired axis at that point of the path [deg].
        checks: the limit and held-pose checks (`control.checks`).
        max_position_error_m: verify's threshold the pose between waypoints is checked on [m].
        kj: (M, n) the joint stiffness at every sample [N·m/rad], with a stiffness schedule; else None.
        active: (M, 3, 3) the active Cartesian stiffness [N/m, world], with stiffness.active; else None.
    """

    settings: ControllerSettings
    samples: Samples
    position_error_m: np.ndarray  # (M,) held position components, norm [m]
    rotation_error_rad: np.ndarray  # (M,) held rotation components, max |.| [rad]
    axis_error_deg: np.ndarray  # (M,) [deg] against the desired axis at that point of the path
    checks: list[Check]
    max_position_error_m: float = math.nan  # verify's threshold the pose between waypoints is checked on
    kj: np.ndarray | None = None  # (M, n) Kj at every sample [N·m/rad], with a stiffness schedule
    active: np.ndarray | None = None  # (M, 3, 3) active Cartesian stiffness [N/m, world], with stiffness.active

    def summary(self) -> dict[str, Any]:
        """The settings and the samples' peaks for report.json's `controller` section: the
        limits used, the duration [s], the largest |q̇|/v, |q̈|/a, |q⃛|/j ratios (all samples,
        and the path's alone) and the largest path errors [m], [rad], [deg].
        """
        s, st = self.samples, self.settings
        on = s.phase != APPROACH
        return {"rate_hz": st.rate_hz, "samples": len(s.t), "duration_s": float(s.t[-1]),
                "approach_s": float(s.approach_s), "timing": s.method,
                "velocity_limit_rad_s": st.v_max.tolist(), "acceleration_limit_rad_s2": st.a_max.tolist(),
                "jerk_limit_rad_s3": st.j_max.tolist(),
                "velocity_scale": st.velocity_scale, "acceleration_scale": st.acceleration_scale,
                "rest_to_rest": st.rest_to_rest, "waypoint_times_s": s.waypoint_times.tolist(),
                "max_velocity_ratio": float((np.abs(s.qd) / st.v_max).max()),
                "max_acceleration_ratio": float((np.abs(s.qdd) / st.a_max).max()),
                "max_jerk_ratio": float((np.abs(s.qddd) / st.j_max).max()),
                "path_max_velocity_ratio": float((np.abs(s.qd[on]) / st.v_max).max()) if on.any() else 0.0,
                "path_max_acceleration_ratio": float((np.abs(s.qdd[on]) / st.a_max).max()) if on.any() else 0.0,
                "path_position_error_m_max": float(self.position_error_m[on].max()) if on.any() else 0.0,
                "path_orientation_error_rad_max": float(self.rotation_error_rad[on].max()) if on.any() else 0.0,
                "path_axis_error_deg_max": float(self.axis_error_deg[on].max()) if on.any() else 0.0,
                "path_axis_error_deg_mean": float(self.axis_error_deg[on].mean()) if on.any() else 0.0}


def played(res: Resolved, task: Task, q: np.ndarray, settings: ControllerSettings) -> Samples:
    """The trajectory the arm plays through the waypoints q (N, n) [rad]: planned within the
    limits (at rest at the path's corners) and held on the task's pose at every sample (`hold`).

    Raises:
        ControllerFailure: when no timing within the limits is found.
    """
    s = plan(res.path.t, q, res.path.timed, res.arm.q0, settings, corner_stops(res, task, q), holder(res, task))
    return hold_pose(res, task, s, settings.rate_hz)


def run_controller(res: Resolved, task: Task, q: np.ndarray, kj: np.ndarray) -> ControllerResult:
    """The controller stage on a resolved task with a `controller:` section.

    Args:
        res: the resolved task.
        task: the task (its `controller:` section and its path's keys for the hints).
        q: (N, n) the optimised waypoints [rad].
        kj: (n,) the joint stiffness [N·m/rad], or (N, n) a schedule, one row per waypoint.

    Returns:
        The sampled trajectory with its errors and checks.

    Raises:
        GcssError: (field `controller`) when no timing within the limits is found.
    """
    from gcss_cli.errors import GcssError

    settings = settings_for(res, task)
    try:
        s = played(res, task, q, settings)
    except ControllerFailure as e:
        raise GcssError(str(e), field="controller") from None
    perr, rerr, axis = evaluate_samples(res, task, s, kj)
    v = res.verify
    keys = path_keys(task.trajectory)
    names = list(res.arm.joint_names)
    if res.path.timed:
        duration = float(res.path.t[-1] - res.path.t[0])
        rows = difference_limits(res)
        at_waypoints = difference_need(rows, q)
        need = max(timing_need(s, settings.limits), at_waypoints[0])
        checks = limit_checks(s, settings, names, duration, need, keys=keys)
        checks.append(waypoint_timing_check(rows, at_waypoints, names, duration, need, keys))
    else:
        checks = limit_checks(s, settings, names, keys=keys)
    checks += pose_checks(s, perr, rerr, v.max_position_error_m, v.max_orientation_error_rad, q, keys=keys)
    checks.append(joint_limit_check(s, *res.arm.urdf_limits, names, LIMIT_TOL))
    kj_samples = sample_kj(s, kj) if np.ndim(kj) == 2 else None
    return ControllerResult(settings, s, perr, rerr, axis, checks, v.max_position_error_m, kj_samples)
