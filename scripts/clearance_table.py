"""Axis error with the scene and without it, and the least clearance, for each task given
(docs/benchmarks.md, "Clearance"):

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/clearance_table.py tasks/ur5_wiping.yaml ...
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import yaml

import gcss_cli as gcss
from gcss_cli.api.pipeline import load_and_resolve

NO_SCENE = {"mounting_plane": False, "self_collision": False}


def row(task_file: str) -> str:
    """One line: with the scene and without it, the verdict, the axis error and the least distance."""
    task = yaml.safe_load(Path(task_file).read_text())
    _, _, res = load_and_resolve(task_file)
    out = []
    for scene in (True, False):
        changed = copy.deepcopy(task)
        if not scene:
            changed["scene"] = NO_SCENE
        run = gcss.optimize_task(changed, base_dir=Path(task_file).parent)
        least = "-"
        if res.clearance is not None:
            d, pair = res.clearance.least_along(run.q)
            least = f"{d.min():.4f} m ({res.clearance.names[pair[d.argmin()]]})"
        verdict = "PASS" if run.passed else "FAIL"
        out.append(f"{'scene' if scene else 'no scene'}: {verdict} max {run.axis_error_deg.max():.3g}° "
                   f"mean {run.axis_error_deg.mean():.3g}°, least {least}")
    return f"{task_file} " + " | ".join(out)


if __name__ == "__main__":
    for name in sys.argv[1:]:
        print(row(name), flush=True)
