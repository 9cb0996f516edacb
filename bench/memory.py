"""Memory of `gcss optimize` against the number of waypoints (README "Memory").

For each N: peak RSS of the whole command (a child process, outputs written without
plots and recording) and the peak Python allocation of the pipeline alone (tracemalloc).
Run: `.venv/bin/python bench/memory.py [N ...]` (default 1000 5000).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import tracemalloc
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
CHILD = "import resource, subprocess, sys; subprocess.run(sys.argv[1:], capture_output=True); " \
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"


def task_file(folder: Path, n: int) -> Path:
    data = yaml.safe_load((ROOT / "tasks" / "bolt_pulling.yaml").read_text())
    data["trajectory"]["samples"] = n
    data.pop("simulate", None)
    path = folder / f"bolt_{n}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def main(sizes: tuple[int, ...]) -> None:
    from gcss_cli.api.pipeline import run

    gcss = str(Path(sys.executable).with_name("gcss"))
    print("| waypoints | peak RSS of `gcss optimize` [MB] | pipeline peak allocation (tracemalloc) [MB] |")
    print("| ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            path = task_file(Path(tmp), n)
            cmd = [gcss, "optimize", str(path), "-o", str(Path(tmp) / f"out{n}"), "-q", "--no-plots", "--no-recording"]
            rss_kb = int(subprocess.run([sys.executable, "-c", CHILD, *cmd], capture_output=True, text=True,
                                        check=True).stdout.split()[-1])
            tracemalloc.start()
            run(path)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            print(f"| {n} | {rss_kb / 1024:.0f} | {peak / 2**20:.1f} |")


if __name__ == "__main__":
    main(tuple(int(a) for a in sys.argv[1:]) or (1000, 5000))
