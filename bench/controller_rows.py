"""The timed rows of `make bench` and `make bench-hard` played by a controller (`controller: {}`).

For each timed task: the method's mean axis error without a controller section (it knows only
the step bounds, as before the controller's limits entered the trajectory problem) and the
velocity, acceleration and jerk of that trajectory when the controller stage plays it (over
the limits: did it meet them?); then the method with a controller section (it also knows the
velocity, acceleration and jerk at the waypoints): its mean, the controller's ratios and
whether every controller check passes. Where a limit check fails, the task is run once more
at the duration its hint names, and the same figures are printed for that run. The stages
run in this process as the pipeline runs them (no diagnose stage: it changes no trajectory).

The UR5 and xArm7 have no vendor-published acceleration or jerk limits in gcss; their rows
get USER_LIMITS, as a user would give them.

Run: `python bench/controller_rows.py` (the hard rows of `make bench`) or
`python bench/controller_rows.py --hard --count 20 --seed 1` (the tasks of `make bench-hard`);
`--only 0 3` runs some rows only. Each row takes minutes.
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

import numpy as np
import yaml
from hard_tasks import random_task  # bench/ is the script's folder
from method_runs import hard_rows

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.control.controller import run_controller
from gcss_cli.core.baseline import track
from gcss_cli.core.initial_stiffness import choose_stiffness
from gcss_cli.core.verify import verify
from gcss_cli.strategy.method import optimize

LIMITS = ("controller_velocity", "controller_acceleration", "controller_jerk")
# user-given limits for arms without vendor defaults: 10 rad/s² is what UR's MoveIt
# configuration (ur_moveit_config joint_limits.yaml) sets for the UR5; the jerk, 500× the
# acceleration, is the Panda's ratio (libfranka). Neither is a vendor figure.
USER_LIMITS = {"ur5": (10.0, 5000.0), "xarm7": (10.0, 5000.0)}


def with_controller(task: dict) -> dict:
    """The task with `controller: {}` (USER_LIMITS for an arm without vendor limits)."""
    from gcss_cli.model.robots import load_arm

    name = task["robot"].get("name", "")
    limits = USER_LIMITS.get(name)
    n = load_arm(name=name).n if limits is not None else 0
    section = {} if limits is None else {"acceleration_limit": [limits[0]] * n, "jerk_limit": [limits[1]] * n}
    return {**task, "controller": section}


def method(task: dict, base_dir: Path) -> tuple[float, np.ndarray, np.ndarray]:
    """(mean axis error [deg], waypoints q (N, n) [rad], Kj) of the trajectory method on `task`."""
    _, _, res = load_and_resolve(task, base_dir)
    base = track(res)
    kj = res.kj if res.kj is not None else choose_stiffness(res, base.q).kj
    opt = optimize(res, kj, base.q[0], baseline_q=base.q)
    return float(verify(res, opt.q, kj).evaluation.axis_error_deg.mean()), opt.q, kj


def played(task: dict, base_dir: Path, q: np.ndarray, kj: np.ndarray) -> tuple[str, bool, str | None]:
    """('v/a/j' ratios over the limits, every controller check passed, hinted duration or None)
    of the controller stage playing q (N, n) [rad] for `task` with a controller section."""
    t, _, res = load_and_resolve(task, base_dir)
    checks = {c.name: c for c in run_controller(res, t, q, kj).checks}
    ratios = "/".join(f"{checks[n].value:.2f}" for n in LIMITS)
    hint = next((re.search(r"of ([0-9.]+) s fits", checks[n].detail) for n in LIMITS if not checks[n].passed), None)
    return ratios, all(c.passed for c in checks.values()), hint.group(1) if hint else None


def row(label: str, task: dict, base_dir: Path) -> str:
    """One table row: main's mean and played ratios; with the controller's limits; at the hint."""
    task = {k: v for k, v in task.items() if k != "simulate"}
    ctl = with_controller(task)
    mean0, q0, kj0 = method(task, base_dir)
    ratios0, _, _ = played(ctl, base_dir, q0, kj0)
    mean1, q1, kj1 = method(ctl, base_dir)
    ratios1, ok1, hint = played(ctl, base_dir, q1, kj1)
    cells = [label, f"{mean0:.2f}", ratios0, f"{mean1:.2f}", f"{mean1 - mean0:+.2f}", ratios1,
             "pass" if ok1 else "FAIL"]
    if hint is not None:
        again = {**ctl, "trajectory": {**ctl["trajectory"], "duration": float(hint)}}
        mean2, q2, kj2 = method(again, base_dir)
        ratios2, ok2, _ = played(again, base_dir, q2, kj2)
        cells += [hint, f"{mean2:.2f}", ratios2, "pass" if ok2 else "FAIL"]
    else:
        cells += ["", "", "", ""]
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hard", action="store_true", help="the random tasks of make bench-hard")
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", type=int, nargs="*", help="row numbers to run (default all)")
    args = ap.parse_args()
    print("| task | main mean [deg] | main played v/a/j | with limits mean [deg] | change [deg] | v/a/j | checks "
          "| hinted duration [s] | at the hint: mean [deg] | v/a/j | checks |")
    print("| --- | ---: | --- | ---: | ---: | --- | --- | ---: | ---: | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if args.hard:
            rng = np.random.default_rng(args.seed)
            rows = [(str(k), random_task(rng, "panda", "perpendicular", "xy", f"random-{k}"))
                    for k in range(args.count)]
        else:
            rows = [(label, yaml.safe_load(Path(path).read_text())) for label, path in hard_rows(folder)]
            rows = [(label, task) for label, task in rows if task["trajectory"].get("duration") is not None]
        for k, (label, task) in enumerate(rows):
            if args.only is None or k in args.only:
                print(row(label, task, folder), flush=True)


if __name__ == "__main__":
    main()
