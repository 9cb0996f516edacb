"""What the bench scripts share: a resolved task with other solver settings, one timed run
of the trajectory method on it, and the task files of `make bench`'s hard rows.

The scripts import this from their own folder (`bench/` is on `sys.path` when a script in
it runs).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from gcss_cli.core.setting import Resolved
from gcss_cli.core.sweep import Optimized, step_ratios
from gcss_cli.core.verify import verify
from gcss_cli.strategy.global_search import SEARCH, SearchTuning
from gcss_cli.strategy.method import optimize

ROOT = Path(__file__).resolve().parents[1]


def with_solver(res: Resolved, **changes) -> Resolved:
    """The same resolved task with some solver settings changed (e.g. strategy="greedy",
    method="slsqp"); `Resolved.solver` is frozen, so this is a copy."""
    return replace(res, solver=res.solver.model_copy(update=changes))


@dataclass
class MethodRun:
    """One run of the trajectory method: its result, the seconds it took, the axis error
    [deg] of its trajectory and whether it passes every check, recomputed by `verify`."""

    opt: Optimized
    seconds: float
    axis_error_deg: np.ndarray  # (N,)
    largest_step: float  # largest joint step over its bound (≤ 1 when executable)
    passed: bool  # every check of verify (axis, pose, steps, limits)
    cpu_seconds: float = float("nan")  # this process's CPU time over the same span as `seconds`

    @property
    def ms_per_waypoint(self) -> float:
        return 1e3 * self.seconds / len(self.axis_error_deg)


def run_method(res: Resolved, kj: np.ndarray, baseline_q: np.ndarray, without: frozenset[str] = frozenset(),
               sampling: SearchTuning = SEARCH, **solver) -> MethodRun:
    """The trajectory method on `res` with joint stiffness kj (n,) [N·m/rad], started as the
    pipeline starts it (from the baseline IK's first configuration, the baseline IK
    trajectory baseline_q (N,n) [rad] as a candidate); `solver` changes solver settings,
    `without` leaves stages out (`candidates.STAGES`), `sampling` tunes the global search."""
    res = with_solver(res, **solver) if solver else res
    t0, c0 = time.perf_counter(), time.process_time()
    opt = optimize(res, kj, baseline_q[0], baseline_q=baseline_q, without=without, sampling=sampling)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    ver = verify(res, opt.q, kj)
    ratios = step_ratios(res, opt.q) if len(opt.q) > 1 else np.zeros(1)
    return MethodRun(opt, seconds, ver.evaluation.axis_error_deg, float(ratios.max()), ver.passed, cpu)


def example_task(base: str, samples: int | None = None, **changes) -> dict:
    """The example `tasks/{base}.yaml` without its simulate: and solver: sections, with
    `samples` waypoints (default the example's) and `changes` ("section.key": value; None
    removes the key; giving `joint` or `joint_bounds` drops the other)."""
    data = yaml.safe_load((ROOT / "tasks" / f"{base}.yaml").read_text())
    if samples is not None:
        data["trajectory"]["samples"] = samples
    data.pop("simulate", None)
    data.pop("solver", None)
    for k, v in changes.items():
        sec, key = k.split(".")
        data.setdefault(sec, {})[key] = v
        if key == "joint":
            data[sec].pop("joint_bounds", None)
        if key == "joint_bounds":
            data[sec].pop("joint", None)
        if v is None:
            data[sec].pop(key)
    return data


def task_file(folder: Path, base: str, samples: int, stem: str | None = None, **changes) -> Path:
    """`example_task(base, samples, **changes)` written to `folder/{stem}.yaml` (default
    `{base}_{samples}`)."""
    path = folder / f"{stem or f'{base}_{samples}'}.yaml"
    path.write_text(yaml.safe_dump(example_task(base, samples, **changes)))
    return path


def hard_rows(folder: Path) -> list[tuple[str, Path]]:
    """(label, task file) of the hard rows: the velocity bound binds, or the Kj leaves no
    configuration on the axis (the diagnose stage's bound tells how far). Task files are
    written into `folder` where they are variants of the examples."""
    return [
        ("UR5 arc, timed, perpendicular, N=60", task_file(folder, "ur5_wiping", 60, "ur5_arc_perpendicular", **{
            "stiffness.joint": [684.5, 990.1, 998.8, 853.5, 20.0, 51.5]})),
        ("bolt path, perpendicular with the along Kj (infeasible), N=100",
         task_file(folder, "bolt_pulling", 100, "bolt_perpendicular", **{"stiffness.mode": "perpendicular"})),
        ("the same, untimed (jump threshold 0.5 rad), N=100",
         task_file(folder, "bolt_pulling", 100, "bolt_perpendicular_untimed",
                   **{"stiffness.mode": "perpendicular", "trajectory.duration": None})),
        ("Panda tilted arc, timed, perpendicular, N=60", ROOT / "bench/tasks/panda_circle_perpendicular.yaml"),
        ("xArm7 3-D polyline, timed, along, N=60", ROOT / "bench/tasks/xarm7_polyline_3d.yaml"),
        ("Panda polyline, timed, perpendicular, infeasible Kj, N=60", ROOT / "bench/tasks/panda_polyline_infeasible.yaml"),
        ("xArm7 3-D lift, timed, along, Kj by Eq. 13, N=60", ROOT / "bench/tasks/xarm7_lift_3d.yaml"),
        ("Panda polyline, 106° corner, timed, perpendicular, position held, N=60",
         ROOT / "bench/tasks/panda_polyline_corner.yaml"),
    ]
