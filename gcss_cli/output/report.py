"""report.json's contents and task.yaml's (the task as run, every default spelt out)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gcss_cli import __version__
from gcss_cli.core.evaluate import joint_steps

if TYPE_CHECKING:
    from gcss_cli.api.pipeline import Run
    from gcss_cli.core.evaluate import Evaluation
    from gcss_cli.diagnose.reachable import AxisTurn, BranchJumps, ExactBranch


def dependency_versions() -> dict[str, str]:
    """Python's and the installed dependencies' versions, for report.json."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("numpy", "scipy", "pin", "example-robot-data", "example-robot-data-loaders", "pydantic", "pyyaml",
                 "typer", "rerun-sdk", "matplotlib", "mujoco"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


def task_as_run(run: Run) -> dict[str, Any]:
    """The task with every default filled in; re-running it reproduces the result
    (Kj chosen by the initial-stiffness stage is written as `stiffness.joint`).
    """
    res = run.resolved
    t = run.task.model_dump(mode="json", exclude_none=True)
    arm = res.arm
    t["name"] = run.task.name or res.task_file.stem
    robot = t["robot"]
    if "urdf" in robot:
        robot["urdf"] = str((res.task_file.parent / robot["urdf"]).resolve())
    if "package_dirs" in robot:
        robot["package_dirs"] = package_dirs(run)
    robot["end_effector"] = arm.frame_name
    robot["locked_joints"] = list(arm.locked_joints)  # the defaults per robot, spelt out
    robot["q0"] = [float(v) for v in arm.q0]
    traj = t["trajectory"]
    if traj["type"] == "csv":
        traj["file"] = str((res.task_file.parent / traj["file"]).resolve())
    else:
        if traj["type"] == "line":
            traj.setdefault("start", [float(v) for v in res.path.position[0]])
        traj.setdefault("orientation", {"quat_xyzw": [float(v) for v in res.path.quat_xyzw[0]]})
    # with a schedule, Kj per waypoint is in stiffness.csv and result.npz, and the bounds and
    # rate limit stay for verify to check it (re-running repeats Eq. 13 within the bounds)
    if not run.resolved.scheduled:
        t["stiffness"]["joint"] = [float(v) for v in run.kj]
        # a task may give only one of joint and joint_bounds: the bounds Kj was chosen within
        # stay in result.npz (`kj_bounds`) and in task.yaml's header comment
        t["stiffness"].pop("joint_bounds", None)
    ctl = getattr(run, "controller", None)
    if ctl is not None:  # the default limits, spelt out
        t["controller"]["acceleration_limit"] = [float(v) for v in ctl.settings.acceleration_limit]
        t["controller"]["jerk_limit"] = [float(v) for v in ctl.settings.jerk_limit]
    t.pop("output", None)
    return t


def task_hash(task_dict: dict[str, Any]) -> str:
    """SHA-256 of the task as run (its JSON with sorted keys)."""
    return hashlib.sha256(json.dumps(task_dict, sort_keys=True).encode()).hexdigest()


def package_dirs(run: Run) -> list[str]:
    """The task's `robot.package_dirs` as absolute folders (given relative to the task file)."""
    base = run.resolved.task_file.parent
    return [str((base / Path(d).expanduser()).resolve()) for d in (run.task.robot.package_dirs or [])]


def metrics(ev: Evaluation, q: np.ndarray) -> dict[str, Any]:
    """report.json's metrics of a trajectory q [rad]: the evaluation's summary and the largest joint step."""
    m = ev.summary()
    m["largest_joint_step_rad"] = float(joint_steps(q).max()) if len(q) > 1 else 0.0
    return m


def reachable_summary(axis_error_deg: np.ndarray, bound_deg: np.ndarray, limit_deg: float,
                      jumps: BranchJumps | None = None, turn: AxisTurn | None = None,
                      room: tuple[str, float, float] | None = None, branch: ExactBranch | None = None,
                      branch_room: tuple[str, float, float] | None = None) -> dict[str, Any]:
    """Trajectory vs the per-waypoint multi-start bound, and which of the two limits the task;
    with `jumps` (`diagnose.reachable.branch_jumps`), where the bound's configurations are not one
    executable path; with `turn` (`diagnose.reachable.sharpest_turn`), the corner next to the misses,
    and with `room` (`diagnose.reachable.room_for_exact_pair`), what its closest exact pair needs;
    with `branch` (`diagnose.reachable.exact_branch_speed`), how fast the exact-axis configurations
    move over misses away from corners, and with `branch_room`, what that needs.
    """
    from gcss_cli.diagnose.reachable import limited_by_trajectory  # here: only a failed run needs it

    gap = axis_error_deg - bound_deg
    robot_limited = (axis_error_deg > limit_deg) & (bound_deg > limit_deg)
    out: dict[str, Any] = {
        "per_waypoint_bound_deg": [float(v) for v in bound_deg],
        "bound_mean_deg": float(bound_deg.mean()), "bound_max_deg": float(bound_deg.max()),
        "trajectory_mean_deg": float(axis_error_deg.mean()), "trajectory_max_deg": float(axis_error_deg.max()),
        "gap_mean_deg": float(gap.mean()),
        "waypoints_limited_by_robot_and_kj": int(robot_limited.sum()),
        "waypoints_limited_by_trajectory": int(limited_by_trajectory(axis_error_deg, bound_deg, limit_deg).sum()),
        # of the robot-limited ones: where the trajectory is still more than the threshold
        # above what the waypoint alone reaches (continuity and velocity limits cost that much)
        "waypoints_robot_limited_and_above_bound": int((robot_limited & (gap > limit_deg)).sum()),
    }
    if jumps is not None:
        out["bound_steps_above_step_bound"] = jumps.count
        out["bound_largest_step"] = {"from_waypoint": jumps.waypoint, "joint": jumps.joint,
                                     "step_rad": jumps.step_rad, "times_step_bound": jumps.times_bound}
    if turn is not None:
        out["sharpest_axis_turn_near_misses"] = {"from_waypoint": turn.waypoint, "turn_deg": turn.turn_deg,
                                                 "missed_waypoints_near": turn.missed,
                                                 "closest_exact_pair_step_bounds": turn.pair_step_bounds,
                                                 "closest_exact_pair_from_waypoint": turn.pair_waypoint}
        if room is not None:  # e.g. closest_exact_pair_needs_duration_s: the least that brings it within a step
            out["sharpest_axis_turn_near_misses"][f"closest_exact_pair_needs_{room[0]}"] = room[1]
    if branch is not None:
        out["exact_axis_branch_over_misses"] = {"from_waypoint": branch.start, "to_waypoint": branch.end,
                                                "times_step_bound": branch.times_bound,
                                                "largest_step_from_waypoint": branch.waypoint, "joint": branch.joint,
                                                "exact_axis_set_dims": branch.set_dims}
        if branch_room is not None:  # e.g. needs_duration_s: the least that brings its steps within the bound
            out["exact_axis_branch_over_misses"][f"needs_{branch_room[0]}"] = branch_room[1]
    return out


def report_dict(run: Run, task_dict: dict[str, Any]) -> dict[str, Any]:
    """report.json: versions, the task's hash, the verdict, timings, the solver, Kj, metrics and checks."""
    opt = run.optimized
    rep = {
        "gcss_version": __version__,
        "dependencies": dependency_versions(),
        "task_sha256": task_hash(task_dict),
        "task": task_dict.get("name"),
        "passed": run.passed,
        "timings_s": {k: float(v) for k, v in run.timings_s.items()},
        "solver": {
            "method": run.resolved.solver.method,
            "strategy": run.resolved.solver.strategy,
            "waypoints": len(opt.waypoints),
            "iterations_total": int(opt.iterations.sum()),
            "iterations_mean": float(opt.iterations.mean()),
            "iterations_per_waypoint": opt.iterations.tolist(),
            "failures": len(opt.failures),
            "chosen": opt.chosen,  # the stage of the trajectory method whose trajectory is the result
            **({"chosen_search": opt.chosen_search} if opt.chosen_search is not None else {}),
            "stages": opt.stages,
            "time_budget_ended_search": opt.budget_ended,
            "failed_waypoints": [{"waypoint": i, "message": opt.waypoints[i].message,
                                  "constraint_violation": opt.waypoints[i].constraint_violation}
                                 for i in opt.failures[:50]],
        },
        "kj": [float(v) for v in run.kj],
        **({"kj_schedule": sched.as_dict()} if (sched := getattr(run, "schedule", None)) is not None else {}),
        "metrics": {"baseline": metrics(run.baseline_eval, run.baseline.q),
                    "optimized": metrics(run.verification.evaluation, opt.q)},
        "checks": [c.as_dict() for c in run.verification.checks],
        "hints": [h.as_dict() for h in run.hints],  # what the diagnosis suggests (`diagnose.hints`)
    }
    ctl, act = getattr(run, "controller", None), getattr(run, "active", None)
    if ctl is not None:
        rep["controller"] = ctl.summary()
    if act is not None:
        rep["active"] = act.summary()
    d = run.diagnosis
    if d is not None:
        rep["reachable"] = reachable_summary(run.verification.evaluation.axis_error_deg, d.bound_deg,
                                             run.resolved.verify.max_axis_error_deg, d.bound_jumps, d.axis_turn,
                                             d.corner_room, d.exact_branch, d.exact_branch_room)
    if run.certificate is not None:  # the certified bound and the gap (diagnose/certificate.py)
        rep.setdefault("reachable", {})["certificate"] = run.certificate.summary(
            float(run.verification.evaluation.axis_error_deg.mean()))
    if run.initial is not None:
        ini = run.initial
        rep["initial_stiffness"] = {"kj": ini.kj.tolist(), "waypoints": ini.waypoints.tolist(),
                                    "objective_eq13": ini.objective, "starts": ini.starts, "time_s": ini.time_s}
    return rep
