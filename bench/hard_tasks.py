"""Random hard tasks: how close the trajectory method (strategy `global`) gets to the
per-waypoint bound.

Each task is a timed 3-point polyline (gripper down, 5 pose components held, 60
waypoints, 0.15–0.35 m/s so the joint velocity bounds bind) with a random Kj
(log-uniform in 20..1200 N·m/rad), `perpendicular` in `xy` on the Panda by default.
Most such tasks are infeasible: no Kj-independent configuration puts the major axis across
the motion everywhere. Per task: the greedy and the global strategy's mean axis error, the
per-waypoint bound that the diagnose stage reports (multi-start and the global search's
samples: each waypoint alone), the gap, the method's time, the stage whose trajectory is
the result, and whether every step is within the URDF velocity limits. The same seed
gives the same tasks.

Run: `.venv/bin/python bench/hard_tasks.py [--count 20] [--seed 1] [--robot panda]
[--mode perpendicular] [--space xy] [--dense] [--untimed]`.

`--dense` runs the method a second time with the global search's null-space sampling about
3× denser (seeds, samples kept, finer thinning cell). When the two columns agree, the gap
to the bound is not the sampling's: the task's velocity limits and branches leave no
continuous trajectory much closer to it. `--untimed` drops the durations (the same paths
and Kj; steps then only within the jump threshold): what the velocity limits cost.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import yaml
from method_runs import run_method  # bench/ is the script's folder

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.diagnose.diagnosis import diagnose
from gcss_cli.errors import GcssError
from gcss_cli.strategy.global_search import SearchTuning

# about 3× the global search's own sampling
DENSE = SearchTuning(first_seeds=5000, fresh=500, samples=8000, cell=0.15)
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


def dense_global(res, kj, baseline_q) -> np.ndarray:
    """The method's axis error [deg] per waypoint with the global search's sampling DENSE."""
    return run_method(res, kj, baseline_q, sampling=DENSE).axis_error_deg


def diagnosis(res, kj, run, baseline_q):
    """The diagnose stage's findings for the method's result `run` (a `MethodRun`), as the
    pipeline runs it: only when the axis check fails (else None)."""
    if run.axis_error_deg.max() <= res.verify.max_axis_error_deg:
        return None
    return diagnose(res, kj, run.opt, run.axis_error_deg, baseline_q)


def waypoint_bound(res, kj, run, baseline_q):
    """(per-waypoint bound [deg] (N,), the diagnosis or None): the diagnose stage's bound,
    or where the trajectory passes, its own error (it meets the threshold)."""
    d = diagnosis(res, kj, run, baseline_q)
    return (run.axis_error_deg if d is None else d.bound_deg), d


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
    ap.add_argument("--dense", action="store_true", help="also run the method with about 3× denser null-space sampling")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    gaps, within, timings, steps, dense_change, passes = [], 0, [], [], [], 0
    extra = " global, denser sampling [deg] |" if args.dense else ""
    print(f"| task | greedy mean [deg] | global mean [deg] | bound mean [deg] | global − bound [deg] | global [s] | "
          f"result from | largest step / bound |{extra}")
    print("| --- | ---: | ---: | ---: | ---: | ---: | --- | ---: |" + (" ---: |" if args.dense else ""))
    tasks = (random_task(rng, args.robot, args.mode, args.space, f"random-{k}", timed=not args.untimed)
             for k in range(args.count))
    for k, res in resolved_tasks(tasks):
        base = track(res)
        e_greedy = run_method(res, res.kj, base.q, strategy="greedy").axis_error_deg
        r = run_method(res, res.kj, base.q, strategy="global")
        e = r.axis_error_deg
        bound, _ = waypoint_bound(res, res.kj, r, base.q)
        gap = float(e.mean() - bound.mean())
        gaps.append(gap)
        within += gap <= 2.0
        passes += e.max() <= res.verify.max_axis_error_deg
        timings.append(r.seconds)
        steps.append(r.largest_step)
        cell = ""
        if args.dense:
            e_dense = dense_global(res, res.kj, base.q)
            dense_change.append(float(e_dense.mean() - e.mean()))
            cell = f" {e_dense.mean():.2f} |"
        print(f"| {k} | {e_greedy.mean():.2f} | {e.mean():.2f} | {bound.mean():.2f} | {gap:.2f} | {r.seconds:.1f} | "
              f"{r.opt.chosen} | {r.largest_step:.3f} |{cell}", flush=True)
    print(f"\n{len(gaps)} tasks: global within 2° of the bound on {within}, passes on {passes}; mean gap "
          f"{np.mean(gaps):.2f}°, median {np.median(gaps):.2f}°; global {np.mean(timings):.1f} s a task; "
          f"largest step {max(steps):.3f} × its bound")
    if dense_change:
        print(f"denser sampling changes the global mean by {min(dense_change):+.2f}° to {max(dense_change):+.2f}° "
              f"(mean {np.mean(dense_change):+.2f}°)")

if __name__ == "__main__":
    main()
