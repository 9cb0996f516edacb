"""The global search's samples cap on given tasks: the trajectory method run with
`SearchTuning(samples=S)` for each S, its Kj as the pipeline chooses it (the task's, or
Eq. 13's), from the baseline IK as the pipeline starts it.

Prints a markdown row per (task, S): mean and largest axis error [deg], whether every
check passes, the seconds of the method, the search's coverage (the most cells that held
a sample at a sampled waypoint, against the cap) and which stage's result was kept.

Run: `OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/search_cap.py TASK.yaml [TASK.yaml ...]
[--samples 2500 --samples 5000]`
"""

from __future__ import annotations

import argparse
from pathlib import Path

from method_runs import run_method

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.initial_stiffness import task_kj
from gcss_cli.strategy.global_search import SearchTuning


def rows(task: Path, caps: list[int]) -> list[str]:
    """One markdown row per cap of `task`."""
    _, _, res = load_and_resolve(task)
    base = track(res)
    kj = task_kj(res, base.q)
    out = []
    for cap in caps:
        r = run_method(res, kj, base.q, sampling=SearchTuning(samples=cap))
        cells = [s["coverage"]["cells_max"] for s in r.opt.stages if s.get("coverage")]
        out.append(f"| {task.stem} | {cap} | {r.axis_error_deg.mean():.4g} | {r.axis_error_deg.max():.3g} | "
                   f"{r.passed} | {r.seconds:.1f} | {', '.join(str(c) for c in cells)} | {r.opt.chosen} |")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tasks", type=Path, nargs="+")
    ap.add_argument("--samples", type=int, action="append", default=None, help="caps to run (default 2500 5000)")
    a = ap.parse_args()
    print("| task | cap | mean [deg] | max [deg] | passed | method [s] | cells held (each search) | kept |")
    print("| --- | ---: | ---: | ---: | --- | ---: | --- | --- |")
    for task in a.tasks:
        for row in rows(task, a.samples or [2500, 5000]):
            print(row, flush=True)


if __name__ == "__main__":
    main()
