"""The timed rows of `make bench` (or, with `--hard`, the tasks of `make bench-hard`) played by
a controller (`controller: {}`; for the UR5 and the xArm7, which publish no acceleration and jerk
limits, USER_LIMITS).

For each row: the mean axis error without a controller section (the trajectory method knows
only the step bounds) and with one (it also knows the controller's velocity, acceleration
and jerk at the waypoints); without, the waypoints' finite differences over the trajectory
problem's bounds on them; with, the largest |q̇|, |q̈|, |q⃛| over the limits as played, the
stretch the waypoints' timing needs (`controller_waypoint_timing`), the played duration and
whether the controller checks pass; where a limit check fails, the task
is run again once at the duration its hint names. It prints the rows as the markdown table
docs/controller.md shows. Run with `python bench/controller_rows.py`
(several minutes) or `python bench/controller_rows.py --hard --count 20 --seed 1` (the 20 tasks
of `make bench-hard`, about half an hour).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml
from hard_tasks import random_task  # bench/ is the script's folder
from method_runs import hard_rows, task_file

LIMITS = ("controller_velocity", "controller_acceleration", "controller_jerk")
# rad/s², rad/s³ per joint for arms without published acceleration and jerk limits (user-given,
# as a user of such an arm would give them: not vendor figures)
USER_LIMITS = {"ur5": (10.0, 5000.0), "xarm7": (10.0, 5000.0)}


def with_controller(task: dict) -> dict:
    """The task with `controller: {}` (USER_LIMITS for an arm without vendor limits)."""
    from gcss_cli.model.robots import load_arm

    name = task["robot"].get("name", "")
    limits = USER_LIMITS.get(name)
    n = load_arm(name=name).n if limits is not None else 0
    section = {} if limits is None else {"acceleration_limit": [limits[0]] * n, "jerk_limit": [limits[1]] * n}
    return {**task, "controller": section}


def run(task: dict, folder: Path, name: str) -> dict:
    """report.json of `gcss optimize` on `task` (written to folder/name.yaml)."""
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(task))
    out = folder / name
    r = subprocess.run([sys.executable, "-m", "gcss_cli.cli", "optimize", str(path), "-o", str(out), "-q",
                        "--no-plots", "--no-recording"], capture_output=True, check=False, text=True)
    if not (out / "report.json").is_file():  # e.g. a random path the arm cannot reach
        return {"error": (r.stderr.strip().splitlines() or ["no report"])[0][:100]}
    return json.loads((out / "report.json").read_text())


def waypoint_ratios(task: dict, folder: Path, name: str) -> str:
    """The waypoints' largest finite-difference velocity, acceleration (its curvature too) and jerk
    over the trajectory problem's bounds (`difference_limits`) for the run `name`, made without
    a controller section: did that trajectory keep them?"""

    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.core.sweep import difference_limits

    path = folder / f"{name}_played.yaml"
    path.write_text(yaml.safe_dump(with_controller(task)))
    _, _, res = load_and_resolve(path)
    q = np.loadtxt(folder / name / "joints.csv", delimiter=",", skiprows=1)[:, 1:]
    worst = dict.fromkeys((1, 2, 3), 0.0)
    for d in difference_limits(res):
        worst[d.degree] = max(worst[d.degree], float((np.abs(d.values(q)) / d.bound).max(initial=0.0)))
    return "/".join(f"{worst[k]:.3f}" for k in (1, 2, 3))


def mean_of(rep: dict) -> str:
    """A report's mean axis error [deg], 3 decimals."""
    return f"{rep['metrics']['optimized']['axis_error_deg']['mean']:.3f}"


def controller_cells(rep: dict) -> list[str]:
    """The played v/a/j ratios, the stretch the waypoints' timing needs, the played duration [s]
    and the controller checks' verdict of a report."""
    checks = {c["name"]: c for c in rep["checks"]}
    ratios = "/".join(f"{checks[n]['value']:.3f}" for n in LIMITS)
    failing = [n.removeprefix("controller_") for n, c in checks.items() if n.startswith("controller_")
               and not c["passed"]]
    return [ratios, f"{checks['controller_waypoint_timing']['value']:.3f}", f"{rep['controller']['duration_s']:.2f}",
            "pass" if not failing else "FAIL " + ", ".join(failing)]


HEADER = ("| row | without: mean [deg] | waypoints' v/a/j | with: mean [deg] | played v/a/j | "
          "waypoints need | played [s] | checks | at the hint |\n"
          "| --- | ---: | --- | ---: | --- | ---: | ---: | --- | --- |")


def rows(folder: Path, args: argparse.Namespace) -> list[tuple[str, dict]]:
    """(label, task) of the timed rows: make bench's (its solver rows at N = 100 and its hard
    rows), or make bench-hard's tasks."""
    if args.hard:
        rng = np.random.default_rng(args.seed)
        return [(f"bench-hard task {k}", random_task(rng, "panda", "perpendicular", "xy", f"random-{k}"))
                for k in range(args.count)]
    solver_rows = [("planar bolt xy, N=100", task_file(folder, "bolt_pulling", 100)),
                   ("3-D xyz, N=100", task_file(folder, "insertion_3d", 100, **{
                       "stiffness.joint": [1200.0, 1200.0, 20.0, 259.0, 134.5, 20.0, 30.8]}))]
    out = []
    for label, path in solver_rows + hard_rows(folder):
        task = yaml.safe_load(Path(path).read_text())
        if task["trajectory"].get("duration") is not None or task["trajectory"]["type"] == "csv":
            out.append((label, task))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hard", action="store_true", help="the tasks of make bench-hard instead")
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    print(HEADER, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for k, (label, task) in enumerate(rows(folder, args)):
            task.pop("simulate", None)
            plain = run(task, folder, f"row{k}")
            if "error" in plain:
                print(f"| {label} | skipped: {plain['error']} |||||||", flush=True)
                continue
            played = run(with_controller(task), folder, f"row{k}c")
            cells = [label, mean_of(plain), waypoint_ratios(task, folder, f"row{k}"), mean_of(played),
                     *controller_cells(played), ""]
            hint = next((re.search(r"of ([0-9.]+) s fits", c["detail"]) for c in played["checks"]
                         if c["name"].startswith("controller_") and not c["passed"]
                         and re.search(r"of ([0-9.]+) s fits", c["detail"])), None)
            if hint:
                again = run({**with_controller(task), "trajectory": {**task["trajectory"],
                                                                      "duration": float(hint.group(1))}},
                            folder, f"row{k}h")
                ratios, need, _, verdict = controller_cells(again)
                cells[-1] = f"{hint.group(1)} s: {mean_of(again)}°, {ratios}, needs {need}, {verdict}"
            print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
