"""Benchmark: gcss's solver against a straightforward scipy version, same task, same run.

The yardstick (kept here, not in the package) is the plain version of the method:
smooth surrogate objective, finite-difference objective gradient, analytic constraint
Jacobian, warm-started scipy SLSQP per waypoint. Prints ms per waypoint, iterations
and the axis error reached, for the examples (feasible: the sweep alone meets the axis)
and for hard tasks, where the `global` strategy (the default: sweep, global search,
whole-path problem) is set against the `greedy` one (the sweep alone) and the
per-waypoint bound of the diagnose stage (each waypoint alone). Run with `make bench`
(`python bench/bench.py [N ...]`, default N = 100 1000 for the examples); no test asserts
a time. `python bench/bench.py --sweep-ratio [N [REPEATS]]` (default 1000 3) times the
optimise stage against the yardstick alone, side by side, several times in one run.
"""

from __future__ import annotations

import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from method_runs import hard_rows, run_method, task_file, with_solver  # bench/ is the script's folder
from scipy.optimize import minimize

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.evaluate import evaluate
from gcss_cli.core.sweep import problem_at, waypoint_bounds
from gcss_cli.model.ellipse import surrogate_and_gradient


def value_only(prob, q):
    """The surrogate alone (no gradient work), as a straightforward FD version evaluates it."""
    return surrogate_and_gradient(prob.js(q), None, prob.kj, prob.desired, prob.mode, prob.alpha)[0]


def yardstick(res, kj, q_start):
    """Straightforward per-waypoint SLSQP with a finite-difference objective gradient."""
    q = np.zeros((res.path.n, res.arm.n))
    its = []
    q_prev = None
    for i in range(res.path.n):
        prob = problem_at(res, i, kj)
        lo, hi = waypoint_bounds(res, i, q_prev)
        x0 = np.clip(q_start if q_prev is None else q_prev, lo, hi)
        r = minimize(lambda x, p=prob: value_only(p, x), x0, method="SLSQP", bounds=list(zip(lo, hi)),
                     constraints=[{"type": "eq", "fun": prob.constraint, "jac": prob.constraint_jac}],
                     options={"ftol": 1e-10, "maxiter": 200})
        q[i] = q_prev = np.clip(r.x, lo, hi)
        its.append(r.nit)
    return q, np.array(its)


def run_case(label, path, rows):
    _, _, res = load_and_resolve(path)
    base = track(res)
    kj = res.kj
    t0 = time.perf_counter()
    qy, its_y = yardstick(res, kj, base.q[0])
    t_y = time.perf_counter() - t0
    ey = evaluate(res, qy, kj).axis_error_deg
    for method, strategy in (("gn-sqp", "global"), ("gn-sqp", "greedy"), ("slsqp", "greedy")):
        r = run_method(res, kj, base.q, method=method, strategy=strategy)
        its = r.opt.iterations.mean() if r.opt.chosen == "sweep" else float("nan")  # the sweep's, see strategy_case
        rows.append((label, f"gcss {method}/{strategy}", r.ms_per_waypoint, its,
                     r.axis_error_deg.max(), r.axis_error_deg.mean(), t_y / r.seconds))
    rows.append((label, "yardstick FD-SLSQP", 1e3 * t_y / res.path.n, its_y.mean(), ey.max(), ey.mean(), 1.0))


def yardstick_eq13(res, q_base):
    """Straightforward Eq. 13: Kj and q at first/middle/last together, FD gradient, one start."""
    from gcss_cli.core.initial_stiffness import eq13_objective, eq13_waypoints

    idx = eq13_waypoints(res.path.n, 3)
    n = res.arm.n
    probs = [problem_at(res, int(i), np.ones(n)) for i in idx]

    def split(x):
        return np.exp(x[:n]), x[n:].reshape(len(idx), n)

    def fun(x):
        kj, qs = split(x)
        total = 0.0
        for j, pr in enumerate(probs):
            pr.kj = kj
            total += value_only(pr, qs[j])
        return total

    def cons(x):
        return np.concatenate([pr.constraint(split(x)[1][j]) for j, pr in enumerate(probs)])

    logb = np.log(res.kj_bounds)
    lo = np.concatenate([logb[:, 0], np.tile(res.arm.lower, len(idx))])
    hi = np.concatenate([logb[:, 1], np.tile(res.arm.upper, len(idx))])
    x0 = np.concatenate([logb.mean(axis=1), q_base[idx].ravel()])
    r = minimize(fun, x0, method="SLSQP", bounds=list(zip(lo, hi)), constraints=[{"type": "eq", "fun": cons}],
                 options={"maxiter": 200, "ftol": 1e-10})
    kj, qs = split(np.clip(r.x, lo, hi))
    return kj, eq13_objective(res, idx, qs, kj)


def initial_stiffness_case(label, path, rows):
    from gcss_cli.core.initial_stiffness import choose_stiffness

    _, _, res = load_and_resolve(path)
    base = track(res)
    t0 = time.perf_counter()
    _, f_y = yardstick_eq13(res, base.q)
    t_y = time.perf_counter() - t0
    for method in ("gn-sqp", "slsqp"):
        t0 = time.perf_counter()
        ini = choose_stiffness(with_solver(res, method=method), base.q)
        t = time.perf_counter() - t0
        rows.append((label, f"gcss initial stiffness ({method})", 1e3 * t, float("nan"), ini.objective,
                     float("nan"), t_y / t, float("nan")))
    rows.append((label, "yardstick Eq. 13 (FD, one start)", 1e3 * t_y, float("nan"), f_y, float("nan"), 1.0,
                 float("nan")))


def strategy_case(label, path, rows):
    """A hard task: time and axis error of the greedy and the global strategy (gn-sqp
    throughout; the global row names the stage whose trajectory is the result), and the
    per-waypoint bound (each waypoint alone, multi-start) that the diagnose stage reports
    next to them, with the diagnose stage's own time."""
    from gcss_cli.core.initial_stiffness import task_kj
    from gcss_cli.diagnose.diagnosis import diagnose

    _, _, res = load_and_resolve(path)
    base = track(res)
    kj = task_kj(res, base.q)  # bounds: Eq. 13 first
    for strategy in ("greedy", "global"):
        r = run_method(res, kj, base.q, strategy=strategy)
        name = f"strategy {strategy}" + (f" (result: {r.opt.chosen})" if strategy == "global" else "")
        # the per-waypoint iterations are the sweep's: the result's only when the sweep is the result
        its = r.opt.iterations.mean() if r.opt.chosen == "sweep" else float("nan")
        rows.append((label, name, r.ms_per_waypoint, its, r.axis_error_deg.max(),
                     r.axis_error_deg.mean(), float("nan"), r.largest_step))
    t0 = time.perf_counter()
    bound = diagnose(res, kj, r.opt, r.axis_error_deg, base.q).bound_deg
    t = time.perf_counter() - t0
    rows.append((label, "per-waypoint bound (diagnose stage)", 1e3 * t / res.path.n, float("nan"), bound.max(),
                 bound.mean(), float("nan"), float("nan")))


def main(sizes=(100, 1000)):
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for n in sizes:
            run_case(f"planar bolt xy, N={n}", task_file(tmp, "bolt_pulling", n), rows)
            run_case(f"3-D xyz, N={n}", task_file(tmp, "insertion_3d", n, **{
                "stiffness.joint": [1200.0, 1200.0, 20.0, 259.0, 134.5, 20.0, 30.8]}), rows)
        bounds = {"stiffness.joint_bounds": [20.0, 1200.0]}
        initial_stiffness_case("Eq. 13, bolt path, bounds 20..1200 (paper Sec. 2.3), N=100",
                               task_file(tmp, "bolt_pulling", 100, **bounds), rows)
        initial_stiffness_case("Eq. 13, cutting perpendicular, N=100", task_file(tmp, "cutting_perpendicular", 100),
                               rows)
        initial_stiffness_case("Eq. 13, 3-D insertion, N=100", task_file(tmp, "insertion_3d", 100), rows)
        for label, path in hard_rows(tmp):
            strategy_case(label, path, rows)
    print(f"machine: {platform.machine()}, {platform.processor() or platform.system()}, Python {sys.version.split()[0]}")
    print("Eq. 13 rows: the time column is the stage's total [ms] and the error column the Eq. 13 objective.")
    print("| task | solver | ms/waypoint | iterations/waypoint | axis error max [deg] | mean [deg] | speed-up vs yardstick / joint step |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        speed = (f"{r[6]:.2f}×" if np.isfinite(r[6]) else
                 f"largest joint step {r[7]:.3g} × its bound" if np.isfinite(r[7]) else "")
        cells = [f"{v:{fmt}}" if np.isfinite(v) else "" for v, fmt in zip(r[2:6], (".3f", ".2f", ".3g", ".3g"))]
        print(f"| {r[0]} | {r[1]} | " + " | ".join(cells) + f" | {speed} |")

def sweep_ratio(n: int = 1000, repeats: int = 3) -> None:
    """The optimise stage (the default strategy; on this feasible task the sweep is the result)
    against the yardstick on the bolt path with n waypoints, side by side `repeats` times in
    this run: each time, ms per waypoint of both, their ratio and the largest axis error of
    each; then the median ratio and its spread."""
    with tempfile.TemporaryDirectory() as tmp:
        _, _, res = load_and_resolve(task_file(Path(tmp), "bolt_pulling", n))
    base = track(res)
    print(f"planar bolt xy, N={n}: the optimise stage against the yardstick FD-SLSQP, side by side")
    print("| run | yardstick ms/waypoint | gcss ms/waypoint | speed-up | speed-up in CPU time | "
          "axis error max, yardstick / gcss [deg] |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: |")
    ratios, cpu_ratios = [], []
    for k in range(1, repeats + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        qy, _ = yardstick(res, res.kj, base.q[0])
        t_y, c_y = time.perf_counter() - t0, time.process_time() - c0
        r = run_method(res, res.kj, base.q)
        ratios.append(t_y / r.seconds)
        cpu_ratios.append(c_y / r.cpu_seconds)
        print(f"| {k} | {1e3 * t_y / n:.3f} | {r.ms_per_waypoint:.3f} | {ratios[-1]:.2f}× | {cpu_ratios[-1]:.2f}× | "
              f"{evaluate(res, qy, res.kj).axis_error_deg.max():.3g} / {r.axis_error_deg.max():.3g} |")
    for name, v in (("speed-up", ratios), ("in CPU time", cpu_ratios)):
        print(f"{name}: median {np.median(v):.2f}×, spread {min(v):.2f}–{max(v):.2f}× over {repeats} runs")


def yardstick_process(path: Path) -> None:
    """The straightforward version as a whole process: resolve, baseline start, FD-SLSQP loop."""
    _, _, res = load_and_resolve(path)
    base = track(res)
    yardstick(res, res.kj, base.q[0])


def whole_processes(n: int = 1000) -> None:
    """Wall time of `gcss optimize` (imports, recording and plots included) against the
    yardstick's whole process (its imports and its solve loop, no outputs)."""
    import subprocess

    with tempfile.TemporaryDirectory() as tmp:
        path = task_file(Path(tmp), "bolt_pulling", n)
        gcss = [str(Path(sys.executable).with_name("gcss")), "optimize", str(path), "-o", str(Path(tmp) / "out"), "-q"]
        yard = [sys.executable, __file__, "--yardstick-process", str(path)]
        times = {}
        for name, cmd in (("gcss optimize (all outputs)", gcss), ("yardstick process", yard)):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=False, capture_output=True)
            times[name] = time.perf_counter() - t0
    print(f"\nwhole process, planar bolt N={n}: " + ", ".join(f"{k} {v:.2f} s" for k, v in times.items()))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--yardstick-process"]:
        yardstick_process(Path(sys.argv[2]))
    elif sys.argv[1:2] == ["--sweep-ratio"]:
        sweep_ratio(*(int(a) for a in sys.argv[2:4]))
    else:
        main(tuple(int(a) for a in sys.argv[1:]) or (100, 1000))
        whole_processes()
