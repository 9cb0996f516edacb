"""How far an arm's end effector can reach: a ball it never leaves, and the positions beyond it
(a fast, certain refusal of a path before any IK).
"""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin

from gcss_cli.model.robots import Arm


def reach(arm: Arm) -> tuple[np.ndarray, float] | None:
    """(centre, radius) [m] of a ball the end-effector frame never leaves, or None.

    For revolute joints the distance between consecutive joint origins is fixed, so the
    frame stays within Σ link lengths of the first joint's origin (which the base fixes).
    Prismatic joints change lengths: no bound then.
    """
    model, data = arm.model, arm.model.createData()
    if any(model.joints[j].shortname().startswith(("JointModelP", "JointModelPrismatic"))
           for j in range(1, model.njoints)):
        return None
    pin.framesForwardKinematics(model, data, arm.to_pin(arm.q0))
    origins = [np.array(data.oMi[j].translation) for j in range(1, model.njoints)]
    origins.append(np.array(data.oMf[arm.frame_id].translation))
    radius = float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(origins)))
    return origins[0], radius


def beyond_reach(arm: Arm, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, float] | None]:
    """Which of `positions` (N,3) [m] lie outside the ball of `reach(arm)`: (mask (N,),
    distance beyond the ball (N,) [m], the ball or None). No IK: a fast, certain refusal.
    """
    ball = reach(arm)
    n = len(positions)
    if ball is None:
        return np.zeros(n, dtype=bool), np.zeros(n), None
    beyond = np.linalg.norm(np.asarray(positions) - ball[0], axis=1) - ball[1]
    return beyond > ball[1] * 1e-9 + 1e-9, beyond, ball
