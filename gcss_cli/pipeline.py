"""The thin pipeline: resolve → baseline → initial stiffness → optimise → verify."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .baseline import Baseline, track
from .errors import GcssError
from .evaluate import Evaluation, evaluate
from .initial_stiffness import InitialStiffness, choose_stiffness
from .diagnose import Diagnosis, diagnose
from .method import optimize
from .optimize import Optimized
from .preflight import load_task, task_from_dict
from .resolve import Resolved, resolve, with_file
from .task import Task
from .verify import Verification, verify


@dataclass
class Run:
    """Every stage's typed result, and the seconds each took."""

    task: Task
    resolved: Resolved
    baseline: Baseline
    baseline_eval: Evaluation
    initial: InitialStiffness | None
    kj: np.ndarray
    optimized: Optimized
    verification: Verification
    diagnosis: Diagnosis | None = None  # when the axis check fails: why, and what would help
    timings_s: dict[str, float] = field(default_factory=dict)
    controller: object = None  # controller.ControllerResult when the task has a `controller:` section

    @property
    def passed(self) -> bool:
        """Every check of verify passed."""
        return self.verification.passed

    @property
    def t(self) -> np.ndarray:
        """(N,) waypoint times [s] (0 when the path is untimed)."""
        return self.resolved.path.t

    @property
    def q(self) -> np.ndarray:
        """(N, n) optimised joint configurations [rad]."""
        return self.optimized.q

    @property
    def joint_names(self) -> list[str]:
        return list(self.resolved.arm.joint_names)

    @property
    def axis_error_deg(self) -> np.ndarray:
        """(N,) axis error of the optimised trajectory [deg], recomputed by verify."""
        return self.verification.evaluation.axis_error_deg

    @property
    def beta(self) -> np.ndarray:
        """(N,) β = min(λmax/λmin, α) of the optimised trajectory (Eq. 11)."""
        return self.verification.evaluation.beta

    @property
    def bound_jumps(self):
        return self.diagnosis.bound_jumps if self.diagnosis else None

    @property
    def axis_turn(self):
        return self.diagnosis.axis_turn if self.diagnosis else None

    @property
    def corner_room(self):
        return self.diagnosis.corner_room if self.diagnosis else None

    @property
    def exact_branch(self):
        return self.diagnosis.exact_branch if self.diagnosis else None

    @property
    def exact_branch_room(self):
        return self.diagnosis.exact_branch_room if self.diagnosis else None


TaskSource = str | Path | dict | Task


def load_and_resolve(source: TaskSource, base_dir: str | Path | None = None) -> tuple[Task, dict, Resolved]:
    """Load a task (a YAML file's path, a mapping as read from YAML, or a `Task`) and
    resolve it against the robot. Relative paths in a mapping or `Task` (URDF, CSV)
    resolve against `base_dir` (default: the working directory)."""
    if isinstance(source, (str, Path)):
        task_file = Path(source)
        task, raw = load_task(task_file)
    else:
        if isinstance(source, Task):
            task, raw = source, source.model_dump(exclude_none=True)
        else:
            task, raw = task_from_dict(source, "task", base_dir), source
        task_file = Path(base_dir or ".") / f"{task.name or 'task'}.yaml"
    try:
        return task, raw, resolve(task, task_file)
    except GcssError as e:
        raise with_file(e, task_file) from None


def run(source: TaskSource, progress: Callable[[str, int, int], None] | None = None,
        base_dir: str | Path | None = None) -> Run:
    """Run every stage on a task (see `load_and_resolve`). Raises `GcssError` for bad input (exit 2)."""
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    t0 = time.perf_counter()
    task, _, res = load_and_resolve(source, base_dir)
    timings["resolve"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    base = track(res)
    timings["baseline"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    initial = None
    if res.kj is not None:
        kj = res.kj
    else:
        initial = choose_stiffness(res, base.q)
        kj = initial.kj
    timings["initial_stiffness"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    opt = optimize(res, kj, base.q[0], baseline_q=base.q, progress=progress)
    timings["optimize"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    ver = verify(res, opt.q, kj)
    base_eval = evaluate(res, base.q, kj)
    timings["verify"] = time.perf_counter() - t0

    diagnosis = None
    if not all(c.passed for c in ver.checks if c.name == "axis_error_deg"):
        t0 = time.perf_counter()
        if progress:
            progress("diagnose", 0, 1)
        diagnosis = diagnose(res, kj, opt, ver.evaluation.axis_error_deg, base.q)
        timings["diagnose"] = time.perf_counter() - t0
    ctl = None
    if task.controller is not None:  # the controller-rate trajectory and its checks (controller.py)
        from .controller import run_controller

        t0 = time.perf_counter()
        ctl = run_controller(res, task, opt.q, kj)
        ver.checks += ctl.checks
        timings["controller"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all
    return Run(task=task, resolved=res, baseline=base, baseline_eval=base_eval, initial=initial, kj=kj, optimized=opt,
               verification=ver, diagnosis=diagnosis, timings_s=timings, controller=ctl)


def _worst_row(recorded: np.ndarray, ev: Evaluation) -> str:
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
    report: dict = field(default_factory=dict)  # DIR/report.json as found ({} when absent or unreadable)


def verify_folder(folder: Path, task_file: Path | None = None) -> FolderVerification:
    """Recompute from `folder/joints.csv` and the task (default `folder/task.yaml`).

    Raises `OutputError`/`GcssError` when a file is missing or unreadable (exit 2).
    """
    from .errors import OutputError
    from .outputs import OUTPUT_MARKERS, read_joints_csv, read_report_json, read_result_npz, read_stiffness_csv
    from .verify import Check

    t0 = time.perf_counter()
    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError("output folder not found", file=folder)
    task_file = task_file or folder / "task.yaml"
    if not Path(task_file).exists():
        raise OutputError("file not found (pass --task TASK.yaml)", file=task_file)
    task, _, res = load_and_resolve(Path(task_file))
    if res.kj is None:
        raise OutputError("stiffness.joint is missing: verify needs the Kj that was run", file=task_file,
                          field="stiffness.joint")
    t, q = read_joints_csv(folder / "joints.csv", res.arm.joint_names, res.path.n)
    result = read_result_npz(folder / "result.npz")
    ver = verify(res, q, res.kj)
    # an output folder of `gcss optimize` holds these too: a missing one is reported by name
    if any((folder / m).exists() for m in OUTPUT_MARKERS if m != "joints.csv"):
        absent = [f for f in ("task.yaml", "stiffness.csv", "result.npz") if not (folder / f).exists()]
        ver.checks.append(Check("outputs_complete", not absent, float(len(absent)), 0.0,
                                f"missing in {folder}: {', '.join(absent)}" if absent else "all present"))
    if result is not None:
        rq = result.get("q")
        same = rq is not None and rq.shape == q.shape and bool(np.array_equal(rq, q))
        diff = float(np.abs(rq - q).max()) if same is False and rq is not None and rq.shape == q.shape else 0.0
        ver.checks.append(Check("result_npz_matches", same, diff, 0.0,
                                "result.npz q equals joints.csv" if same else
                                "result.npz q differs from joints.csv (one of them was edited or is stale)"))
    if not np.allclose(t, res.path.t, rtol=0, atol=1e-9):
        k = int(np.argmax(np.abs(t - res.path.t)))
        ver.checks.append(Check("times_match_task", False, float(abs(t[k] - res.path.t[k])), 1e-9,
                                f"joints.csv t on line {k + 2} (waypoint {k}) differs from the task's waypoint "
                                "time"))
    recorded = read_stiffness_csv(folder / "stiffness.csv")
    if recorded is not None:
        ev = ver.evaluation
        if recorded.shape != (res.path.n, 12):
            ver.checks.append(Check("stiffness_csv_matches", False, float(recorded.shape[0]), float(res.path.n),
                                    f"stiffness.csv has {recorded.shape[0]} rows; the task has {res.path.n} "
                                    "waypoints (truncated?)"))
        else:
            diff = max(float(np.abs(recorded[:, 1] - ev.axis_error_deg).max()),
                       float(np.abs(recorded[:, 3] - ev.beta).max()))
            ver.checks.append(Check("stiffness_csv_matches", diff <= 1e-6, diff, 1e-6,
                                    "stiffness.csv axis error and β vs. recomputed from joints.csv"
                                    + ("" if diff <= 1e-6 else f" (worst on {_worst_row(recorded, ev)})")))
    if task.controller is not None:
        from .controller import verify_csv

        ver.checks += verify_csv(res, task, q, res.kj, folder / "controller.csv")
    report, problem = read_report_json(folder / "report.json")
    if problem:
        ver.checks.append(Check("report_json_readable", False, 1.0, 0.0,
                                f"report.json was unreadable ({problem}); rewritten with these checks"))
    return FolderVerification(resolved=res, q=q, kj=res.kj, verification=ver, time_s=time.perf_counter() - t0,
                              report=report)
