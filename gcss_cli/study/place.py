"""`gcss place`: where to put the workpiece so the task can be met — a placement study.

The task's path is moved rigidly over the grid of its `placement:` section (offsets in
the world frame, rotations about the vertical axis through a pivot), optionally for each of
several stiffness settings. Each placement is one task solved by the public API
(`gcss_cli.optimize_task`, the same stages and checks as `gcss optimize`), on Dask: a
`LocalCluster` of single-threaded worker processes, or the workers of an existing scheduler.
A placement whose path the arm cannot follow (the baseline IK raises `PathError`) is a row
marked unreachable, not an error.

Results stream to `placements.csv` as they arrive; `resume=True` keeps the rows already
there and solves the rest. Each row depends only on its placement's task, so the rows do
not depend on the number of workers or the order they finish in; the file is sorted by
placement index at the end. The best placement is solved once more in this process and
written as a full output folder `best/`, whose `task.yaml` is the moved task.

The grid and the moved tasks are `study.grid`, the rows of placements.csv `study.rows`,
the heat map `study.heatmap`; the study itself runs in `study.run`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gcss_cli.errors import GcssError, OutputError, PathError, Problem, TaskError
from gcss_cli.study.grid import Placement, grid, moved_task
from gcss_cli.study.rows import PlacementResult
from gcss_cli.study.screen import unreachable_note

if TYPE_CHECKING:
    from gcss_cli.core.setting import Resolved
    from gcss_cli.task.schema import Task

CSV_NAME, STUDY_NAME, HEATMAP_NAME, BEST_NAME = "placements.csv", "study.json", "placements.png", "best"


def solve_placement(placement: Placement, task: dict[str, Any], base_dir: str) -> PlacementResult:
    """Solve one placement's task (what a Dask worker runs). The arm is loaded once per
    process (`robots.cache_arms`); `PathError` (the arm cannot follow the moved path) gives
    an unreachable row.

    Args:
        placement: the grid point.
        task: its moved task (`grid.moved_task`).
        base_dir: the folder the task's relative paths resolve against.

    Returns:
        The placement's row, with the seconds [s] its solve took.
    """
    from gcss_cli import optimize_task
    from gcss_cli.model.robots import cache_arms

    cache_arms()
    row = PlacementResult(index=placement.index, setting=placement.setting_name, offset=placement.offset,
                          rotation_deg=placement.rotation_deg, reachable=False, passed=False, screened="unreachable")
    t0 = time.perf_counter()
    try:
        run = optimize_task(task, base_dir=base_dir)
    except PathError as e:
        row.note = unreachable_note(e)
        row.seconds = time.perf_counter() - t0
        return row
    row.seconds = time.perf_counter() - t0
    err = run.axis_error_deg
    row.reachable, row.passed, row.screened = True, bool(run.passed), "solved"
    row.axis_error_max_deg, row.axis_error_mean_deg = float(err.max()), float(err.mean())
    row.beta_mean = float(run.beta.mean())
    if run.diagnosis is not None:  # the per-waypoint bound, computed where a placement misses the axis
        bound = run.diagnosis.bound_deg
        row.bound_max_deg, row.bound_mean_deg = float(np.max(bound)), float(np.mean(bound))
    row.failed_checks = " ".join(c.name for c in run.verification.checks if not c.passed)
    return row


@dataclass
class Study:
    """A finished study: its rows sorted by index and where its files are."""

    folder: Path
    placements: list[Placement]
    rows: list[PlacementResult]
    best: PlacementResult | None
    best_folder: Path | None
    best_reproduced: bool | None  # the best placement solved again gave the same axis errors
    resumed: int  # rows kept from an earlier run
    seconds: float
    threshold_deg: float
    files: list[Path] = field(default_factory=list)

    @property
    def passed(self) -> list[PlacementResult]:
        """The rows that meet every check."""
        return [r for r in self.rows if r.passed]

    @property
    def reachable(self) -> list[PlacementResult]:
        """The rows whose baseline IK follows the path."""
        return [r for r in self.rows if r.reachable]

    def count(self, outcome: str) -> int:
        """How many rows got `outcome` (one of OUTCOMES)."""
        return sum(r.screened == outcome for r in self.rows)


def study_tasks(task_file: Path) -> tuple[Task, Resolved, list[Placement], list[dict[str, Any]]]:
    """Load and check the task, and build every placement's task: (the task, it resolved,
    the placements, their tasks). Bad input raises `GcssError` here, before any worker starts.
    """
    from gcss_cli.api.pipeline import load_and_resolve

    task, _, resolved = load_and_resolve(task_file)
    if task.placement is None:
        raise TaskError("the task has no placement: section; add one with the grid to study "
                        "(x, y, z offsets [m], rotation_deg, settings; see docs/placement.md)", field="placement",
                        file=task_file)
    placements = grid(task.placement)
    tasks = [moved_task(task, resolved, p) for p in placements]
    # each setting at the original placement, resolved here: a bad Kj names its setting (exit 2)
    for s in range(len(task.placement.settings or [])):
        first = next(i for i, p in enumerate(placements) if p.setting == s)
        try:
            load_and_resolve(tasks[first], base_dir=task_file.parent)
        except PathError:
            pass  # an unreachable placement is a result, not bad input
        except GcssError as e:
            raise TaskError([Problem(f"{p.field}: {p.reason}" if p.field else p.reason,
                                     field=f"placement.settings[{s}]", file=str(task_file)) for p in e.problems]) from None
    return task, resolved, placements, tasks


def study_hash(tasks: list[dict[str, Any]]) -> str:
    """A fingerprint of every placement's task (for `--resume`)."""
    import hashlib

    return hashlib.sha256(json.dumps(tasks, sort_keys=True).encode()).hexdigest()


def prepare_folder(folder: Path, digest: str, resume: bool) -> bool:
    """Check the study folder before a study writes into it.

    Args:
        folder: the study's output folder.
        digest: the study's fingerprint (`study_hash`).
        resume: whether the rows already in the folder are to be kept.

    Returns:
        True when the folder's rows belong to this study and are resumed.

    Raises:
        OutputError: the folder is a file, holds something that is not a placement study, or
            (with `resume`) holds another study's rows.
    """
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"output path exists and is not a folder: {folder}", field="output")
    study = folder / STUDY_NAME
    if folder.is_dir() and any(folder.iterdir()) and not (study.exists() or (folder / CSV_NAME).exists()):
        raise OutputError(f"refusing to write into {folder}: it exists, is not empty and holds no placement study "
                          f"({STUDY_NAME}, {CSV_NAME}); give another folder with -o or remove it", field="output")
    if not resume or not (folder / CSV_NAME).exists():
        return False
    try:
        earlier = json.loads(study.read_text(encoding="utf-8")).get("study_sha256")
    except (OSError, ValueError, AttributeError):
        earlier = None
    if earlier != digest:
        raise OutputError(f"cannot resume: {folder / CSV_NAME} belongs to another study (the task or its placement "
                          f"section changed, or {STUDY_NAME} is missing); run without --resume to start over",
                          file=folder / CSV_NAME)
    return True
