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
`bench/feasible_tasks.py`, default and `--pose x,y,z`), `stress` (`bench/stress.py`'s random tasks over
six arms, every held set, space, mode and shape, timed and untimed; `--count`, `--seed`).
A run longer than `--timeout` seconds is recorded as a timeout. Each row also says whether
the run's trajectory keeps this checkout's default scene clearance (`clear`: revisions
without a scene are judged by this checkout's checker).

Run: `.venv/bin/python bench/compare.py --against REV|dp [--set bench] [--set users] ...
[--count 20] [--seed 35] [--timeout 300] [--json ROWS] [--task LABEL]`; `--only-new` skips the
revision (this checkout alone); `--against-rows ROWS` takes the revision's rows from an
earlier run's `--json` file instead of running it (tasks must be identical; with `--against REV`
the revision still runs the tasks those rows do not have; `--against-side new` takes that run's
checkout rows instead); `--no-scene` runs this checkout with the scene off, as revisions before
it ran.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT))  # this checkout's package, not an installed one

# the command line of either layout (gcss_cli.cli.app now, gcss_cli.cli before the layered package)
CLI = ("import sys\ntry:\n    from gcss_cli.cli.app import main\nexcept ModuleNotFoundError:\n"
       "    from gcss_cli.cli import main\nsys.argv[0] = 'gcss'\nmain()")


def _file(path: str) -> dict:
    data = yaml.safe_load((ROOT / path).read_text())
    traj = data["trajectory"]
    if traj.get("type") == "csv":
        traj["file"] = str((ROOT / path).parent / traj["file"])
    return data


def task_set(name: str, count: int, seed: int = 35) -> Iterable[tuple[str, dict]]:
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
    if name == "stress":
        from stress import stress_tasks

        return stress_tasks(count, seed)
    raise SystemExit(f"unknown set {name}")


def run(tree: Path, task: dict, folder: Path, timeout: float, judged: dict | None = None) -> dict:
    """One `gcss optimize` in a fresh process with `tree`'s package; the report and wall
    time, `{"timeout": True}` when it runs longer than `timeout` [s], `{"error": ...}` when
    it exits other than 0 or 1. `clear`: whether its trajectory keeps the clearance of the
    scene of `judged` (default: `task`; a task without `scene` has the default scene),
    judged by this checkout's checker (older revisions have none)."""
    judged = task if judged is None else judged
    folder.mkdir(parents=True, exist_ok=True)
    task_path = folder / "task.in.yaml"
    task_path.write_text(yaml.safe_dump(task))
    out = folder / "out"
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-c", CLI, "optimize", str(task_path), "-o", str(out), "--no-plots",
                            "--no-recording", "-q"], env=env, capture_output=True, text=True, cwd=folder,
                           check=False, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"timeout": True, "wall_s": time.perf_counter() - t0}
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
            "axis_passed": checks.get("axis_error_deg", {}).get("passed"), "clear": _clear(judged, out / "joints.csv"),
            "distinct": _distinct(judged, out / "joints.csv", _kj_path(out, rep["kj"])),
            "opt_ms_wp": 1e3 * rep["timings_s"]["optimize"] / n, "total_s": rep["timings_s"]["total"], "wall_s": wall}


# the task file's section that turns the scene off (`--no-scene`)
SCENE_OFF = {"mounting_plane": False, "self_collision": False}


def _clear(task: dict, joints_csv: Path) -> bool | None:
    """Whether the joints of `joints_csv` keep the clearance of the task's scene (without a
    `scene` section this checkout's default: the plane z = 0 and the arm's own links), or
    None where it cannot be checked."""
    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.core.verify import clearance_check

    try:
        _, _, res = load_and_resolve(task)
        q = np.loadtxt(joints_csv, delimiter=",", skiprows=1, ndmin=2)[:, 1:]
    except Exception:  # noqa: BLE001 - a task this checkout refuses, or no joints.csv: not judged
        return None
    return None if res.clearance is None else bool(clearance_check(res, q).passed)


def _kj_path(out: Path, kj: list[float]) -> np.ndarray:
    """Kj at every waypoint (N,n) from the folder's result.npz (a schedule's), else the constant `kj`
    (an older revision's folder may have no `kj_path`)."""
    try:
        return np.asarray(np.load(out / "result.npz")["kj_path"])
    except (OSError, KeyError):
        return np.asarray(kj)


def _distinct(task: dict, joints_csv: Path, kj: np.ndarray) -> bool | None:
    """Whether the joints of `joints_csv` keep a distinct major axis with Kj `kj` ((n,) or (N,n)) (λ1/λ2 at
    least this checkout's `verify.min_major_ratio` at every waypoint) on a 3-D task along the
    motion, judged by this checkout's verify (older revisions had no such check); None elsewhere."""
    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.core.evaluate import evaluate

    try:
        _, _, res = load_and_resolve(task)
        q = np.loadtxt(joints_csv, delimiter=",", skiprows=1, ndmin=2)[:, 1:]
    except Exception:  # noqa: BLE001 - a task this checkout refuses, or no joints.csv: not judged
        return None
    if res.mode != "along" or len(res.sel) != 3:
        return None
    ratio = evaluate(res, q, kj).major_ratio
    return None if ratio is None else bool(ratio.min() >= res.verify.min_major_ratio)


def _saved_rows(path: Path | None) -> dict[str, dict]:
    """The revision's rows of an earlier `--json` file by task label (with the task they ran)."""
    if path is None:
        return {}
    return {r["task"]: r for r in json.loads(path.read_text())}


def _arguments() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", default=None,
                    help="git revision to compare with; `dp`: the last one with the earlier dp strategy")
    ap.add_argument("--against-rows", type=Path, default=None,
                    help="a --json file of an earlier run: its revision's rows stand for the revision's runs on "
                         "the same tasks (the task must be identical), so only this checkout runs them; with "
                         "--against the revision runs the other tasks")
    ap.add_argument("--against-side", choices=["old", "new"], default="old",
                    help="which runs of --against-rows stand for the revision: its revision's (old) or its "
                         "checkout's (new, e.g. main's rows to compare a branch with)")
    ap.add_argument("--only-new", action="store_true", help="run this checkout alone")
    ap.add_argument("--set", action="append", dest="sets", default=None)
    ap.add_argument("--count", type=int, default=20, help="tasks in the random sets")
    ap.add_argument("--seed", type=int, default=35, help="the stress set's seed (bench/stress.py)")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds a run may take; longer is a timeout")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here (after each task)")
    ap.add_argument("--save-tasks", type=Path, default=None, help="also write each task's YAML into this folder")
    ap.add_argument("--no-scene", action="store_true",
                    help="this checkout runs each task with its scene off (as revisions before the scene ran "
                         "them: the method's cost alone); its clearance is still judged against the task's scene")
    ap.add_argument("--task", action="append", dest="labels", default=None,
                    help="only the task with this label (repeatable)")
    return ap.parse_args()


def _old_tree(a: argparse.Namespace, tmp: Path) -> Path | None:
    """The revision checked out into a temporary worktree, or None when it does not run."""
    if not a.against or a.only_new:
        return None
    if a.against == "dp":  # the parent of the commit that deleted the dp strategy's module
        gone = subprocess.run(["git", "-C", str(ROOT), "log", "--diff-filter=D", "--format=%H", "-1", "--",
                               "gcss_cli/trajectory.py"], check=True, capture_output=True, text=True)
        a.against = gone.stdout.strip() + "^"
    tree = tmp / "old"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tree), a.against], check=True)
    return tree


def main() -> None:
    a = _arguments()
    # drawn one at a time (the stress set checks each task's reach), so the first rows come early
    tasks = (t for s in (a.sets or ["bench", "users"]) for t in task_set(s, a.count, a.seed)
             if a.labels is None or t[0] in a.labels)
    saved = _saved_rows(a.against_rows)
    if a.save_tasks:
        a.save_tasks.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        old_tree = _old_tree(a, tmp)
        try:
            for k, (label, task) in enumerate(tasks):
                if a.save_tasks:
                    (a.save_tasks / f"{label}.yaml").write_text(yaml.safe_dump(task, sort_keys=False))
                mine = dict(task, scene=SCENE_OFF) if a.no_scene else task
                new = run(ROOT, mine, tmp / f"{k}" / "new", a.timeout, judged=task)
                # reused only from a run of the same task, with the scene on or off as this one
                same = saved.get(label, {}).get("spec") == task and (
                    a.against_side == "old" or saved[label].get("scene_off", False) == a.no_scene)
                if same:
                    old = saved[label][a.against_side]
                elif old_tree is not None:  # a task the saved rows do not have: the revision runs it
                    old = run(old_tree, task, tmp / f"{k}" / "old", a.timeout)
                else:
                    old = None
                rows.append({"task": label, "spec": task, "scene_off": a.no_scene, "new": new, "old": old})
                print(_row(rows[-1]), flush=True)
                if a.json:
                    a.json.write_text(json.dumps(rows, indent=1))
        finally:
            if old_tree is not None:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old_tree)], check=False)


HEADER = ("| task | mean new / old [deg] | max new / old [deg] | passed new / old | step/bound new | "
          "optimise ms/waypoint new / old | speed-up | wall new / old [s] |")


def _row(r: dict) -> str:
    n, o = r["new"], r["old"] or {}
    for side, d in (("new", n), ("old", o)):
        if "error" in d or "timeout" in d:
            what = "timeout" if "timeout" in d else f"error: {d['error']}"
            return f"| {r['task']} | {side} {what} ({d['wall_s']:.0f} s) |"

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
