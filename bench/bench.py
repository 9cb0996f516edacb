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
    for k, v in changes.items():
        sec, key = k.split(".")
        data[sec][key] = v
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


def main(sizes=(100, 1000)):
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for n in sizes:
            run_case(f"planar bolt xy, N={n}", task_file(tmp, "bolt_pulling", n), rows)
            run_case(f"3-D xyz, N={n}", task_file(tmp, "insertion_3d", n, **{
                "stiffness.joint": [1200.0, 1200.0, 20.0, 259.0, 134.5, 20.0, 30.8]}), rows)
    print(f"machine: {platform.machine()}, {platform.processor() or platform.system()}, Python {sys.version.split()[0]}")
    print("| task | solver | ms/waypoint | iterations/waypoint | axis error max [deg] | mean [deg] | speed-up vs yardstick |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.3f} | {r[3]:.2f} | {r[4]:.3g} | {r[5]:.3g} | {r[6]:.1f}× |")


if __name__ == "__main__":
    main(tuple(int(a) for a in sys.argv[1:]) or (100, 1000))
