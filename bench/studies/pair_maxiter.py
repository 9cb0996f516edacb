"""The closest exact-axis pair the diagnose stage reports (`diagnose.reachable.closest_exact_pair`,
as the largest joint step over its bound and the waypoint) with SLSQP capped at each of
several iteration counts (`reachable.DiagnoseTuning.pair_maxiter`), on the 20 random tasks of `make
bench-hard` and the infeasible polyline, with the diagnose stage's time (not run by CI).

    .venv/bin/python bench/studies/pair_maxiter.py [--maxiter 100 40]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: the shared helpers

from hard_tasks import random_task, resolved_tasks
from method_runs import run_method

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.diagnose.diagnosis import diagnose
from gcss_cli.diagnose.reachable import DiagnoseTuning

ROOT = Path(__file__).resolve().parents[2]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maxiter", type=int, nargs="+", default=[100, 40])
    a = ap.parse_args()
    rng = np.random.default_rng(1)  # the tasks of `make bench-hard` (--count 20 --seed 1)
    tasks = [(f"hard {k}", res) for k, res in
             resolved_tasks([random_task(rng, "panda", "perpendicular", "xy", f"hard-{k}") for k in range(20)])]
    tasks.append(("infeasible polyline", load_and_resolve(ROOT / "bench/tasks/panda_polyline_infeasible.yaml")[2]))
    print("| task | " + " | ".join(f"pair, maxiter {m} [step bounds @ waypoint] | diagnose [s]" for m in a.maxiter)
          + " |")
    print("| --- |" + " ---: | ---: |" * len(a.maxiter))
    for label, res in tasks:
        if res is None or isinstance(res, str):
            continue
        base = track(res)
        run = run_method(res, res.kj, base.q)
        if run.axis_error_deg.max() <= res.verify.max_axis_error_deg:
            continue  # met: no diagnose stage
        cells = []
        for m in a.maxiter:
            t0 = time.perf_counter()
            turn = diagnose(res, res.kj, run.opt, run.axis_error_deg, base.q,
                            DiagnoseTuning(pair_maxiter=m)).axis_turn
            pair = ("no corner" if turn is None else "none found" if turn.pair_step_bounds is None
                    else f"{turn.pair_step_bounds:.6g} @ {turn.pair_waypoint}")
            cells += [pair, f"{time.perf_counter() - t0:.2f}"]
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
