"""The thin pipeline: resolve → baseline → initial stiffness → optimise → verify."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gcss_cli import host
from gcss_cli.api.preflight import load_task, task_from_dict
from gcss_cli.api.resolve import resolve, with_file
from gcss_cli.core.active import (
    ActiveResult,
    ActiveSettings,
    active_stage,
    along,
    checks,
    passive_axis_check,
    with_active_checks,
)
from gcss_cli.core.baseline import Baseline, track
from gcss_cli.core.evaluate import Evaluation, evaluate
from gcss_cli.core.initial_stiffness import InitialStiffness, choose_stiffness
from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import Optimized
from gcss_cli.core.verify import Verification, clearance_check, verify
from gcss_cli.diagnose.certificate import Certificate, certify, refined
from gcss_cli.diagnose.diagnosis import Diagnosis, diagnose
from gcss_cli.diagnose.hints import Hint, failure_hints
from gcss_cli.errors import GcssError
from gcss_cli.strategy.method import optimize
from gcss_cli.strategy.schedule import Scheduled, schedule
from gcss_cli.task.schema import Task

if TYPE_CHECKING:
    from gcss_cli.control.controller import ControllerResult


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
    controller: ControllerResult | None = None  # when the task has a `controller:` section
    schedule: Scheduled | None = None  # the stiffness schedule stage, when the task has `stiffness.schedule`
    active: ActiveResult | None = None  # the active-stiffness stage, when the task has `stiffness.active`
    certificate: Certificate | None = None  # the certificate stage, with `solver.certify` (diagnose/certificate.py)
    hints: list[Hint] = field(default_factory=list)  # what the diagnosis suggests where the axis is missed
    # some waypoint above the axis threshold without an active stiffness (with one, the axis
    # check is the total's: a passive shortfall is not a miss)
    axis_missed: bool = False

    @property
    def kj_path(self) -> np.ndarray:
        """(N, n) joint stiffness at every waypoint [N·m/rad]: the schedule's when it was
        kept, else the constant Kj on every row.
        """
        if self.schedule is not None:
            return self.schedule.kj
        return np.tile(self.kj, (self.resolved.path.n, 1))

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
        """The arm's actuated joints, in the order of q's columns."""
        return list(self.resolved.arm.joint_names)

    @property
    def axis_error_deg(self) -> np.ndarray:
        """(N,) axis error of the optimised trajectory [deg], recomputed by verify."""
        return self.verification.evaluation.axis_error_deg

    @property
    def beta(self) -> np.ndarray:
        """(N,) β = min(λmax/λmin, α) of the optimised trajectory (Eq. 11)."""
        return self.verification.evaluation.beta


TaskSource = str | Path | dict[str, Any] | Task


def load_and_resolve(source: TaskSource, base_dir: str | Path | None = None) -> tuple[Task, dict[str, Any], Resolved]:
    """Load a task (a YAML file's path, a mapping as read from YAML, or a `Task`) and
    resolve it against the robot. Relative paths in a mapping or `Task` (URDF, CSV)
    resolve against `base_dir` (default: the working directory).
    """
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
        res = resolve(task, task_file)  # every problem of the task, the controller's limits too
    except GcssError as e:
        raise with_file(e, task_file) from None
    return task, raw, res


def run(source: TaskSource, progress: Callable[[str, int, int], None] | None = None,
        base_dir: str | Path | None = None, on_resolved: Callable[[Resolved], None] | None = None,
        certify_result: bool = False) -> Run:
    """Run every stage on a task (see `load_and_resolve`). Raises `GcssError` for bad input (exit 2).
    `on_resolved(resolved)` is called once the task is resolved, before any stage computes
    (to start work that needs the task but not its result). `certify_result` runs the
    certificate stage as `solver.certify: true` does. BLAS runs on one thread throughout
    (`host.one_blas_thread`), so the result does not depend on the machine's thread settings.
    """
    with host.one_blas_thread():
        return _run(source, progress, base_dir, on_resolved, certify_result)


def _run(source: TaskSource, progress: Callable[[str, int, int], None] | None,
         base_dir: str | Path | None, on_resolved: Callable[[Resolved], None] | None,
         certify_result: bool) -> Run:
    """`run`'s stages, in their order, inside its BLAS thread limit."""
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    def stage(name: str) -> float:
        if progress:
            progress(name, 0, 1)
        return time.perf_counter()

    t0 = stage("resolve")
    task, _, res = load_and_resolve(source, base_dir)
    timings["resolve"] = time.perf_counter() - t0
    if on_resolved:  # timed: it starts work of the caller's (the CLI starts its output writers)
        t0 = time.perf_counter()
        on_resolved(res)
        timings["on_resolved"] = time.perf_counter() - t0

    t0 = stage("baseline IK")
    base = track(res)
    timings["baseline"] = time.perf_counter() - t0

    t0 = stage("initial stiffness (Eq. 13)") if res.kj is None else time.perf_counter()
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

    cert = None
    if res.solver.certify or certify_result:  # the bound, and its best sampled path as a candidate
        t0 = stage("certificate")
        cert = certify(res, kj, opt.q)
        opt = refined(res, kj, opt, cert)
        timings["certificate"] = time.perf_counter() - t0

    sched = None
    if res.scheduled:  # Kj per waypoint, from the constant-Kj result (strategy/schedule.py)
        t0 = stage("schedule")
        sched, opt = run_schedule_stage(res, kj, opt)
        timings["schedule"] = time.perf_counter() - t0
    kj_used = kj if sched is None else sched.kj

    t0 = stage("verify")
    ver = verify(res, opt.q, kj_used)
    base_eval = evaluate(res, base.q, kj)
    timings["verify"] = time.perf_counter() - t0

    act = None
    if task.stiffness.active is not None:  # the least active stiffness that completes the shape (core/active.py)
        t0 = stage("active stiffness")
        act, ver = run_active(res, task, ver, opt.q, kj_used, base.q, kj)
        timings["active"] = time.perf_counter() - t0

    diagnosis = None
    if not all(c.passed for c in ver.checks if c.name == "axis_error_deg"):
        t0 = stage("diagnose")
        diagnosis = diagnose(res, kj, opt, ver.evaluation.axis_error_deg, base.q)
        timings["diagnose"] = time.perf_counter() - t0
    ctl = None
    if task.controller is not None:  # the controller-rate trajectory and its checks (controller.py)
        t0 = stage("controller")
        ctl, ver = run_controller_stage(res, task, ver, opt.q, kj_used, act)
        timings["controller"] = time.perf_counter() - t0
    # with an active stiffness the axis check is the total's: a passive shortfall is not a miss
    missed = act is None and bool((ver.evaluation.axis_error_deg > res.verify.max_axis_error_deg).any())
    hints = failure_hints(res, task.trajectory, ver.checks, diagnosis, ver.evaluation.axis_error_deg, missed)
    timings["total"] = time.perf_counter() - t_all
    return Run(task=task, resolved=res, baseline=base, baseline_eval=base_eval, initial=initial, kj=kj, optimized=opt,
               verification=ver, diagnosis=diagnosis, timings_s=timings, controller=ctl, schedule=sched, active=act,
               certificate=cert, hints=hints, axis_missed=missed)


def run_schedule_stage(res: Resolved, kj: np.ndarray, opt: Optimized) -> tuple[Scheduled, Optimized]:
    """The stiffness schedule from the constant-Kj result `opt` (Kj [N·m/rad]), and the result
    after it: `opt` with the stage among its stages, and the schedule's trajectory where it is kept.
    """
    sched = schedule(res, kj, opt)
    if sched.kept:
        opt = opt.with_trajectory(sched.q, sched.axis_error_deg, f"{opt.chosen} + schedule", opt.chosen_search)
    return sched, opt.with_stage({"stage": "schedule", "time_s": sched.time_s,
                                  "mean_axis_error_deg": float(sched.axis_error_deg.mean()),
                                  "max_axis_error_deg": float(sched.axis_error_deg.max()), "note": sched.note})


def run_controller_stage(res: Resolved, task: Task, ver: Verification, q: np.ndarray, kj: np.ndarray,
                         act: ActiveResult | None) -> tuple[ControllerResult, Verification]:
    """The controller-rate trajectory of q (N,n) [rad] with kj [N·m/rad], the active stiffness
    at every sample where there is one; and `ver` with its checks, and the clearance between
    the waypoints, after verify's.
    """
    from gcss_cli.control.controller import APPROACH_NOT_CLEAR, run_controller
    from gcss_cli.control.phases import APPROACH
    from gcss_cli.control.targets import sample_active

    ctl = run_controller(res, task, q, kj)
    if act is not None:  # what the controller adds, at every sample
        ctl = replace(ctl, active=sample_active(ctl.samples, act.optimized.k_world))
    checks = [*ver.checks, *ctl.checks]
    if res.clearance is not None:  # between the waypoints too, at every controller sample
        check = clearance_check(res, ctl.samples.q, "controller_clearance_m", "sample")
        if not check.passed and ctl.samples.phase[check.extra["sample"]] == APPROACH:
            check = replace(check, detail=check.detail + "; " + APPROACH_NOT_CLEAR)
        checks.append(check)
    return ctl, replace(ver, checks=checks)


def run_active(res: Resolved, task: Task, ver: Verification, q: np.ndarray, kj: np.ndarray, baseline_q: np.ndarray,
               baseline_kj: np.ndarray) -> tuple[ActiveResult, Verification]:
    """The active-stiffness stage on the optimised q and the baseline IK, and `ver` with the
    stage's checks in place of its `axis_error_deg` (the total's now), after the others.
    """
    assert task.stiffness.active is not None
    settings = ActiveSettings.of(task.stiffness.active)
    act = active_stage(res, q, kj, baseline_q, baseline_kj, settings, passive_axis_check(ver.checks))
    return act, replace(ver, checks=with_active_checks(ver.checks, act.checks))


def verify_trajectory(source: TaskSource, q: np.ndarray, kj: np.ndarray | None = None,
                      base_dir: str | Path | None = None) -> Verification:
    """Recompute every figure of a joint trajectory q (N, n) [rad] on a task (a file, a
    mapping or a `Task`) with joint stiffness kj (n,) [N·m/rad] (default the task's
    `stiffness.joint`), and check the task's `verify` thresholds, the joint limits and the
    step bounds (with `stiffness.active`, on the total stiffness): what `gcss verify` does,
    without files. Raises `GcssError` for bad input.
    """
    from gcss_cli.errors import GcssError

    task, _, res = load_and_resolve(source, base_dir)
    q = np.asarray(q, dtype=float)
    kj = res.kj if kj is None else np.asarray(kj, dtype=float)
    if kj is None:
        raise GcssError("give kj: the task has no stiffness.joint", field="stiffness.joint")
    if q.shape != (res.path.n, res.arm.n):
        raise GcssError(f"q has shape {q.shape}; the task has {res.path.n} waypoints and {res.arm.n} joints "
                        f"({', '.join(res.arm.joint_names)})", field="q")
    if kj.shape != (res.arm.n,):
        raise GcssError(f"kj has {kj.size} values; the arm has {res.arm.n} joints", field="kj")
    ver = verify(res, q, kj)
    if task.stiffness.active is not None:
        settings = ActiveSettings.of(task.stiffness.active)
        act = along(res, q, kj, settings)
        ver = replace(ver, checks=with_active_checks(ver.checks, checks(res, act, settings,
                                                                        passive_axis_check(ver.checks))))
    return ver
