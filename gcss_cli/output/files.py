"""The writer of a run's output folder (docs/outputs.md), apart from the math.

A run is written into a temporary sibling folder and renamed into place only when
complete, so an earlier output folder is never half-overwritten (`target`). The readers
are in `readers`, report.json's and task.yaml's contents in `report`; this module
re-exports their public names.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from gcss_cli.output.active import HEADER as ACTIVE_HEADER
from gcss_cli.output.active import csv_rows as active_csv_rows
from gcss_cli.output.active import npz_arrays as active_npz_arrays
from gcss_cli.output.readers import (
    KJ_COLUMN,
    STIFFNESS_HEADER,
    load_result,
    read_joints_csv,
    read_report_json,
    read_result_npz,
    read_stiffness_csv,
    stiffness_header,
)
from gcss_cli.output.report import (
    dependency_versions,
    metrics,
    package_dirs,
    reachable_summary,
    report_dict,
    task_as_run,
    task_hash,
)
from gcss_cli.output.target import (
    OUTPUT_MARKERS,
    PARTIAL,
    WRITTEN_FILES,
    WRITTEN_PLOTS,
    check_target,
    files_not_written_by_gcss,
    remove_abandoned_staging,
    staged_folder,
)

if TYPE_CHECKING:
    from concurrent.futures import Future

    from gcss_cli.api.pipeline import Run
    from gcss_cli.core.setting import Resolved
    from gcss_cli.model.meshes import MeshLookup
    from gcss_cli.output.writers import Writers

__all__ = ["KJ_COLUMN", "OUTPUT_MARKERS", "PARTIAL", "STIFFNESS_HEADER", "WRITTEN_FILES", "WRITTEN_PLOTS",
           "check_target", "dependency_versions", "files_not_written_by_gcss", "load_result", "metrics",
           "package_dirs", "reachable_summary", "read_joints_csv", "read_report_json", "read_result_npz",
           "read_stiffness_csv", "remove_abandoned_staging", "report_dict", "result_arrays", "staged_folder",
           "stiffness_header", "task_arrays", "task_as_run", "task_hash", "write_core", "write_json", "write_run"]


def _csv_text(header: list[str], rows: np.ndarray) -> str:
    """CSV text with the header and every value as its shortest exact repr."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([repr(float(v)) for v in r])  # repr: shortest exact round-trip
    return buf.getvalue()


def task_arrays(res: Resolved) -> dict[str, np.ndarray]:
    """The keys of result.npz that a resolved task fixes before it is solved (the path, the
    arm, the settings): what the writers can prepare from while the task is solved.
    """
    return {
        "t": res.path.t, "joint_names": np.array(res.arm.joint_names),
        "kj_rate": res.kj_rate if res.kj_rate is not None else np.full(res.arm.n, np.nan),
        "position": res.path.position, "quat_xyzw": res.path.quat_xyzw, "tangent": res.path.tangent,
        "desired_axis": res.desired_world,
        "kj_bounds": res.kj_bounds if res.kj_bounds is not None else np.full((res.arm.n, 2), np.nan),
        "lower": res.arm.urdf_limits[0], "upper": res.arm.urdf_limits[1], "velocity_limit": res.arm.velocity_limit,
        "timed": np.array(res.path.timed), "mode": np.array(res.mode), "space": np.array(res.space),
        "alpha": np.array(res.alpha), "max_axis_error_deg": np.array(res.verify.max_axis_error_deg),
        "robot": np.array(res.arm.name), "end_effector": np.array(res.arm.frame_name),
        "urdf": np.array(str(res.arm.urdf_path)),
        **(res.clearance.scene_arrays() if res.clearance is not None else {}),
    }


def result_arrays(run: Run) -> dict[str, np.ndarray]:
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


def _controller_arrays(run: Run) -> dict[str, np.ndarray]:
    """controller_* arrays of result.npz when the run has a controller stage, else none."""
    ctl = getattr(run, "controller", None)
    if ctl is None:
        return {}
    from gcss_cli.control.csvfile import npz_arrays

    return npz_arrays(ctl)


def write_core(run: Run, folder: Path) -> dict[str, Any]:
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
    ctl = getattr(run, "controller", None)
    if ctl is not None:
        from gcss_cli.control.csvfile import csv_header, csv_rows

        header = csv_header(res.arm.joint_names, active=ctl.active is not None)
        (folder / "controller.csv").write_text(_csv_text(header, csv_rows(ctl)), encoding="utf-8")
    if getattr(run, "active", None) is not None:
        (folder / "active_stiffness.csv").write_text(_csv_text(ACTIVE_HEADER, active_csv_rows(run)), encoding="utf-8")
    np.savez(folder / "result.npz", **result_arrays(run))  # type: ignore[arg-type]
    return task_dict


def _mesh_warning(lookup: MeshLookup) -> str:
    """The warning for visual meshes that were not found, with the way to give them."""
    shown = ", ".join(lookup.missing[:3]) + (f" and {len(lookup.missing) - 3} more" if len(lookup.missing) > 3 else "")
    return (f"{len(lookup.missing)} of the robot's {lookup.found + len(lookup.missing)} visual meshes were not "
            f"found ({shown}): the recording shows the robot without them. Give the folder that holds their "
            "package in robot.package_dirs (or ROS_PACKAGE_PATH)")


def write_run(run: Run, folder: Path, *, overwrite: bool = True, plots: bool = True, recording: bool = True,
              t_start: float | None = None, quiet: bool = False, warn: Callable[[str], None] | None = None,
              writers: Writers | None = None) -> Path:
    """Write every output of a `pipeline.Run` into `folder`, which is replaced whole only
    when complete. `t_start` (perf_counter) makes timings_s.total include the caller's
    time before the run (imports, the schema check). The PNGs and the recording are written
    side by side in worker processes (`writers.Writers`; pass ones started before the solve
    so that their imports overlap it). `quiet` silences Rerun's own messages; `warn(text)`
    gets our warnings (missing meshes; default `warnings.warn`), which report.json also
    lists under `recording`. Returns the folder.
    """
    import time
    import warnings

    from gcss_cli.output.writers import Writers

    t0 = time.perf_counter()
    own = writers is None
    if writers is None:
        writers = Writers(plots=plots, recording=recording, quiet=quiet)
    ok = False
    try:
        with staged_folder(folder, overwrite=overwrite) as tmp, writers.stopped_on_error():
            arrays = result_arrays(run)
            jobs: list[Future[Any]] = []
            if plots:
                jobs.append(writers.plots(arrays, tmp / "plots"))
            lookup = None
            if recording:
                from gcss_cli.model.meshes import find_meshes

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


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (temp file + rename in the same folder); the temp file goes
    whatever fails.
    """
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
