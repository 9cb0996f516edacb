"""Random hard tasks (issue 5): how close `dp` gets to the per-waypoint bound.

Each task is a timed 3-point polyline (gripper down, 5 pose components held, 60
waypoints, 0.15–0.35 m/s so the joint velocity bounds bind) with a random Kj
(log-uniform in 20..1200 N·m/rad), `perpendicular` in `xy` on the Panda by default.
Most such tasks are infeasible: no Kj-independent configuration puts the major axis across
the motion everywhere. Per task: greedy and dp mean axis error, the per-waypoint bound
that dp reports (multi-start, samples and tracks: each waypoint alone), the gap, and
whether every step is within the URDF velocity limits. The same seed gives the same tasks.

Run: `.venv/bin/python bench/hard_tasks.py [--count 20] [--seed 1] [--robot panda]
[--mode perpendicular] [--space xy] [--dense] [--untimed]` (about 10 s a task on 2 cores).

`--dense` runs dp a second time with the null-space sampling about 3× denser (seeds,
samples kept, finer thinning cell; about 6× slower). When the two dp columns agree, the
gap to the bound is not the sampling's: the task's velocity limits and branches leave no
continuous trajectory much closer to it. `--untimed` drops the durations (the same paths and
Kj; steps then only within the jump threshold): what the velocity limits cost.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.evaluate import evaluate
from gcss_cli.core.sweep import step_ratios
from gcss_cli.errors import GcssError
from gcss_cli.strategy.method import optimize

DENSE = {"FIRST_SEEDS": 5000, "FRESH": 500, "SAMPLES": 8000, "CELL": 0.15}  # about 3× sampled.py's own
CENTRE = {"panda": [0.45, 0.0, 0.35], "xarm7": [0.3, 0.0, 0.45]}  # m: the middle of the sampled box


def random_task(rng, robot: str, mode: str, space: str, name: str, timed: bool = True) -> dict:
    c = np.array(CENTRE.get(robot, CENTRE["panda"]))
    pts = [c + rng.uniform([-0.12, -0.2, -0.1], [0.12, 0.2, 0.1]) for _ in range(3)]
    length = sum(np.linalg.norm(pts[i + 1] - pts[i]) for i in range(2))
    kj = np.exp(rng.uniform(np.log(20), np.log(1200), 7))
    duration = float(round(length / rng.uniform(0.15, 0.35), 3))  # drawn either way: same tasks untimed
    task = {"name": name, "robot": {"name": robot},
            "trajectory": {"type": "polyline", "points": [[float(round(v, 4)) for v in p] for p in pts],
                           "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60,
                           "duration": duration},
            "constraints": {"pose": ["x", "y", "z", "rx", "ry"]},
            "stiffness": {"mode": mode, "alpha": 5 if space == "xyz" else 10, "space": space,
                          "joint": [float(round(v, 1)) for v in kj]},
            "verify": {"max_axis_error_deg": 1.0}}
    if not timed:
        del task["trajectory"]["duration"]
    return task


def dense_dp(res, q_start) -> np.ndarray:
    """dp's axis error [deg] per waypoint with DENSE sampling constants (restored after)."""
    from gcss_cli import sampled

    saved = {name: getattr(sampled, name) for name in DENSE}
    try:
        for name, value in DENSE.items():
            setattr(sampled, name, value)
        return evaluate(res, optimize(res, res.kj, q_start).q, res.kj).axis_error_deg
    finally:
        for name, value in saved.items():
            setattr(sampled, name, value)


def task_arguments(description: str, count: int, seed: int) -> argparse.ArgumentParser:
    """The options every random-task script takes."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--count", type=int, default=count)
    ap.add_argument("--seed", type=int, default=seed)
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--mode", default="perpendicular", choices=["along", "perpendicular"])
    ap.add_argument("--space", default="xy", choices=["xy", "xz", "yz", "xyz"])
    ap.add_argument("--untimed", action="store_true", help="the same tasks without durations")
    return ap


def resolved_tasks(tasks):
    """(k, Resolved) for each task dict, through a task file as a user would write it; an
    unreachable random path gets a "skipped" row instead."""
    with tempfile.TemporaryDirectory() as tmp:
        for k, task in enumerate(tasks):
            path = Path(tmp) / f"task{k}.yaml"
            path.write_text(yaml.safe_dump(task))
            try:
                _, _, res = load_and_resolve(path)
            except GcssError as e:
                print(f"| {k} | skipped: {str(e).splitlines()[0][:80]} |||||")
                continue
            yield k, res


def main() -> None:
    ap = task_arguments(__doc__.splitlines()[0], count=20, seed=1)
    ap.add_argument("--dense", action="store_true", help="also run dp with about 3× denser null-space sampling")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    gaps, within, timings, steps, dense_change = [], 0, [], [], []
    extra = " dp, denser sampling [deg] |" if args.dense else ""
    print(f"| task | greedy mean [deg] | dp mean [deg] | bound mean [deg] | dp − bound [deg] | dp [s] | largest step / bound |{extra}")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |" + (" ---: |" if args.dense else ""))
    tasks = (random_task(rng, args.robot, args.mode, args.space, f"random-{k}", timed=not args.untimed)
             for k in range(args.count))
    for k, res in resolved_tasks(tasks):
        base = track(res)
        res.task.solver.strategy = "greedy"
        e_greedy = evaluate(res, optimize(res, res.kj, base.q[0]).q, res.kj).axis_error_deg
        res.task.solver.strategy = "dp"
        t0 = time.perf_counter()
        d = optimize(res, res.kj, base.q[0])
        t = time.perf_counter() - t0
        e = evaluate(res, d.q, res.kj).axis_error_deg
        bound = d.bound_deg if d.bound_deg is not None else e  # dp returns early only when the task passes
        gap = float(e.mean() - bound.mean())
        step = float(step_ratios(res, d.q).max())
        gaps.append(gap)
        within += gap <= 2.0
        timings.append(t)
        steps.append(step)
        cell = ""
        if args.dense:
            e_dense = dense_dp(res, base.q[0])
            dense_change.append(float(e_dense.mean() - e.mean()))
            cell = f" {e_dense.mean():.2f} |"
        print(f"| {k} | {e_greedy.mean():.2f} | {e.mean():.2f} | {bound.mean():.2f} | {gap:.2f} | {t:.1f} | {step:.3f} |{cell}",
              flush=True)
    print(f"\n{len(gaps)} tasks: dp within 2° of the bound on {within}; mean gap {np.mean(gaps):.2f}°, "
          f"median {np.median(gaps):.2f}°; dp {np.mean(timings):.1f} s a task; largest step {max(steps):.3f} × its bound")
    if dense_change:
        print(f"denser sampling changes the dp mean by {min(dense_change):+.2f}° to {max(dense_change):+.2f}° "
              f"(mean {np.mean(dense_change):+.2f}°)")


if __name__ == "__main__":
    main()
