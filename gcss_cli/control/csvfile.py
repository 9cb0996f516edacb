"""controller.csv and the controller's arrays of result.npz: the columns written, the file
read back, and `gcss verify`'s recomputation compared with it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gcss_cli.control.controller import ControllerResult, run_controller
from gcss_cli.control.targets import sample_active
from gcss_cli.core.verify import Check

if TYPE_CHECKING:
    from gcss_cli.core.setting import Resolved
    from gcss_cli.task.schema import Task

CSV_FIXED = ["t", "phase", "waypoint"]
CSV_TAIL = ["position_error_m", "orientation_error_rad", "axis_error_deg"]
# with stiffness.active: the upper triangle of the active Cartesian stiffness [N/m, world]
ACTIVE_ENTRIES = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
CSV_ACTIVE = [f"ka_{'xyz'[i]}{'xyz'[j]}" for i, j in ACTIVE_ENTRIES]
# controller.csv equals the recomputation when no value differs by more than this, relative to
# max(1, |value|): the CSV holds each value exactly (shortest round-trip repr); the slack is
# for a recomputation on another machine's floating point
MATCH_TOL = 1e-9


def csv_header(joint_names: list[str], active: bool = False) -> list[str]:
    """controller.csv's column names.

    Args:
        joint_names: the arm's actuated joints.
        active: whether the active Cartesian stiffness's columns follow.

    Returns:
        t [s], phase (0 approach, 1 path, 2 ramp), waypoint (fractional index), q_<joint> [rad],
        qd_<joint> [rad/s], qdd_<joint> [rad/s²], and the held position [m], orientation [rad]
        and axis [deg] errors; with `active`, then the active Cartesian stiffness's upper
        triangle ka_xx … ka_zz [N/m, world].
    """
    return (CSV_FIXED + [f"q_{j}" for j in joint_names] + [f"qd_{j}" for j in joint_names]
            + [f"qdd_{j}" for j in joint_names] + CSV_TAIL + (CSV_ACTIVE if active else []))


def csv_rows(r: ControllerResult) -> np.ndarray:
    """controller.csv's rows (M, columns), in the order of `csv_header` (with the active
    stiffness's columns when r.active is set).
    """
    s = r.samples
    active = [] if r.active is None else [np.stack([r.active[:, i, j] for i, j in ACTIVE_ENTRIES], axis=1)]
    return np.hstack([s.t[:, None], s.phase[:, None], s.waypoint[:, None], s.q, s.qd, s.qdd,
                      r.position_error_m[:, None], r.rotation_error_rad[:, None], r.axis_error_deg[:, None],
                      *active])


def npz_arrays(r: ControllerResult) -> dict[str, np.ndarray]:
    """The controller's arrays for result.npz, under controller_* keys."""
    s = r.samples
    return {"controller_t": s.t, "controller_q": s.q, "controller_qd": s.qd, "controller_qdd": s.qdd,
            "controller_phase": s.phase, "controller_waypoint": s.waypoint,
            "controller_waypoint_times": s.waypoint_times,
            "controller_position_error_m": r.position_error_m,
            "controller_orientation_error_rad": r.rotation_error_rad,
            "controller_axis_error_deg": r.axis_error_deg,
            "controller_velocity_limit": r.settings.v_max, "controller_acceleration_limit": r.settings.a_max,
            "controller_jerk_limit": r.settings.j_max,
            "controller_max_position_error_m": np.array(r.max_position_error_m),
            **({"controller_kj": r.kj} if r.kj is not None else {}),
            **({"controller_active_k_world": r.active} if r.active is not None else {})}


def read_csv(path: str | Path, joint_names: list[str]) -> np.ndarray:
    """controller.csv read back.

    Args:
        path: the file.
        joint_names: the arm's actuated joints (the header expected, `csv_header`, with or
            without the active stiffness's columns).

    Returns:
        (M, columns) its values, M ≥ 2.

    Raises:
        OutputError: naming the file and what is wrong (missing, unreadable, another header, a
            value not a number, too few rows or columns).
    """
    import csv

    from gcss_cli.errors import OutputError

    path = Path(path)
    if not path.is_file():
        raise OutputError("file not found (add a `controller:` section to the task and run `gcss optimize`)",
                          file=path)
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise OutputError(f"cannot read: {e}", file=path) from e
    expected = csv_header(joint_names)
    if rows and [h.strip() for h in rows[0]] == csv_header(joint_names, active=True):
        expected = csv_header(joint_names, active=True)  # with the active stiffness's columns
    if not rows or [h.strip() for h in rows[0]] != expected:
        raise OutputError(f"header is not {','.join(expected)}", file=path, field="header")
    try:
        data = np.array([[float(c) for c in row] for row in rows[1:]], dtype=float)
    except ValueError:
        raise OutputError("a value is not a number", file=path) from None
    if data.ndim != 2 or data.shape[1] != len(expected) or len(data) < 2:
        raise OutputError(f"expected at least 2 rows of {len(expected)} columns (truncated?)", file=path)
    return data


def verify_csv(res: Resolved, task: Task, q: np.ndarray, kj: np.ndarray, path: str | Path,
               k_active: np.ndarray | None = None) -> list[Check]:
    """`gcss verify`'s controller part: the stage recomputed from the written waypoints and
    compared with controller.csv.

    Args:
        res: the resolved task.
        task: the task, with a `controller:` section.
        q: (N, n) the waypoints as joints.csv has them [rad].
        kj: (n,) the joint stiffness [N·m/rad], or (N, n) a schedule.
        path: controller.csv.
        k_active: (N, 3, 3) the active Cartesian stiffness per waypoint [N/m, world], when the
            task has one.

    Returns:
        The recomputation's checks and controller_csv_matches (the largest relative difference,
        limit MATCH_TOL); a missing file fails that check alone.
    """
    path = Path(path)
    if not path.is_file():
        return [Check("controller_csv_matches", False, 1.0, 0.0, f"{path} is missing; the task has a controller: "
                      "section")]
    r = run_controller(res, task, q, kj)
    if k_active is not None:
        r.active = sample_active(r.samples, k_active)
    recorded = read_csv(path, list(res.arm.joint_names))
    expected = csv_rows(r)
    if recorded.shape != expected.shape:
        return r.checks + [Check("controller_csv_matches", False, float(len(recorded)), float(len(expected)),
                                 f"controller.csv has {len(recorded)} rows; recomputed from joints.csv: "
                                 f"{len(expected)}")]
    scale = np.maximum(1.0, np.abs(expected))
    diff = np.abs(recorded - expected) / scale
    worst = float(diff.max())
    row, col = np.unravel_index(int(np.argmax(diff)), diff.shape)
    return r.checks + [Check("controller_csv_matches", worst <= MATCH_TOL, worst, MATCH_TOL,
                             "controller.csv vs. recomputed from joints.csv" + (
                                 "" if worst <= MATCH_TOL else
                                 f" (worst row {row + 2}, column "
                                 f"{csv_header(list(res.arm.joint_names), r.active is not None)[col]})"))]
