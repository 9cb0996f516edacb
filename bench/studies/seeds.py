"""How much the trajectory method's result depends on the global search's random seed.

Each task runs the method with one global search (`solver.searches: 1`) from each of the
seeds 0 … COUNT−1 (`solver.seed`) in turn, and then as it runs by default (`solver.searches: 2`, seeds 0
and 1, the better result kept). Per task: the mean axis error [deg] of each run and
whether it passes every check. Tasks: the hard rows of `make bench`, the three new-user
tasks, the near-reversal polyline, and `--hard COUNT` random tasks of `make bench-hard`.

Run: `.venv/bin/python bench/studies/seeds.py [--seeds 4] [--hard 0]` (about 4 s a task and seed).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import ablation  # this folder; it puts bench/ on sys.path for the shared helpers
from method_runs import ROOT, run_method

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.initial_stiffness import task_kj


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4, help="seeds 0 … SEEDS−1, one search each")
    ap.add_argument("--hard", type=int, default=0, metavar="COUNT", help="random tasks of make bench-hard to add")
    args = ap.parse_args()
    head = " | ".join(f"seed {k}" for k in range(args.seeds))
    print(f"| task | {head} | default (2 searches) |")
    print("| --- |" + " ---: |" * (args.seeds + 1))
    with tempfile.TemporaryDirectory() as tmp:
        sets = argparse.Namespace(hard=args.hard, seed=1, feasible=0, no_bench=False, no_users=False)
        tasks = ablation.task_set(Path(tmp), sets)
        tasks.append(("Panda polyline, near-reversal",
                      load_and_resolve(ROOT / "bench/tasks/panda_polyline_reversal.yaml")[2]))
        for label, res in tasks:
            base = track(res)
            kj = task_kj(res, base.q)
            cells = []
            for seed in range(args.seeds):
                cells.append(run_method(res, kj, base.q, searches=1, seed=seed))
            cells.append(run_method(res, kj, base.q))
            print(f"| {label} | " + " | ".join(f"{r.axis_error_deg.mean():.2f}{' ✓' if r.passed else ''}"
                                                for r in cells) + " |", flush=True)
    print("\n(mean axis error [deg]; ✓: passes every check)")


if __name__ == "__main__":
    main()
