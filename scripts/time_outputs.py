"""What the outputs cost: `gcss optimize` on a 1000-waypoint planar path with all outputs
(plots, recording) against the same command with `--no-plots --no-recording`, run
alternately in one session (not run by CI).

    python scripts/time_outputs.py [--reps 5] [--gcss .venv/bin/gcss] [--task tasks/bolt_pulling.yaml]

The task (default tasks/bolt_pulling.yaml) is run with 1000 samples (`--samples`), over 60 s
when it is timed, and with `solver.strategy: greedy` (the optimiser's own cost is not what
is measured). Prints each pair's wall times
and the ratio of the medians and of the minima (the least disturbed figure on a shared
machine), and the CPU time (user + system, the writer processes included) of each kind:
on C cores no run can take less wall time than its CPU time / C, which bounds the ratio
any scheduling of the writers can reach. `--timeline` also prints, for each run, when
each output file was last written [s from the command's start]: how long the writers take
after the solve (joints.csv is written right after it).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--gcss", default=str(Path(sys.executable).with_name("gcss")))
    ap.add_argument("--timeline", action="store_true", help="when each output file was written, per run")
    ap.add_argument("--task", type=Path, default=ROOT / "tasks" / "bolt_pulling.yaml")
    ap.add_argument("--samples", type=int, default=1000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        source = args.task.resolve()
        task = yaml.safe_load(source.read_text())
        task["name"] = f"{source.stem}-{args.samples}"
        task["trajectory"]["samples"] = args.samples
        if task["trajectory"].get("duration"):
            task["trajectory"]["duration"] = 60.0
        task.setdefault("solver", {})["strategy"] = "greedy"
        task.pop("output", None)
        if "urdf" in task.get("robot", {}):  # relative to the task file, which is copied away from it
            task["robot"]["urdf"] = str((source.parent / task["robot"]["urdf"]).resolve())
        path = Path(tmp) / source.name
        path.write_text(yaml.safe_dump(task, sort_keys=False))
        times: dict[str, list[float]] = {"none": [], "all": []}
        cpu: dict[str, list[float]] = {"none": [], "all": []}
        for rep in range(args.reps):
            for kind, extra in (("none", ["--no-plots", "--no-recording"]), ("all", [])):
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                start = time.time()
                t0 = time.perf_counter()
                res = subprocess.run([args.gcss, "optimize", str(path), "-o", str(Path(tmp) / kind), "-q", *extra],
                                     check=False, capture_output=True, text=True)
                times[kind].append(time.perf_counter() - t0)
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu[kind].append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
                if res.returncode not in (0, 1):
                    print(res.stderr, file=sys.stderr)
                    return 2
                if args.timeline:
                    out = Path(tmp) / kind
                    written = sorted((f.stat().st_mtime - start, f.relative_to(out).as_posix())
                                     for f in out.rglob("*") if f.is_file())
                    print(f"  {kind}: " + ", ".join(f"{name} {t:.2f}" for t, name in written)
                          + f"; exit {times[kind][-1]:.2f}")
            print(f"pair {rep + 1}: no outputs {times['none'][-1]:.2f} s, all outputs {times['all'][-1]:.2f} s")
        med = {k: statistics.median(v) for k, v in times.items()}
        low = {k: min(v) for k, v in times.items()}
        print(f"median: no outputs {med['none']:.2f} s, all {med['all']:.2f} s, ratio {med['all'] / med['none']:.2f}")
        print(f"minimum: no outputs {low['none']:.2f} s, all {low['all']:.2f} s, ratio {low['all'] / low['none']:.2f}")
        cores = len(os.sched_getaffinity(0))
        c = {k: statistics.median(v) for k, v in cpu.items()}
        print(f"CPU time (median): no outputs {c['none']:.2f} s, all {c['all']:.2f} s; on {cores} cores the "
              f"all-outputs run takes at least {c['all'] / cores:.2f} s: ratio ≥ {c['all'] / cores / med['none']:.2f} "
              "against the median no-output run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
