"""The stiffness schedule's IPOPT iteration limit (`strategy.wholepath.IpoptTuning.max_iter`):
for each limit, the schedule stage's largest and mean axis error and its time, on the schedule
example and on small scheduled tasks of other kinds (2-D and 3-D, timed and untimed), from the
same constant-Kj result (not run by CI).

    .venv/bin/python bench/studies/schedule_iterations.py [--limits 100 200 400 800]
"""

from __future__ import annotations

import argparse
import copy
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.initial_stiffness import choose_stiffness
from gcss_cli.strategy.method import optimize
from gcss_cli.strategy.schedule import schedule
from gcss_cli.strategy.wholepath import IPOPT

ROOT = Path(__file__).resolve().parents[2]
TASKS = ROOT / "tasks"


def _task(name: str, **changes: Any) -> dict[str, Any]:
    """tasks/NAME.yaml with dotted keys changed (None removes one) and a Kj schedule."""
    task: dict[str, Any] = yaml.safe_load((TASKS / f"{name}.yaml").read_text())
    task = copy.deepcopy(task)
    for key, value in changes.items():
        *path, last = key.split(".")
        node = task
        for part in path:
            node = node.setdefault(part, {})
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value
    task["stiffness"].setdefault("schedule", {"rate_limit": 100.0})
    task.pop("simulate", None)
    return task


CASES = {
    "planar 3R arc (the example)": ("planar_3r_arc_schedule", {}),
    "planar 3R, untimed, perpendicular": ("planar_3r_urdf", {"trajectory.samples": 12, "trajectory.duration": None,
                                                           "stiffness.mode": "perpendicular",
                                                           "stiffness.joint": None,
                                                           "stiffness.joint_bounds": [10, 300]}),
    "Panda 3-D insertion, untimed": ("insertion_3d", {"trajectory.samples": 12, "trajectory.duration": None,
                                                      "solver.strategy": "greedy", "verify.max_axis_error_deg": 0.1,
                                                      "stiffness.joint": None,
                                                      "stiffness.joint_bounds": [20, 1200]}),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limits", type=int, nargs="+", default=[100, 200, 400, 800])
    a = ap.parse_args()
    print("| task | " + " | ".join(f"{m} iterations: max / mean [deg], time [s]" for m in a.limits) + " |")
    print("| --- |" + " ---: |" * len(a.limits))
    for label, (name, changes) in CASES.items():
        res = load_and_resolve(_task(name, **changes), base_dir=TASKS)[2]
        base = track(res)
        kj = res.kj if res.kj is not None else choose_stiffness(res, base.q).kj
        opt = optimize(res, kj, base.q[0], baseline_q=base.q)
        cells = []
        for limit in a.limits:
            t0 = time.perf_counter()
            s = schedule(res, kj, opt, replace(IPOPT, max_iter=limit))
            cells.append(f"{s.axis_error_deg.max():.3g} / {s.axis_error_deg.mean():.3g}, "
                         f"{time.perf_counter() - t0:.1f}" + ("" if s.kept else " (not kept)"))
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
