"""Compare this checkout with another revision on the same tasks, in one run.

Each task is run as a user runs it — `gcss optimize TASK -o DIR --no-plots
--no-recording` in a fresh process — once with this checkout's package and once with
the revision's (checked out into a temporary git worktree), alternating, so both see the
same machine load. From each run's report.json: mean and largest axis error [deg], pass,
largest joint step over its bound, largest held position error [m], the optimise stage's
milliseconds per waypoint, and the whole command's wall time.

Task sets (`--set`, repeatable): `bench` (the rows of `make bench` with an optimiser to
compare: the hard ones and the examples), `users` (a Kinova circle, a timed UR10 line, a
Panda on a CSV path), `hard` (the random tasks of `make bench-hard`), `feasible` (those of
`bench/feasible_tasks.py`, default and `--pose x,y,z`).

Run: `.venv/bin/python bench/compare.py --against REV|dp [--set bench] [--set users] ...
[--count 20] [--task LABEL]`; `--only-new` skips the revision (this checkout alone).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

# the command line of either layout (gcss_cli.cli.app now, gcss_cli.cli before the layered package)
CLI = ("import sys\ntry:\n    from gcss_cli.cli.app import main\nexcept ModuleNotFoundError:\n"
       "    from gcss_cli.cli import main\nsys.argv[0] = 'gcss'\nmain()")


def _file(path: str) -> dict:
    data = yaml.safe_load((ROOT / path).read_text())
    traj = data["trajectory"]
    if traj.get("type") == "csv":
        traj["file"] = str((ROOT / path).parent / traj["file"])
    return data


def task_set(name: str, count: int) -> list[tuple[str, dict]]:
    from method_runs import example_task

    if name == "bench":
        return [
            ("bolt along (example), N=100", example_task("bolt_pulling")),
            ("3-D insertion (example), N=100", example_task("insertion_3d", 100, **{
                "stiffness.joint": [1200.0, 1200.0, 20.0, 259.0, 134.5, 20.0, 30.8]})),
            ("UR5 arc, timed, perpendicular, N=60", example_task("ur5_wiping", 60, **{
                "stiffness.joint": [684.5, 990.1, 998.8, 853.5, 20.0, 51.5]})),
            ("bolt perpendicular, paper's Kj, timed, N=100", example_task("bolt_pulling", 100, **{
                "stiffness.mode": "perpendicular"})),
            ("bolt perpendicular, paper's Kj, untimed, N=100", example_task("bolt_pulling", 100, **{
                "stiffness.mode": "perpendicular", "trajectory.duration": None})),
            ("Panda tilted arc, timed, perpendicular, N=60", _file("bench/tasks/panda_circle_perpendicular.yaml")),
            ("xArm7 3-D polyline, timed, along, N=60", _file("bench/tasks/xarm7_polyline_3d.yaml")),
            ("Panda polyline, timed, infeasible Kj, N=60", _file("bench/tasks/panda_polyline_infeasible.yaml")),
            ("xArm7 3-D lift, timed, Eq. 13, N=60", _file("bench/tasks/xarm7_lift_3d.yaml")),
            ("Panda polyline, 106° corner, N=60", _file("bench/tasks/panda_polyline_corner.yaml")),
            ("Panda polyline, near-reversal", _file("bench/tasks/panda_polyline_reversal.yaml")),
        ]
    if name == "users":
        return [("Kinova circle, position held, N=80", _file("bench/tasks/kinova_circle.yaml")),
                ("UR10 line, timed, perpendicular, N=60", _file("bench/tasks/ur10_line.yaml")),
                ("Panda CSV path, N=50", _file("bench/tasks/panda_csv.yaml"))]
    if name == "hard":
        from hard_tasks import random_task

        rng = np.random.default_rng(1)
        return [(f"hard {k}", random_task(rng, "panda", "perpendicular", "xy", f"hard{k}")) for k in range(count)]
    if name == "feasible":
        from feasible_tasks import random_task

        out = []
        for pose in (["x", "y", "z", "rx", "ry"], ["x", "y", "z"]):
            rng = np.random.default_rng(5)
            tag = "5 comp" if len(pose) == 5 else "position"
            out += [(f"feasible {tag} {k}", random_task(rng, "panda", "perpendicular", "xy", pose, f"feas{k}", True))
                    for k in range(count)]
        return out
    raise SystemExit(f"unknown set {name}")


def run(tree: Path, task: dict, folder: Path) -> dict:
    """One `gcss optimize` in a fresh process with `tree`'s package; the report and wall time."""
    folder.mkdir(parents=True, exist_ok=True)
    task_path = folder / "task.in.yaml"
    task_path.write_text(yaml.safe_dump(task))
    out = folder / "out"
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", CLI, "optimize", str(task_path), "-o", str(out), "--no-plots",
                        "--no-recording", "-q"], env=env, capture_output=True, text=True, cwd=folder, check=False)
    wall = time.perf_counter() - t0
    if p.returncode not in (0, 1):
        return {"error": (p.stderr or p.stdout).strip().splitlines()[-1:], "wall_s": wall}
    rep = json.loads((out / "report.json").read_text())
    checks = {c["name"]: c for c in rep["checks"]}
    opt = rep["metrics"]["optimized"]
    n = rep["solver"]["waypoints"]
    return {"mean": opt["axis_error_deg"]["mean"], "max": opt["axis_error_deg"]["max"], "passed": rep["passed"],
            "step": checks.get("joint_step_ratio", {}).get("value", float("nan")),
            "pos": checks.get("position_error_m", {}).get("value", float("nan")),
            "baseline_mean": rep["metrics"]["baseline"]["axis_error_deg"]["mean"],
            "opt_ms_wp": 1e3 * rep["timings_s"]["optimize"] / n, "total_s": rep["timings_s"]["total"], "wall_s": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", default=None,
                    help="git revision to compare with; `dp`: the last one with the earlier dp strategy")
    ap.add_argument("--only-new", action="store_true", help="run this checkout alone")
    ap.add_argument("--set", action="append", dest="sets", default=None)
    ap.add_argument("--count", type=int, default=20, help="tasks in the random sets")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    ap.add_argument("--task", action="append", dest="labels", default=None,
                    help="only the task with this label (repeatable)")
    a = ap.parse_args()
    tasks = [t for s in (a.sets or ["bench", "users"]) for t in task_set(s, a.count)
             if a.labels is None or t[0] in a.labels]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old_tree = None
        if a.against and not a.only_new:
            if a.against == "dp":  # the parent of the commit that deleted the dp strategy's module
                gone = subprocess.run(["git", "-C", str(ROOT), "log", "--diff-filter=D", "--format=%H", "-1", "--",
                                       "gcss_cli/trajectory.py"], check=True, capture_output=True, text=True)
                a.against = gone.stdout.strip() + "^"
            old_tree = tmp / "old"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(old_tree), a.against],
                           check=True)
        try:
            for k, (label, task) in enumerate(tasks):
                new = run(ROOT, task, tmp / f"{k}" / "new")
                old = run(old_tree, task, tmp / f"{k}" / "old") if old_tree else None
                rows.append({"task": label, "new": new, "old": old})
                print(_row(rows[-1]), flush=True)
        finally:
            if old_tree is not None:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old_tree)], check=False)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))


HEADER = ("| task | mean new / old [deg] | max new / old [deg] | passed new / old | step/bound new | "
          "optimise ms/waypoint new / old | speed-up | wall new / old [s] |")


def _row(r: dict) -> str:
    n, o = r["new"], r["old"] or {}
    if "error" in n:
        return f"| {r['task']} | error: {n['error']} |"

    def f(d, k, fmt):
        return format(d[k], fmt) if k in d else "–"
    speed = (f"{o['opt_ms_wp'] / n['opt_ms_wp']:.1f}×" if "opt_ms_wp" in o and n["opt_ms_wp"] > 0 else "–")
    return (f"| {r['task']} | {n['mean']:.2f} / {f(o, 'mean', '.2f')} | {n['max']:.3g} / {f(o, 'max', '.3g')} | "
            f"{n['passed']} / {o.get('passed', '–')} | {n['step']:.3f} | {n['opt_ms_wp']:.2f} / "
            f"{f(o, 'opt_ms_wp', '.2f')} | {speed} | {n['wall_s']:.1f} / {f(o, 'wall_s', '.1f')} |")


if __name__ == "__main__":
    print(HEADER)
    print("| --- | ---: | ---: | --- | ---: | ---: | ---: | ---: |")
    main()
