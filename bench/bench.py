"""Benchmark: gcss's solver against a straightforward scipy version, same task, same run.

The yardstick (kept here, not in the package) is the plain version of the method:
smooth surrogate objective, finite-difference objective gradient, analytic constraint
Jacobian, warm-started scipy SLSQP per waypoint. Prints ms per waypoint, iterations
and the axis error reached. Run with `make bench`; no test asserts a time.
"""

from __future__ import annotations

import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import minimize

from gcss_cli.baseline import track
from gcss_cli.evaluate import evaluate
from gcss_cli.optimize import optimize, problem_at, project_to_pose, waypoint_bounds
from gcss_cli.pipeline import load_and_resolve

ROOT = Path(__file__).resolve().parents[1]


def yardstick(res, kj, q_start):
    """Straightforward per-waypoint SLSQP with a finite-difference objective gradient."""
    q = np.zeros((res.path.n, res.arm.n))
    its = []
    q_prev = None
    for i in range(res.path.n):
        prob = problem_at(res, i, kj)
        lo, hi = waypoint_bounds(res, i, q_prev)
        x0 = np.clip(q_start if q_prev is None else q_prev, lo, hi)
        r = minimize(prob.value, x0, method="SLSQP", bounds=list(zip(lo, hi)),
                     constraints=[{"type": "eq", "fun": prob.constraint, "jac": prob.constraint_jac}],
                     options={"ftol": 1e-10, "maxiter": 200})
        q[i] = q_prev = np.clip(r.x, lo, hi)
        its.append(r.nit)
    return q, np.array(its)


def task_file(folder: Path, base: str, samples: int, **changes) -> Path:
    data = yaml.safe_load((ROOT / "tasks" / f"{base}.yaml").read_text())
    data["trajectory"]["samples"] = samples
    data.pop("simulate", None)
    data.pop("solver", None)
    for k, v in changes.items():
        sec, key = k.split(".")
        data.setdefault(sec, {})[key] = v
        if key == "joint":
            data[sec].pop("joint_bounds", None)
    path = folder / f"{base}_{samples}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def run_case(label, path, rows):
    _, _, res = load_and_resolve(path)
    base = track(res)
    kj = res.kj
    t0 = time.perf_counter()
    qy, its_y = yardstick(res, kj, base.q[0])
    t_y = time.perf_counter() - t0
    ey = evaluate(res, qy, kj).axis_error_deg
    for method, strategy in (("gn-sqp", "tracks"), ("gn-sqp", "greedy"), ("slsqp", "greedy")):
        res.task.solver.method, res.task.solver.strategy = method, strategy
        t0 = time.perf_counter()
        opt = optimize(res, kj, base.q[0])
        t = time.perf_counter() - t0
        e = evaluate(res, opt.q, kj).axis_error_deg
        rows.append((label, f"gcss {method}/{strategy}", 1e3 * t / res.path.n, opt.iterations.mean(), e.max(),
                     e.mean(), t_y / t))
    rows.append((label, "yardstick FD-SLSQP", 1e3 * t_y / res.path.n, its_y.mean(), ey.max(), ey.mean(), 1.0))


def strategy_case(label, path, rows):
    """Issue-5 rows: time and axis error per strategy on a hard task (gn-sqp throughout)."""
    _, _, res = load_and_resolve(path)
    base = track(res)
    kj = res.kj
    for strategy in ("greedy", "tracks", "dp"):
        res.task.solver.strategy = strategy
        t0 = time.perf_counter()
        opt = optimize(res, kj, base.q[0])
        t = time.perf_counter() - t0
        e = evaluate(res, opt.q, kj).axis_error_deg
        steps = np.abs(np.diff(opt.q, axis=0)).max()
        rows.append((label, f"strategy {strategy}", 1e3 * t / res.path.n, opt.iterations.mean(), e.max(), e.mean(),
                     float("nan"), steps))


def main(sizes=(100, 1000)):
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for n in sizes:
            run_case(f"planar bolt xy, N={n}", task_file(tmp, "bolt_pulling", n), rows)
            run_case(f"3-D xyz, N={n}", task_file(tmp, "insertion_3d", n, **{
                "stiffness.joint": [1200.0, 1200.0, 20.0, 259.0, 134.5, 20.0, 30.8]}), rows)
        # hard tasks (issue 5): the velocity bound binds on the UR5 arc; perpendicular with the
        # along Kj on the bolt path is infeasible (the report's bound tells how far)
        strategy_case("UR5 arc, timed, perpendicular, N=60", task_file(tmp, "ur5_wiping", 60, **{
            "stiffness.joint": [684.5, 990.1, 998.8, 853.5, 20.0, 51.5]}), rows)
        strategy_case("bolt path, perpendicular with the along Kj (infeasible), N=100",
                      task_file(tmp, "bolt_pulling", 100, **{"stiffness.mode": "perpendicular"}), rows)
    print(f"machine: {platform.machine()}, {platform.processor() or platform.system()}, Python {sys.version.split()[0]}")
    print("| task | solver | ms/waypoint | iterations/waypoint | axis error max [deg] | mean [deg] | speed-up vs yardstick |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        speed = f"{r[6]:.1f}×" if np.isfinite(r[6]) else f"largest joint step {r[7]:.3g} rad"
        print(f"| {r[0]} | {r[1]} | {r[2]:.3f} | {r[3]:.2f} | {r[4]:.3g} | {r[5]:.3g} | {speed} |")


if __name__ == "__main__":
    main(tuple(int(a) for a in sys.argv[1:]) or (100, 1000))
