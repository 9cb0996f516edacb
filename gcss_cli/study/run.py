"""Running a placement study on Dask: the cluster, the study's folder and its summary.

`run_study` screens every placement and solves in full those that could pass or be the
best (`study.dispatch`), on a `LocalCluster` of worker processes or the workers of an
existing scheduler, streams the rows to `placements.csv`, and writes the heat map, the
best placement's output folder and `study.json`.
"""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from gcss_cli.errors import GcssError
from gcss_cli.study.grid import Placement
from gcss_cli.study.heatmap import heatmap_part, write_heatmap
from gcss_cli.study.place import (
    BEST_NAME,
    CSV_NAME,
    HEATMAP_NAME,
    STUDY_NAME,
    Study,
    prepare_folder,
    study_hash,
    study_tasks,
)
from gcss_cli.study.rows import COLUMNS, PlacementResult, best_of, read_rows, write_csv

# what a study costs on the 2-core machine of docs/placement.md, per waypoint of the path
# and per worker: a screen, and a full solve where the sweep meets the threshold and where
# the global search and the whole-path problem run (the bolt study across the motion)
SCREEN_S_PER_WAYPOINT = 0.008  # [s]
SOLVE_S_PER_WAYPOINT = (0.01, 0.25)  # [s]


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def estimate(placements: int, waypoints: int, workers: int) -> str:
    """What a study of `placements` placements of a `waypoints`-waypoint path costs on
    `workers` workers, said before it starts: the screens' time [s] and a full solve's range.
    """
    screens = placements * waypoints * SCREEN_S_PER_WAYPOINT / max(workers, 1)
    lo, hi = (waypoints * s for s in SOLVE_S_PER_WAYPOINT)
    return (f"on {workers} worker{'' if workers == 1 else 's'}: screening takes about {screens:.0f} s, then each "
            f"placement that could pass or be the best is solved in full ({lo:.0f}–{hi:.0f} s each)")


def _client(workers: int | None, scheduler: str | None) -> tuple[Any, Any]:
    """A Dask client: on the scheduler at `scheduler`, else on a new LocalCluster of
    `workers` single-threaded processes (default: the machine's cores). Where each local
    worker has two cores or more, its processes are not daemonic, so a placement's global
    searches run side by side in it (`strategy.method`).
    """
    import logging

    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="10s"), None  # type: ignore[no-untyped-call]
        except (OSError, TimeoutError, ValueError) as e:
            raise GcssError(f"cannot connect to the Dask scheduler at {scheduler}: {e}", field="--scheduler") from None
    n = workers or cores()
    with dask.config.set({"distributed.worker.daemon": cores() < 2 * n}):
        cluster = LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster  # type: ignore[no-untyped-call]


def _worker_count(client: Any) -> int:
    """The threads of the client's workers (one placement each at a time)."""
    return sum(w.get("nthreads", 1) for w in client.scheduler_info().get("workers", {}).values()) or 1


def _kill_workers(cluster: Any) -> None:
    """SIGKILL the worker processes of a LocalCluster (their unfinished placements are lost
    anyway): its close then takes a fraction of a second, not the seconds a busy worker
    keeps a graceful close waiting.
    """
    import signal

    for nanny in list(getattr(cluster, "workers", {}).values()):
        pid = getattr(nanny, "pid", None)
        if hasattr(nanny, "close_gracefully"):
            nanny.close_gracefully(reason="gcss-interrupted")  # a worker that exits now is not restarted
        if pid:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


def _clear_stale(folder: Path) -> None:
    """An earlier study's best folder and heat map must not pass for this one's."""
    from gcss_cli.output import files as outputs

    for stale in (folder / HEATMAP_NAME, heatmap_part(folder / HEATMAP_NAME)):
        stale.unlink(missing_ok=True)
    if (folder / BEST_NAME).is_dir() and any((folder / BEST_NAME / m).exists() for m in outputs.OUTPUT_MARKERS):
        import shutil

        shutil.rmtree(folder / BEST_NAME)


def _solve_all(client: Any, study_key: str, placements: list[Placement], tasks: list[dict[str, Any]], base_dir: str, threshold: float,
               rows: list[PlacementResult], csv_path: Path, screen: bool,
               progress: Callable[[int, int, PlacementResult | None], None] | None) -> None:
    """Screen and solve the placements without a row in `rows` (`dispatch.Dispatch`),
    appending each final row to `rows` and to `csv_path` as it comes.
    """
    from gcss_cli.study.dispatch import Dispatch

    done = {r.index for r in rows}
    todo = [i for i in range(len(placements)) if i not in done]
    with csv_path.open("a", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")

        def emit(row: PlacementResult) -> None:
            writer.writerow(row.cells())
            fh.flush()  # streamed: an interrupted study keeps every row it finished
            rows.append(row)
            if progress is not None:
                progress(len(rows), len(placements), row)

        Dispatch(client, placements, tasks, base_dir, study_key, threshold, emit, kept=list(rows),
                 screen=screen).run(todo)


def run_study(task_file: str | Path, folder: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, best: bool = True, plots: bool = True, recording: bool = True,
              screen: bool = True, progress: Callable[[int, int, PlacementResult | None], None] | None = None,
              announce: Callable[[str], None] | None = None) -> Study:
    """Compute every placement of the task's `placement:` section on Dask — screened first and
    solved in full where it could pass or be the best (`study.dispatch`; every one solved
    with `screen` False) — and write `folder/placements.csv`, `folder/placements.png` (with
    `plots`), `folder/study.json` and, with `best`, the best placement's output folder
    `folder/best/` (its PNGs with `plots`, its recording with `recording`).
    `announce(text)` hears the workers and the study's estimated cost before it starts;
    `progress(done, total, row)` is called as rows arrive (row None for the rows resumed).
    Raises `GcssError` for bad input. The heat map and the best folder's plots and
    recording are drawn in writer processes started before the study (`output.writers`),
    so their imports overlap it.
    """
    from gcss_cli.output.writers import Writers

    t0 = time.perf_counter()
    task_file, folder = Path(task_file), Path(folder)
    task, resolved, placements, tasks = study_tasks(task_file)
    digest = study_hash(tasks + ([] if screen else [{"screen": False}]))
    resumed = prepare_folder(folder, digest, resume)
    rows = read_rows(folder / CSV_NAME, len(placements)) if resumed else []
    threshold = task.verify.max_axis_error_deg
    # forked before the Dask client starts its threads (a fork copies only the calling thread)
    with Writers(plots=plots, recording=best and recording) as writers:
        from gcss_cli.output import files as outputs

        csv_path = folder / CSV_NAME
        todo = len(placements) - len(rows)
        client, cluster = _client(workers, scheduler) if todo else (None, None)  # a bad address: nothing written
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if not resumed:
                _clear_stale(folder)
            outputs.write_json(folder / STUDY_NAME, {"study_sha256": digest, "task": str(task_file),
                                                     "placements": len(placements), "columns": COLUMNS})
            write_csv(csv_path, rows)  # the kept rows only: a line cut short by a kill is gone
            if progress is not None:
                progress(len(rows), len(placements), None)
            if client is not None:
                if announce is not None:
                    announce(estimate(todo, resolved.path.n, _worker_count(client)))
                _solve_all(client, digest[:12], placements, tasks, str(task_file.parent.resolve()), threshold, rows,
                           csv_path, screen, progress)
        except BaseException:
            if cluster is not None:  # an interrupt or a failure: no graceful close, which waits for busy workers
                _kill_workers(cluster)
            raise
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
        rows.sort(key=lambda r: r.index)
        write_csv(csv_path, rows)
        study = Study(folder=folder, placements=placements, rows=rows, best=best_of(rows), best_folder=None,
                      best_reproduced=None, resumed=len(placements) - todo, seconds=0.0, threshold_deg=threshold,
                      files=[csv_path])
        _finish(study, tasks, task_file, digest, writers, best=best, plots=plots, recording=recording)
        study.seconds = time.perf_counter() - t0
        _write_summary(study, task_file, digest)
        return study


def _finish(study: Study, tasks: list[dict[str, Any]], task_file: Path, digest: str, writers: Any, *, best: bool, plots: bool,
            recording: bool) -> None:
    """The heat map (drawn in a writer process) and the best placement solved once more and
    written to `best/`.
    """
    from gcss_cli.output import files as outputs

    # a copy: the arguments are pickled to the worker while this thread goes on filling `study`
    heatmap = (writers.submit("plots", write_heatmap, replace(study, files=[]), study.folder / HEATMAP_NAME)
               if plots else None)
    if best and study.best is not None:
        from gcss_cli import optimize_task

        b = study.best
        run = optimize_task(tasks[b.index], base_dir=task_file.parent)
        study.best_reproduced = (float(run.axis_error_deg.max()) == b.axis_error_max_deg
                                 and float(run.axis_error_deg.mean()) == b.axis_error_mean_deg)
        study.best_folder = outputs.write_run(run, study.folder / BEST_NAME, plots=plots, recording=recording,
                                              writers=writers)
        study.files.append(study.best_folder)
    if heatmap is not None:  # drawn while the best placement was solved again
        study.files.append(heatmap.result())


def _write_summary(study: Study, task_file: Path, digest: str) -> None:
    """study.json: the fingerprint, the counts, the best placement."""
    from gcss_cli.output import files as outputs
    from gcss_cli.study.rows import OUTCOMES

    b = study.best
    outputs.write_json(study.folder / STUDY_NAME, {
        "study_sha256": digest, "task": str(task_file), "placements": len(study.placements), "columns": COLUMNS,
        "reachable": len(study.reachable), "passed": len(study.passed), "max_axis_error_deg": study.threshold_deg,
        "screened": {o: study.count(o) for o in OUTCOMES},
        "best": None if b is None else {"index": b.index, "passed": b.passed, "axis_error_max_deg": b.axis_error_max_deg,
                                        "folder": BEST_NAME if study.best_folder else None,
                                        "reproduced": study.best_reproduced},
        "resumed_rows": study.resumed, "seconds": study.seconds})
    study.files.append(study.folder / STUDY_NAME)
