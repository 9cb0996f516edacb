"""The stiffness schedule's IPOPT iteration limit (`strategy.wholepath.IpoptTuning.max_iter`):
for each limit, the schedule stage's largest and mean axis error and its time, on the schedule
example and on small scheduled tasks of other kinds (2-D and 3-D, timed and untimed), from the
same constant-Kj result (not run by CI).

    .venv/bin/python bench/studies/schedule_iterations.py [--limits 100 200 400 800]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: the shared helpers

from method_runs import example_task

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.initial_stiffness import task_kj
from gcss_cli.strategy.method import optimize
from gcss_cli.strategy.schedule import schedule
from gcss_cli.strategy.wholepath import IPOPT

TASKS = Path(__file__).resolve().parents[2] / "tasks"


CASES = {
    "planar 3R arc (the example)": ("planar_3r_arc_schedule", {}),
    "planar 3R, untimed, perpendicular": ("planar_3r_urdf", {"trajectory.samples": 12, "trajectory.duration": None,
                                                           "stiffness.mode": "perpendicular"}),
    "Panda 3-D insertion, untimed": ("insertion_3d", {"trajectory.samples": 12, "trajectory.duration": None,
                                                      "solver.strategy": "greedy",
                                                      "verify.max_axis_error_deg": 0.1}),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limits", type=int, nargs="+", default=[100, 200, 400, 800])
    a = ap.parse_args()
    print("| task | " + " | ".join(f"{m} iterations: max / mean [deg], time [s]" for m in a.limits) + " |")
    print("| --- |" + " ---: |" * len(a.limits))
    for label, (name, changes) in CASES.items():
        task = example_task(name, **changes)  # without its solver: section, so with the defaults
        task["stiffness"].setdefault("schedule", {"rate_limit": 100.0})
        res = load_and_resolve(task, base_dir=TASKS)[2]
        base = track(res)
        kj = task_kj(res, base.q)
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
