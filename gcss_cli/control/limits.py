"""The controller stage's settings: the arm's joint limits (the task's, else the vendor's) and
the scales the task applies to them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gcss_cli.control.timing import Limits

if TYPE_CHECKING:
    from gcss_cli.core.setting import Resolved
    from gcss_cli.errors import Problem
    from gcss_cli.model.robots import Arm
    from gcss_cli.task.schema import Task

# Vendor-published per-joint acceleration limits [rad/s²], by example-robot-data name.
# panda: libfranka include/franka/rate_limiting.h, kMaxJointAcceleration (Franka Emika).
ACCELERATION_LIMITS = {"panda": (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)}
# Vendor-published per-joint jerk limits [rad/s³]; panda: the same header, kMaxJointJerk.
JERK_LIMITS = {"panda": (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)}


@dataclass(frozen=True)
class ControllerSettings:
    """What the controller stage needs; limits per joint.

    velocity_limit [rad/s], acceleration_limit [rad/s²] and jerk_limit [rad/s³] are the arm's;
    the scales in (0, 1] multiply them for planning and checking (the jerk by
    acceleration_scale: a slower arm changes its acceleration more slowly too).

    Attributes:
        rate_hz: the controller's sample rate [Hz].
        velocity_limit: (n,) the arm's velocity limits [rad/s].
        acceleration_limit: (n,) the arm's acceleration limits [rad/s²].
        jerk_limit: (n,) the arm's jerk limits [rad/s³].
        velocity_scale: the fraction of the velocity limits planned with, in (0, 1].
        acceleration_scale: the fraction of the acceleration and jerk limits planned with, in (0, 1].
        approach: whether a rest-to-rest move from q0 to the first waypoint comes first.
        rest_to_rest: whether a timed path starts and ends at rest (ramps at its ends).
    """

    rate_hz: float
    velocity_limit: np.ndarray
    acceleration_limit: np.ndarray
    jerk_limit: np.ndarray
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    approach: bool = True
    rest_to_rest: bool = True

    @property
    def v_max(self) -> np.ndarray:
        """(n,) velocity limit used [rad/s]."""
        return self.velocity_scale * np.asarray(self.velocity_limit, dtype=float)

    @property
    def a_max(self) -> np.ndarray:
        """(n,) acceleration limit used [rad/s²]."""
        return self.acceleration_scale * np.asarray(self.acceleration_limit, dtype=float)

    @property
    def j_max(self) -> np.ndarray:
        """(n,) jerk limit used [rad/s³]."""
        return self.acceleration_scale * np.asarray(self.jerk_limit, dtype=float)

    @property
    def limits(self) -> Limits:
        """The three limits used, for the timing."""
        return Limits(self.v_max, self.a_max, self.j_max)


def settings_for(res: Resolved, task: Task) -> ControllerSettings:
    """ControllerSettings from a resolved task's `controller:` section and its arm.

    Args:
        res: the resolved task (its arm gives the velocity limits).
        task: the task; its `controller:` section must be present.

    Returns:
        The settings, with the acceleration and jerk limits of `arm_limit`.
    """
    c = task.controller
    assert c is not None, "settings_for needs a task with a controller: section"
    return ControllerSettings(rate_hz=c.rate_hz, velocity_limit=np.asarray(res.arm.velocity_limit, float),
                              acceleration_limit=np.asarray(arm_limit(res.arm, task, "acceleration"), float),
                              jerk_limit=np.asarray(arm_limit(res.arm, task, "jerk"), float),
                              velocity_scale=c.velocity_scale, acceleration_scale=c.acceleration_scale,
                              approach=c.approach, rest_to_rest=c.rest_to_rest)


def limit_problems(arm: Arm, task: Task) -> list[Problem]:
    """The controller's limits that a task with a `controller:` section lacks for its arm: the
    URDF's velocity limits (a joint without `<limit velocity>`), and the acceleration and jerk
    limits (no vendor default known) or a wrong count of them.

    Args:
        arm: the task's arm.
        task: the task.

    Returns:
        One `Problem` per missing or miscounted limit, naming `robot` and the URDF file, or
        `controller.<kind>_limit`; [] without a controller section or when all is given.
    """
    from gcss_cli.errors import Problem, TaskError

    out: list[Problem] = []
    unlimited = [name for name, v in zip(arm.joint_names, arm.velocity_limit) if not np.isfinite(v)]
    if task.controller is not None and unlimited:
        out.append(Problem(f"the URDF gives no velocity limit (<limit velocity=...>, rad/s) for "
                           f"{', '.join(unlimited)}; the controller stage plays and checks the trajectory "
                           "within the URDF's velocity limits: add them to the URDF", field="robot",
                           file=str(arm.urdf_path or "")))
    for kind in ("acceleration", "jerk") if task.controller is not None else ():
        try:
            arm_limit(arm, task, kind)
        except TaskError as e:
            out += list(e.problems)
    return out


def arm_limit(arm: Arm, task: Task, kind: str) -> list[float]:
    """The task's controller.<kind>_limit, else the vendor's for the arm.

    Args:
        arm: the task's arm (its joint count and names).
        task: the task, with a `controller:` section.
        kind: "acceleration" (limits in [rad/s²]) or "jerk" ([rad/s³]).

    Returns:
        One limit per actuated joint.

    Raises:
        TaskError: naming the field when neither the task nor a vendor gives the limits, or the
            count is not the arm's joint count.
    """
    from gcss_cli.errors import TaskError

    field, unit = f"controller.{kind}_limit", {"acceleration": "rad/s²", "jerk": "rad/s³"}[kind]
    given = getattr(task.controller, f"{kind}_limit")
    if given is None:
        given = {"acceleration": ACCELERATION_LIMITS, "jerk": JERK_LIMITS}[kind].get(task.robot.name or "")
        if given is None:
            raise TaskError(f"no vendor-published {kind} limits are known for '{arm.name}'; give one value "
                            f"per joint [{unit}] ({', '.join(arm.joint_names)}), e.g. from the arm's datasheet "
                            "or its controller configuration", field=field)
    if len(given) != arm.n:
        raise TaskError(f"has {len(given)} values; '{arm.name}' has {arm.n} actuated joints "
                        f"({', '.join(arm.joint_names)})", field=field)
    return list(given)
