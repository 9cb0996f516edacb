"""Ablation of the trajectory method: each stage left out in turn, on a set of tasks.

For every stage in `candidates.STAGES` the method runs without it (`optimize(..., without=
{stage})`) next to the method with all of them and the sweep alone (strategy greedy), on
each task of the set: the hard rows of `make bench` (`bench.py`), three tasks a new user
wrote (`bench/tasks/{kinova_circle,ur10_line,panda_csv}.yaml`), `--hard COUNT` random
tasks of `make bench-hard` (`hard_tasks.random_task`, `--seed`) and `--feasible COUNT` of
`bench/feasible_tasks.py` (its defaults: seed 5, Kj by Eq. 13). Per task and variant: the
mean and largest axis error [deg], whether verify passes, the method's milliseconds per
waypoint and the stage whose trajectory is the result. A task whose sweep meets the
threshold runs no later stage (the method returns there), so it gets one row. A second
table gives the same runs one row per task (the change in mean axis error per variant).

A stage *pays* when some task gets worse without it by more than PAYS_DEG in mean axis
error, or passes with it and fails without it. The last table says, per variant, on how
many tasks that happens.

Run: `.venv/bin/python bench/studies/ablation.py [--hard COUNT] [--seed 1] [--feasible COUNT] [--no-bench]
[--no-users]`
(a few seconds per task and variant).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: the shared helpers

from hard_tasks import random_task, resolved_tasks
from method_runs import ROOT, MethodRun, hard_rows, run_method

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.core.baseline import track
from gcss_cli.core.initial_stiffness import task_kj
from gcss_cli.strategy.candidates import STAGES

PAYS_DEG = 0.1  # a stage pays when leaving it out costs some task more than this in mean axis error [deg]
USER_TASKS = ("kinova_circle", "ur10_line", "panda_csv")
FEASIBLE_SEED = 5  # bench/feasible_tasks.py's default
ALL = "all stages"
GREEDY = "sweep only (strategy greedy)"


@dataclass
class Row:
    task: str
    variant: str
    run: MethodRun
    delta_deg: float  # mean axis error minus the method's with all stages [deg]
    crossed: bool  # passes with all stages, fails in this variant


def variants(res, kj, baseline_q) -> dict[str, MethodRun]:
    """The method with all stages, the sweep alone and without each stage in turn; only
    the first where the sweep meets the threshold (no later stage runs then)."""
    runs = {ALL: run_method(res, kj, baseline_q)}
    if len(runs[ALL].opt.stages) == 1:  # the sweep alone, and it met the threshold
        return runs
    runs[GREEDY] = run_method(res, kj, baseline_q, strategy="greedy")
    for stage in STAGES:
        runs[f"without {stage}"] = run_method(res, kj, baseline_q, without=frozenset({stage}))
    return runs


def task_set(folder: Path, args) -> list[tuple[str, object]]:
    """(label, Resolved) of every task of the set."""
    sources: list[tuple[str, Path]] = []
    if not args.no_bench:
        sources += hard_rows(folder)
    if not args.no_users:
        sources += [(f"new user: {name}", ROOT / "bench/tasks" / f"{name}.yaml") for name in USER_TASKS]
    out = [(label, load_and_resolve(path)[2]) for label, path in sources]
    rng = np.random.default_rng(args.seed)
    tasks = (random_task(rng, "panda", "perpendicular", "xy", f"random-{k}") for k in range(args.hard))
    out += [(f"make bench-hard task {k} (seed {args.seed})", res) for k, res in resolved_tasks(tasks)]
    if args.feasible:
        import feasible_tasks

        rng = np.random.default_rng(FEASIBLE_SEED)
        tasks = (feasible_tasks.random_task(rng, "panda", "perpendicular", "xy", ["x", "y", "z", "rx", "ry"],
                                            f"feasible-{k}", timed=True) for k in range(args.feasible))
        out += [(f"feasible_tasks.py task {k} (seed {FEASIBLE_SEED})", res) for k, res in resolved_tasks(tasks)]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hard", type=int, default=0, metavar="COUNT", help="random tasks of make bench-hard to add")
    ap.add_argument("--seed", type=int, default=1, help="the random tasks' seed (make bench-hard: 1)")
    ap.add_argument("--feasible", type=int, default=0, metavar="COUNT",
                    help="random tasks of bench/feasible_tasks.py (seed 5) to add")
    ap.add_argument("--no-bench", action="store_true", help="leave out the hard rows of make bench")
    ap.add_argument("--no-users", action="store_true", help="leave out the three new-user tasks")
    args = ap.parse_args()
    rows: list[Row] = []
    print("| task | variant | mean [deg] | max [deg] | passes | ms/waypoint | result from | Δ mean [deg] |")
    print("| --- | --- | ---: | ---: | --- | ---: | --- | ---: |")
    with tempfile.TemporaryDirectory() as tmp:
        for k, (label, res) in enumerate(task_set(Path(tmp), args)):
            base = track(res)
            kj = task_kj(res, base.q)  # bounds: Eq. 13 first
            if k == 0:  # untimed: the first run in a process also pays for imports (casadi) and first calls
                run_method(res, kj, base.q)
            runs = variants(res, kj, base.q)
            full = runs[ALL]
            for name, r in runs.items():
                delta = float(r.axis_error_deg.mean() - full.axis_error_deg.mean())
                rows.append(Row(label, name, r, delta, full.passed and not r.passed))
                note = " (the sweep meets the threshold)" if len(runs) == 1 else ""
                print(f"| {label} | {name}{note} | {r.axis_error_deg.mean():.2f} | {r.axis_error_deg.max():.2f} | "
                      f"{'yes' if r.passed else 'no'} | {r.ms_per_waypoint:.1f} | {r.opt.chosen} | "
                      f"{'' if name == ALL else f'{delta:+.2f}'} |", flush=True)
    by_task(rows)
    summary(rows)


def by_task(rows: list[Row]) -> None:
    """The same runs, one row per task: the method's mean and largest axis error with all
    stages, and what each variant changes in the mean ("fails": it no longer passes)."""
    names = [GREEDY] + [f"without {s}" for s in STAGES]
    print("\n| task | all stages: mean [deg] | max [deg] | passes | " + " | ".join(f"{n}: Δ mean [deg]" for n in names)
          + " |")
    print("| --- | ---: | ---: | --- |" + " ---: |" * len(names))
    for task in dict.fromkeys(r.task for r in rows):
        mine = {r.variant: r for r in rows if r.task == task}
        full = mine[ALL].run
        cells = [("" if n not in mine else f"{mine[n].delta_deg:+.2f}" + (" (fails)" if mine[n].crossed else ""))
                 for n in names]
        print(f"| {task} | {full.axis_error_deg.mean():.2f} | {full.axis_error_deg.max():.2f} | "
              f"{'yes' if full.passed else 'no'} | " + " | ".join(cells) + " |")


def summary(rows: list[Row]) -> None:
    """Per variant, over the tasks where later stages run: how many get worse by more than
    PAYS_DEG or cross the threshold without the stage, the range of the change, the time."""
    hard = {r.task for r in rows if r.variant != ALL}
    print(f"\n{len(hard)} of {len({r.task for r in rows})} tasks run stages after the sweep; per variant, on those:\n")
    print(f"| variant | tasks worse by > {PAYS_DEG}° mean | tasks that fail only without it | Δ mean, range [deg] | "
          "passes | ms/waypoint (all tasks' time / all waypoints) | pays |")
    print("| --- | ---: | ---: | --- | ---: | ---: | --- |")
    for name in [ALL, GREEDY] + [f"without {s}" for s in STAGES]:
        sel = [r for r in rows if r.variant == name and r.task in hard]
        if not sel:
            continue
        worse = sum(r.delta_deg > PAYS_DEG for r in sel)
        crossed = sum(r.crossed for r in sel)
        deltas = [r.delta_deg for r in sel]
        ms = 1e3 * sum(r.run.seconds for r in sel) / sum(len(r.run.axis_error_deg) for r in sel)
        pays = "" if name == ALL else "yes" if worse or crossed else "no"
        spread = "" if name == ALL else f"{min(deltas):+.2f} … {max(deltas):+.2f}"
        print(f"| {name} | {'' if name == ALL else worse} | {'' if name == ALL else crossed} | {spread} | "
              f"{sum(r.run.passed for r in sel)} of {len(sel)} | {ms:.1f} | {pays} |")


if __name__ == "__main__":
    main()
