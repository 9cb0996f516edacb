"""`gcss verify DIR`: recompute an output folder from its joints.csv and its task."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.evaluate import Evaluation
from gcss_cli.core.setting import Resolved
from gcss_cli.core.verify import Check, Verification, verify
from gcss_cli.errors import OutputError
from gcss_cli.output.files import write_json
from gcss_cli.output.readers import (
    STIFFNESS_HEADER,
    read_joints_csv,
    read_report_json,
    read_result_npz,
    read_stiffness_csv,
    stiffness_header,
)
from gcss_cli.output.report import metrics
from gcss_cli.output.target import OUTPUT_MARKERS


def _worst_row(recorded: np.ndarray, ev: Evaluation) -> str:
    """The stiffness.csv line (and waypoint) that differs most from the recomputation."""
    d = np.maximum(np.abs(recorded[:, 1] - ev.axis_error_deg), np.abs(recorded[:, 3] - ev.beta))
    k = int(np.argmax(d))
    return f"line {k + 2} (waypoint {k})"  # CSV lines from 1 (the header is line 1), waypoints from 0


@dataclass
class FolderVerification:
    """`gcss verify DIR`: the recomputation from joints.csv and the task."""

    resolved: Resolved
    q: np.ndarray
    kj: np.ndarray
    verification: Verification
    time_s: float
    report: dict[str, Any] = field(default_factory=dict)  # DIR/report.json as found ({} when absent or unreadable)


def verify_folder(folder: Path, task_file: Path | None = None) -> FolderVerification:
    """Recompute from `folder/joints.csv` and the task (default `folder/task.yaml`).

    Raises `OutputError`/`GcssError` when a file is missing or unreadable (exit 2).
    """
    t0 = time.perf_counter()
    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError("output folder not found", file=folder)
    task_file = task_file or folder / "task.yaml"
    if not Path(task_file).exists():
        raise OutputError("file not found (pass --task TASK.yaml)", file=task_file)
    task, _, res = load_and_resolve(Path(task_file))
    t, q = read_joints_csv(folder / "joints.csv", res.arm.joint_names, res.path.n)
    recorded = read_stiffness_csv(folder / "stiffness.csv")
    kj = _kj_as_run(res, recorded, folder, task_file)
    result = read_result_npz(folder / "result.npz")
    ver = verify(res, q, kj)
    k_active = None
    checks = ver.checks + _consistency_checks(ver, folder, res, t, q, kj, recorded, result)
    if task.stiffness.active is not None:
        from gcss_cli.core.active import ActiveSettings
        from gcss_cli.output.active import verify_checks

        checks, k_active = verify_checks(res, ActiveSettings.of(task.stiffness.active), q, kj,
                                         replace(ver, checks=checks), folder / "active_stiffness.csv")
    if task.controller is not None:
        from gcss_cli.control.csvfile import verify_csv

        checks = checks + verify_csv(res, task, q, kj, folder / "controller.csv", k_active)
    report, problem = read_report_json(folder / "report.json")
    if problem:
        checks = checks + [Check("report_json_readable", False, 1.0, 0.0,
                                 f"report.json was unreadable ({problem}); rewritten with these checks")]
    return FolderVerification(resolved=res, q=q, kj=kj, verification=replace(ver, checks=checks),
                              time_s=time.perf_counter() - t0, report=report)


def _kj_as_run(res: Resolved, recorded: np.ndarray | None, folder: Path, task_file: Path) -> np.ndarray:
    """The Kj that was run [N·m/rad]: per waypoint from stiffness.csv for a schedule, else the task's."""
    n_cols = len(stiffness_header(res.arm.joint_names))
    if res.scheduled:  # Kj per waypoint, as run, from stiffness.csv
        if recorded is None or recorded.shape != (res.path.n, n_cols):
            raise OutputError(f"verify needs Kj at every waypoint of the schedule: {res.path.n} rows with the "
                              f"columns {','.join(stiffness_header(res.arm.joint_names)[len(STIFFNESS_HEADER):])}",
                              file=folder / "stiffness.csv")
        return recorded[:, len(STIFFNESS_HEADER):]
    if res.kj is None:
        raise OutputError("stiffness.joint is missing: verify needs the Kj that was run", file=task_file,
                          field="stiffness.joint")
    return res.kj


def _consistency_checks(ver: Verification, folder: Path, res: Resolved, t: np.ndarray, q: np.ndarray,
                        kj: np.ndarray, recorded: np.ndarray | None,
                        result: dict[str, np.ndarray] | None) -> list[Check]:
    """The checks that the folder's files agree: all present, result.npz's q and joints.csv,
    joints.csv's times and the task's, stiffness.csv and the recomputation (of `ver`).
    """
    out: list[Check] = []
    n_cols = len(stiffness_header(res.arm.joint_names))
    # an output folder of `gcss optimize` holds these too: a missing one is reported by name
    if any((folder / m).exists() for m in OUTPUT_MARKERS if m != "joints.csv"):
        absent = [f for f in ("task.yaml", "stiffness.csv", "result.npz") if not (folder / f).exists()]
        out.append(Check("outputs_complete", not absent, float(len(absent)), 0.0,
                         f"missing in {folder}: {', '.join(absent)}" if absent else "all present"))
    if result is not None:
        rq = result.get("q")
        same = rq is not None and rq.shape == q.shape and bool(np.array_equal(rq, q))
        diff = float(np.abs(rq - q).max()) if same is False and rq is not None and rq.shape == q.shape else 0.0
        out.append(Check("result_npz_matches", same, diff, 0.0,
                         "result.npz q equals joints.csv" if same else
                         "result.npz q differs from joints.csv (one of them was edited or is stale)"))
    if not np.allclose(t, res.path.t, rtol=0, atol=1e-9):
        k = int(np.argmax(np.abs(t - res.path.t)))
        out.append(Check("times_match_task", False, float(abs(t[k] - res.path.t[k])), 1e-9,
                         f"joints.csv t on line {k + 2} (waypoint {k}) differs from the task's waypoint "
                         "time"))
    if recorded is not None:
        ev = ver.evaluation
        if recorded.shape != (res.path.n, n_cols):
            out.append(Check("stiffness_csv_matches", False, float(recorded.shape[0]), float(res.path.n),
                             f"stiffness.csv has {recorded.shape[0]} rows of {recorded.shape[1]} columns; "
                             f"the task has {res.path.n} waypoints and {res.arm.n} joints (truncated?)"))
        else:
            diff = max(float(np.abs(recorded[:, 1] - ev.axis_error_deg).max()),
                       float(np.abs(recorded[:, 3] - ev.beta).max()),
                       float(np.abs(recorded[:, len(STIFFNESS_HEADER):] / kj - 1.0).max()))  # the task's Kj (constant), relative
            out.append(Check("stiffness_csv_matches", diff <= 1e-6, diff, 1e-6,
                             "stiffness.csv axis error, β and Kj vs. recomputed from joints.csv and the task"
                             + ("" if diff <= 1e-6 else f" (worst on {_worst_row(recorded, ev)})")))
    return out


def write_verification(path: Path, fv: FolderVerification) -> None:
    """Update report.json with the checks and metrics of `gcss verify`, keeping the rest;
    `OutputError` (exit 2) when it is read-only or cannot be written.
    """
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
