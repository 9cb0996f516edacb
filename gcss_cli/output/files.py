"""Writers and readers of the output folder (docs/outputs.md), apart from the math.

A run is written into a temporary sibling folder and renamed into place only when
complete, so an earlier output folder is never half-overwritten.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import re
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import yaml

from gcss_cli import __version__, host
from gcss_cli.core.evaluate import joint_steps
from gcss_cli.errors import OutputError
from gcss_cli.output.active import HEADER as ACTIVE_HEADER
from gcss_cli.output.active import csv_rows as active_csv_rows
from gcss_cli.output.active import npz_arrays as active_npz_arrays

STIFFNESS_HEADER = ["t", "axis_error_deg", "theta_deg", "beta", "lambda_max", "lambda_min", "major_x", "major_y",
                    "major_z", "desired_x", "desired_y", "desired_z"]
KJ_COLUMN = "kj_"  # then one column per joint, kj_<joint name> [N·m/rad]: the joint stiffness at the waypoint


def stiffness_header(joint_names) -> list[str]:
    """stiffness.csv's header: STIFFNESS_HEADER, then Kj of every joint (kj_<joint name>)."""
    return STIFFNESS_HEADER + [KJ_COLUMN + name for name in joint_names]


def dependency_versions() -> dict[str, str]:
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


def task_as_run(run) -> dict:
    """The task with every default filled in; re-running it reproduces the result
    (Kj chosen by the initial-stiffness stage is written as `stiffness.joint`)."""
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
    if getattr(run, "controller", None) is not None:  # the default limits, spelt out
        t["controller"]["acceleration_limit"] = [float(v) for v in run.controller.settings.acceleration_limit]
        t["controller"]["jerk_limit"] = [float(v) for v in run.controller.settings.jerk_limit]
    t.pop("output", None)
    return t


def task_hash(task_dict: dict) -> str:
    return hashlib.sha256(json.dumps(task_dict, sort_keys=True).encode()).hexdigest()


def _csv_text(header: list[str], rows: np.ndarray) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([repr(float(v)) for v in r])  # repr: shortest exact round-trip
    return buf.getvalue()


def package_dirs(run) -> list[str]:
    """The task's `robot.package_dirs` as absolute folders (given relative to the task file)."""
    base = run.resolved.task_file.parent
    return [str((base / Path(d).expanduser()).resolve()) for d in (run.task.robot.package_dirs or [])]


def task_arrays(res) -> dict[str, np.ndarray]:
    """The keys of result.npz that a resolved task fixes before it is solved (the path, the
    arm, the settings): what the writers can prepare from while the task is solved."""
    return {
        "t": res.path.t, "joint_names": np.array(res.arm.joint_names),
        "kj_rate": res.kj_rate if res.kj_rate is not None else np.full(res.arm.n, np.nan),
        "position": res.path.position, "quat_xyzw": res.path.quat_xyzw, "tangent": res.path.tangent,
        "desired_axis": res.desired_world,
        "kj_bounds": res.kj_bounds if res.kj_bounds is not None else np.full((res.arm.n, 2), np.nan),
        "lower": res.arm.lower, "upper": res.arm.upper, "velocity_limit": res.arm.velocity_limit,
        "timed": np.array(res.path.timed), "mode": np.array(res.mode), "space": np.array(res.space),
        "alpha": np.array(res.alpha), "max_axis_error_deg": np.array(res.verify.max_axis_error_deg),
        "robot": np.array(res.arm.name), "end_effector": np.array(res.arm.frame_name),
        "urdf": np.array(str(res.arm.urdf_path)),
        **(res.clearance.scene_arrays() if res.clearance is not None else {}),
    }


def result_arrays(run) -> dict[str, np.ndarray]:
    """Contents of result.npz (docs/outputs.md, plus what the plots and simulation need)."""
    res, ev, bev = run.resolved, run.verification.evaluation, run.baseline_eval
    return {
        **task_arrays(res), "q": run.optimized.q, "kj": run.kj,
        "kj_path": run.kj_path,  # (N,n) Kj at every waypoint [N·m/rad]: the schedule's, or kj on every row
        "major_axis": ev.major_axis, "theta_deg": ev.theta_deg,
        "axis_error_deg": ev.axis_error_deg, "beta": ev.beta, "lambda_max": ev.lambda_max,
        "lambda_min": ev.lambda_min, "ellipse_axes": ev.axes, "ellipse_stiffness": ev.stiffness,
        "ee_position": ev.ee_position, "position_error": ev.position_error, "rotation_error": ev.rotation_error,
        "baseline_q": run.baseline.q, "baseline_axis_error_deg": bev.axis_error_deg,
        "baseline_theta_deg": bev.theta_deg, "baseline_beta": bev.beta, "baseline_major_axis": bev.major_axis,
        "baseline_ellipse_axes": bev.axes, "baseline_ellipse_stiffness": bev.stiffness,
        "baseline_lambda_max": bev.lambda_max, "baseline_lambda_min": bev.lambda_min,
        "bound_axis_error_deg": (run.diagnosis.bound_deg if run.diagnosis is not None
                                 else np.full(res.path.n, np.nan)),
        "bound_q": (run.diagnosis.bound_q if run.diagnosis is not None
                    else np.full((res.path.n, res.arm.n), np.nan)),
        "iterations": run.optimized.iterations, "success": np.array([w.success for w in run.optimized.waypoints]),
        **_controller_arrays(run), **active_npz_arrays(run),
        "name": np.array(run.task.name or res.task_file.stem),
        "package_dirs": np.array(package_dirs(run), dtype=str),
    }


def _controller_arrays(run) -> dict[str, np.ndarray]:
    """controller_* arrays of result.npz when the run has a controller stage, else none."""
    if getattr(run, "controller", None) is None:
        return {}
    from gcss_cli.control.controller import npz_arrays

    return npz_arrays(run.controller)


def metrics(ev, q: np.ndarray) -> dict:
    m = ev.summary()
    m["largest_joint_step_rad"] = float(joint_steps(q).max()) if len(q) > 1 else 0.0
    return m


def reachable_summary(axis_error_deg: np.ndarray, bound_deg: np.ndarray, limit_deg: float,
                      jumps=None, turn=None, room=None, branch=None, branch_room=None) -> dict:
    """Trajectory vs the per-waypoint multi-start bound, and which of the two limits the task;
    with `jumps` (`diagnose.reachable.branch_jumps`), where the bound's configurations are not one
    executable path; with `turn` (`diagnose.reachable.sharpest_turn`), the corner next to the misses,
    and with `room` (`diagnose.reachable.room_for_exact_pair`), what its closest exact pair needs;
    with `branch` (`diagnose.reachable.exact_branch_speed`), how fast the exact-axis configurations
    move over misses away from corners, and with `branch_room`, what that needs."""
    gap = axis_error_deg - bound_deg
    robot_limited = (axis_error_deg > limit_deg) & (bound_deg > limit_deg)
    out = {
        "per_waypoint_bound_deg": [float(v) for v in bound_deg],
        "bound_mean_deg": float(bound_deg.mean()), "bound_max_deg": float(bound_deg.max()),
        "trajectory_mean_deg": float(axis_error_deg.mean()), "trajectory_max_deg": float(axis_error_deg.max()),
        "gap_mean_deg": float(gap.mean()),
        "waypoints_limited_by_robot_and_kj": int(robot_limited.sum()),
        "waypoints_limited_by_trajectory": int(((axis_error_deg > limit_deg) & (bound_deg <= limit_deg)).sum()),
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


def report_dict(run, task_dict: dict) -> dict:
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
        **({"kj_schedule": run.schedule.as_dict()} if getattr(run, "schedule", None) is not None else {}),
        "metrics": {"baseline": metrics(run.baseline_eval, run.baseline.q),
                    "optimized": metrics(run.verification.evaluation, opt.q)},
        "checks": [c.as_dict() for c in run.verification.checks],
    }
    if getattr(run, "controller", None) is not None:
        rep["controller"] = run.controller.summary()
    if getattr(run, "active", None) is not None:
        rep["active"] = run.active.summary()
    d = run.diagnosis
    if d is not None:
        rep["reachable"] = reachable_summary(run.verification.evaluation.axis_error_deg, d.bound_deg,
                                             run.resolved.verify.max_axis_error_deg, d.bound_jumps, d.axis_turn,
                                             d.corner_room, d.exact_branch, d.exact_branch_room)
    if getattr(run, "certificate", None) is not None:  # the certified bound and the gap (diagnose/certificate.py)
        rep.setdefault("reachable", {})["certificate"] = run.certificate.summary(
            float(run.verification.evaluation.axis_error_deg.mean()))
    if run.initial is not None:
        ini = run.initial
        rep["initial_stiffness"] = {"kj": ini.kj.tolist(), "waypoints": ini.waypoints.tolist(),
                                    "objective_eq13": ini.objective, "starts": ini.starts, "time_s": ini.time_s}
    return rep


# A folder holding one of these files was written by gcss and may be replaced whole.
OUTPUT_MARKERS = ("task.yaml", "joints.csv", "report.json")
# Every name `gcss optimize` and `gcss simulate` write into an output folder (and plots/);
# anything else there is the user's, and gcss never deletes it.
WRITTEN_FILES = frozenset({"task.yaml", "joints.csv", "stiffness.csv", "result.npz", "report.json", "recording.rrd",
                           "controller.csv", "active_stiffness.csv", "simulation.json", "simulation.npz", "simulation.rrd"})
WRITTEN_PLOTS = re.compile(r"(axis_error|joints|ellipses_top|controller|simulation_[a-z_]+)\.png")
# a file being written atomically (`.NAME.tmp-…`) next to its final name
PARTIAL = re.compile(r"\.(.+)\.tmp-.*")


def _written_by_gcss(name: str, pattern) -> bool:
    partial = PARTIAL.fullmatch(name)
    name = partial.group(1) if partial else name
    return name in WRITTEN_FILES if pattern is None else bool(pattern.fullmatch(name))


def files_not_written_by_gcss(folder: Path) -> list[str]:
    """Paths (relative to `folder`) of entries that no gcss command writes there."""
    out = []
    for p in sorted(Path(folder).iterdir()):
        if p.name == "plots" and p.is_dir():
            out += [f"plots/{q.name}" for q in sorted(p.iterdir())
                    if not (q.is_file() and _written_by_gcss(q.name, WRITTEN_PLOTS))]
        elif not (p.is_file() and _written_by_gcss(p.name, None)):
            out.append(p.name + ("/" if p.is_dir() else ""))
    return out


def check_target(target: Path, overwrite: bool = True) -> None:
    """Refuse an output folder that must not be replaced (`OutputError`, exit 2), before any work."""
    target = Path(target)
    if target.exists() and not overwrite:
        raise OutputError(f"output folder exists and --no-overwrite was given: {target}", field="output")
    if target.exists() and not target.is_dir():
        raise OutputError(f"output path exists and is not a folder: {target}", field="output")
    try:
        resolved, cwd = target.resolve(), Path.cwd().resolve()
    except OSError as e:
        raise OutputError(f"cannot resolve the output folder {target}: {e}", field="output") from e
    if resolved == resolved.parent or resolved == cwd or resolved in cwd.parents:
        raise OutputError(f"refusing to replace {target}: it is the working folder or one of its parents; "
                          "give a dedicated output folder with -o", field="output")
    if target.is_dir():
        try:
            entries = [p.name for p in target.iterdir()]
        except OSError as e:
            raise OutputError(f"cannot read the output folder {target}: {e}", field="output") from e
        if entries and not any(m in entries for m in OUTPUT_MARKERS):
            raise OutputError(f"refusing to replace {target}: it exists, is not empty and holds no gcss output "
                              f"({', '.join(OUTPUT_MARKERS)}); give another folder with -o or remove it",
                              field="output")
        try:
            foreign = files_not_written_by_gcss(target)
        except OSError as e:
            raise OutputError(f"cannot read the output folder {target}: {e}", field="output") from e
        if foreign:
            shown = ", ".join(foreign[:10]) + (f" and {len(foreign) - 10} more" if len(foreign) > 10 else "")
            raise OutputError(f"refusing to replace {target}: it holds files gcss did not write ({shown}), which a "
                              "rerun would delete; move them out or give another folder with -o", field="output")
    _check_writable(target)


def _check_writable(target: Path) -> None:
    """`OutputError` unless a folder can be created next to `target` (where the outputs are
    staged), tried for real (permissions, a read-only mount, a file in the way) and undone."""
    parent = target.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent  # the folders that are missing would be created in it
    try:
        probe = tempfile.mkdtemp(prefix=f".{target.name}.probe-{os.getpid()}-", dir=parent)
        os.rmdir(probe)
    except OSError as e:
        raise OutputError(f"cannot write the output folder {target}: {e.strerror or e} in {parent}; give a "
                          "writable folder with -o", field="output") from e


@contextmanager
def staged_folder(target: Path, overwrite: bool = True):
    """Yield a temporary sibling folder; on success it replaces `target` whole.

    On any exception (or Ctrl-C, SIGTERM) the temporary folder is removed and `target` is
    left untouched; the swap itself cannot be interrupted half-way. The folder gets the mode
    of a plain `mkdir` (the user's umask).
    """
    target = Path(target)
    check_target(target, overwrite)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        remove_abandoned_staging(target)
        # the pid in the name tells a later run whether a process still owns the folder
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-{os.getpid()}-", dir=target.parent))
        host.follow_umask(tmp, folder=True)  # mkdtemp's 0700 would make the outputs private once renamed
    except OSError as e:
        raise OutputError(f"cannot create the output folder {target}: {e}", field="output") from e
    try:
        yield tmp
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot write the outputs into {target}: {e}; nothing was replaced",
                          field="output") from e
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    try:
        with host.interrupts_deferred():
            if target.exists():
                old = target.parent / f".{target.name}.old-{os.getpid()}"
                shutil.rmtree(old, ignore_errors=True)
                os.rename(target, old)
            try:
                os.rename(tmp, target)
            except OSError:
                if old is not None:
                    os.rename(old, target)  # put the earlier result back
                    old = None
                raise
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot move the outputs into {target}: {e}; the earlier folder was kept",
                          field="output") from e
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


def remove_abandoned_staging(target: Path) -> list[Path]:
    """Remove the staging folders `.NAME.tmp-PID-*` (and `.NAME.old-PID`) next to `target`
    that a killed run left behind, i.e. whose process no longer runs; return them.

    A `.NAME.old-PID` is the earlier result moved aside during the swap: it is kept when
    `target` is missing, as it may then be the only copy."""
    target = Path(target)
    staging = re.compile(re.escape(f".{target.name}.") + r"(tmp|old)-(\d+)(-.*)?")
    removed = []
    try:
        siblings = list(target.parent.iterdir())
    except OSError:
        return removed
    for p in siblings:
        m = staging.fullmatch(p.name)
        if m is None or not p.is_dir() or _alive(int(m.group(2))):
            continue
        if m.group(1) == "old" and not target.exists():
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed


def write_core(run, folder: Path) -> dict:
    """task.yaml, joints.csv, stiffness.csv, result.npz (report.json comes last)."""
    res, ev = run.resolved, run.verification.evaluation
    task_dict = task_as_run(run)
    bounds = res.kj_bounds
    chosen = ("" if bounds is None or res.scheduled else
              "# stiffness.joint was chosen by the initial-stiffness stage (Eq. 13) within the task's joint_bounds "
              + json.dumps(bounds.tolist()) + " N·m/rad.\n")
    (folder / "task.yaml").write_text(
        "# The task as run by gcss, defaults filled in. `gcss optimize` on this file reproduces the result.\n"
        + chosen + yaml.safe_dump(task_dict, sort_keys=False), encoding="utf-8")
    t = res.path.t[:, None]
    (folder / "joints.csv").write_text(_csv_text(["t", *res.arm.joint_names], np.hstack([t, run.optimized.q])),
                                       encoding="utf-8")
    rows = np.hstack([t, ev.axis_error_deg[:, None], ev.theta_deg[:, None], ev.beta[:, None],
                      ev.lambda_max[:, None], ev.lambda_min[:, None], ev.major_axis, res.desired_world, run.kj_path])
    (folder / "stiffness.csv").write_text(_csv_text(stiffness_header(res.arm.joint_names), rows), encoding="utf-8")
    if getattr(run, "controller", None) is not None:
        from gcss_cli.control.controller import csv_header, csv_rows

        header = csv_header(res.arm.joint_names, active=run.controller.active is not None)
        (folder / "controller.csv").write_text(_csv_text(header, csv_rows(run.controller)), encoding="utf-8")
    if getattr(run, "active", None) is not None:
        (folder / "active_stiffness.csv").write_text(_csv_text(ACTIVE_HEADER, active_csv_rows(run)), encoding="utf-8")
    np.savez(folder / "result.npz", **result_arrays(run))
    return task_dict


def _mesh_warning(lookup) -> str:
    shown = ", ".join(lookup.missing[:3]) + (f" and {len(lookup.missing) - 3} more" if len(lookup.missing) > 3 else "")
    return (f"{len(lookup.missing)} of the robot's {lookup.found + len(lookup.missing)} visual meshes were not "
            f"found ({shown}): the recording shows the robot without them. Give the folder that holds their "
            "package in robot.package_dirs (or ROS_PACKAGE_PATH)")


def write_run(run, folder: Path, *, overwrite: bool = True, plots: bool = True, recording: bool = True,
              t_start: float | None = None, quiet: bool = False, warn=None, writers=None) -> Path:
    """Write every output of a `pipeline.Run` into `folder`, which is replaced whole only
    when complete. `t_start` (perf_counter) makes timings_s.total include the caller's
    time before the run (imports, the schema check). The PNGs and the recording are written
    side by side in worker processes (`writers.Writers`; pass ones started before the solve
    so that their imports overlap it). `quiet` silences Rerun's own messages; `warn(text)`
    gets our warnings (missing meshes; default `warnings.warn`), which report.json also
    lists under `recording`. Returns the folder."""
    import time
    import warnings

    from gcss_cli.output.writers import Writers

    t0 = time.perf_counter()
    own = writers is None
    writers = Writers(plots=plots, recording=recording, quiet=quiet) if own else writers
    ok = False
    try:
        with staged_folder(folder, overwrite=overwrite) as tmp, writers.stopped_on_error():
            arrays = result_arrays(run)
            jobs = []
            if plots:
                jobs.append(writers.plots(arrays, tmp / "plots"))
            lookup = None
            if recording:
                from gcss_cli.model.robots import find_meshes

                jobs.append(writers.recording(arrays, tmp / "recording.rrd",
                                              [c.as_dict() for c in run.verification.checks]))
                lookup = find_meshes(Path(str(arrays["urdf"])), [str(d) for d in arrays["package_dirs"]])
                if lookup.missing:
                    (warn or (lambda text: warnings.warn(text, stacklevel=3)))(_mesh_warning(lookup))
            task_dict = write_core(run, tmp)
            for job in jobs:
                job.result()
            run.timings_s["write"] = time.perf_counter() - t0
            if t_start is not None:
                run.timings_s["total"] = time.perf_counter() - t_start
            rep = report_dict(run, task_dict)
            if lookup is not None:
                rep["recording"] = {"meshes_found": lookup.found, "meshes_missing": lookup.missing}
            write_json(tmp / "report.json", rep)
        ok = True
    finally:
        if own:
            writers.close(abort=not ok)
    return Path(folder)


def write_json(path: Path, data: dict) -> None:
    """Write JSON atomically (temp file + rename in the same folder); the temp file goes
    whatever fails."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_joints_csv(path: Path, joint_names: list[str], n_waypoints: int) -> tuple[np.ndarray, np.ndarray]:
    """joints.csv → (t (N,), q (N,n)); `OutputError` naming the line (from 1, the header is
    line 1), its waypoint (from 0) and the column on any defect."""
    if not path.exists():
        raise OutputError("file not found", file=path)
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError) as e:
        raise OutputError(f"cannot read: {e}", file=path) from e
    if not rows or not any(c.strip() for c in rows[0]):
        raise OutputError("empty file; expected a header t,<joint names>", file=path)
    header = [h.strip() for h in rows[0]]
    expected = ["t", *joint_names]
    if header != expected:
        raise OutputError(f"header is {','.join(header)}; expected {','.join(expected)}", file=path, field="header")
    data = []
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(expected):
            raise OutputError(f"line {r} (waypoint {r - 2}) has {len(row)} columns, expected {len(expected)} "
                              "(truncated?)", file=path)
        try:
            vals = [float(c) for c in row]
        except ValueError:
            raise OutputError(f"line {r} (waypoint {r - 2}): not a number", file=path) from None
        bad = [expected[k] for k, v in enumerate(vals) if not np.isfinite(v)]
        if bad:
            raise OutputError(f"line {r} (waypoint {r - 2}), column '{bad[0]}': not finite", file=path)
        data.append(vals)
    if len(data) != n_waypoints:
        raise OutputError(f"has {len(data)} waypoint lines; the task has {n_waypoints} waypoints (truncated?)",
                          file=path)
    a = np.array(data)
    return a[:, 0], a[:, 1:]


def read_stiffness_csv(path: Path) -> np.ndarray | None:
    """stiffness.csv as an array, or None when absent; `OutputError` naming the line when malformed."""
    if not path.exists():
        return None
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise OutputError(f"cannot read: {e}", file=path) from e
    if not rows or not any(c.strip() for c in rows[0]):
        raise OutputError(f"empty file; expected the header {','.join(STIFFNESS_HEADER)}", file=path)
    header = [h.strip() for h in rows[0]]
    if header[:len(STIFFNESS_HEADER)] != STIFFNESS_HEADER or not all(h.startswith(KJ_COLUMN)
                                                                     for h in header[len(STIFFNESS_HEADER):]):
        raise OutputError(f"header is {','.join(header)}; expected {','.join(STIFFNESS_HEADER)},"
                          f"{KJ_COLUMN}<joint>,...", file=path, field="header")
    data = []
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise OutputError(f"line {r} (waypoint {r - 2}) has {len(row)} columns, expected "
                              f"{len(header)} (truncated?)", file=path)
        try:
            data.append([float(c) for c in row])
        except ValueError:
            raise OutputError(f"line {r} (waypoint {r - 2}): not a number", file=path) from None
    return np.array(data, dtype=float).reshape(-1, len(header))


def read_result_npz(path: Path) -> dict[str, np.ndarray] | None:
    """result.npz as arrays, or None when absent; `OutputError` when it cannot be read."""
    if not path.exists():
        return None
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        raise OutputError(f"cannot read (truncated or not an .npz file?): {e}", file=path) from e


def load_result(folder: Path, required: tuple[str, ...]) -> dict[str, np.ndarray]:
    """DIR/result.npz for a command that needs it: `OutputError` naming the folder or file
    when the folder or file is missing, unreadable, or lacks one of `required`."""
    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError("output folder not found (run `gcss optimize` first)", file=folder)
    path = folder / "result.npz"
    arrays = read_result_npz(path)
    if arrays is None:
        raise OutputError("file not found (run `gcss optimize` first)", file=path)
    missing = [k for k in required if k not in arrays]
    if missing:
        raise OutputError(f"missing arrays {', '.join(missing)} (written by another gcss version?)", file=path)
    return arrays


def read_report_json(path: Path) -> tuple[dict, str]:
    """An existing report.json and '' — or ({}, the reason) when it is absent or unreadable."""
    if not path.exists():
        return {}, ""
    try:
        rep = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        return {}, str(e)
    if not isinstance(rep, dict):
        return {}, "not a JSON object"
    return rep, ""


def write_verification(path: Path, fv) -> None:
    """Update report.json with the checks and metrics of `gcss verify`, keeping the rest;
    `OutputError` (exit 2) when it is read-only or cannot be written."""
    rep = dict(fv.report)
    rep["checks"] = [c.as_dict() for c in fv.verification.checks]
    rep["passed"] = fv.verification.passed
    rep.setdefault("metrics", {})["verified"] = metrics(fv.verification.evaluation, fv.q)
    rep.setdefault("timings_s", {})["verify"] = fv.time_s
    # a report.json that no one may write was made read-only on purpose: it is not replaced
    if path.exists() and not (path.stat().st_mode & 0o222 and os.access(path, os.W_OK)):
        raise OutputError("read-only, so the checks were not recorded in it (make it writable to record them)",
                          file=path)
    try:
        write_json(path, rep)
    except OSError as e:
        raise OutputError(f"cannot write: {e.strerror or e}; the checks were not recorded", file=path) from e
