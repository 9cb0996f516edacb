"""Solve in full the placements a study screened out with the lowest bounds (docs/placement.md,
"A study"): does each fail, with its axis error at the bound's waypoint at or above the bound?

    PYTHONPATH=. python scripts/place_screen_check.py TASK.yaml DIR/placements.csv [COUNT]
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path


def main(task_file: str, rows_csv: str, count: int = 8) -> int:
    """Print one line per placement checked; return 1 when a screened-out placement passes or
    its trajectory is below its bound at the bound's waypoint."""
    from gcss_cli import optimize_task
    from gcss_cli.study.place import study_tasks

    path = Path(task_file)
    _, _, _, tasks = study_tasks(path)
    with open(rows_csv, newline="", encoding="utf-8") as fh:
        out = [r for r in csv.DictReader(fh) if r["screened"] in ("bound_fails", "dominated")]
    out.sort(key=lambda r: float(r["bound_max_deg"]))
    wrong = 0
    for r in out[:count]:
        i, bound = int(r["index"]), float(r["bound_max_deg"])
        w = int(r["note"].split()[1])  # "waypoint W alone reaches no better than …"
        t0 = time.perf_counter()
        run = optimize_task(tasks[i], base_dir=path.parent)
        err = run.axis_error_deg
        ok = not run.passed and err[w] >= bound - 1e-6
        wrong += not ok
        print(f"placement {i}: bound {bound:.4g}° at waypoint {w}; solved in full: "
              f"{'passes' if run.passed else 'fails'}, max {err.max():.4g}°, {err[w]:.4g}° at waypoint {w} "
              f"{'ok' if ok else 'BELOW THE BOUND'} ({time.perf_counter() - t0:.0f} s)", flush=True)
    return 1 if wrong else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:4])))
