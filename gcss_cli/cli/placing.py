"""`gcss place`'s output: the study's size before it starts, its progress, its summary."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from rich.markup import escape


def where(r: Any) -> str:
    """'placement 86 (offset [-0.05, 0, 0] m, rotated 90°)': a row's placement, for a message."""
    x, y, z = r.offset
    return (f"placement {r.index} (offset [{x:g}, {y:g}, {z:g}] m, rotated {r.rotation_deg:g}°"
            + (f", {escape(r.setting)}" if r.setting else "") + ")")


def row_line(r: Any) -> str:
    """What one finished placement got, on one line."""
    if r.screened == "unreachable":
        return f"{where(r)}: unreachable: {escape(r.note)}"
    if r.screened != "solved":
        return f"{where(r)}: {r.screened}: {escape(r.note)}"
    verdict = "passes" if r.passed else f"fails ({r.failed_checks})"
    return (f"{where(r)}: solved, {verdict}: max axis error {r.axis_error_max_deg:.3g}°, "
            f"mean {r.axis_error_mean_deg:.3g}° ({r.seconds:.1f} s)")


class Progress:
    """Rows as they arrive: a line per finished placement when stdout is not a terminal, a
    rich progress bar (how many, how many meet, how many screened out) when it is.
    """

    def __init__(self, out: Any) -> None:
        self.out = out
        self.bar: Any = None
        self.task: Any = None
        self.passed = self.screened = 0
        if sys.stdout.isatty():
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
            from rich.progress import Progress as Bar

            self.bar = Bar(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                           transient=True, console=out)

    def __call__(self, done: int, total: int, row: Any) -> None:
        """`run_study`'s progress callback."""
        if row is not None:
            self.passed += int(row.passed)
            self.screened += int(row.screened in ("bound_fails", "dominated"))
        if self.bar is None:
            if row is not None:
                self.out.print(f"[{done}/{total}] {row_line(row)}", soft_wrap=True)
            elif done:
                self.out.print(f"[{done}/{total}] resumed from the earlier run")
            return
        if self.task is None:
            self.bar.start()
            self.task = self.bar.add_task("placements", total=total)
        self.bar.update(self.task, completed=done,
                        description=f"placements: {self.passed} meet, {self.screened} screened out")

    def stop(self) -> None:
        """End the bar (it leaves no trace on the terminal)."""
        if self.bar is not None:
            self.bar.stop()


def run_place(task: Path, output: Path | None, workers: int | None, scheduler: str | None, resume: bool,
              plots: bool, recording: bool, screen: bool) -> int:
    """The `gcss place` command's body: the study, its output, its exit code (0 some placement
    meets every check, 1 none does).
    """
    from gcss_cli.cli.terminal import console
    from gcss_cli.study.grid import grid_size
    from gcss_cli.study.run import run_study
    from gcss_cli.task.schema import load_task

    spec, _ = load_task(task)
    folder = output or Path("out") / f"{spec.name or task.stem}-placement"
    out = console()
    if spec.placement is not None:  # said before the study starts: a grid larger than meant is seen at once
        out.print(f"{grid_size(spec.placement)} to " + ("screen, then solve those that could pass or be the best"
                                                         if screen else "solve"))
    progress = Progress(out)
    try:
        study = run_study(task, folder, workers=workers, scheduler=scheduler, resume=resume, plots=plots,
                          recording=recording, screen=screen, progress=progress, announce=out.print)
    finally:
        progress.stop()
    summary(out, study, folder, plots)
    return 0 if study.passed else 1


def summary(out: Any, study: Any, folder: Path, plots: bool) -> None:
    """The lines after the study: counts, what was screened out, the best placement, the files."""
    n, reach, ok = len(study.rows), len(study.reachable), study.passed
    out.print(f"{n} placements{f' ({study.resumed} resumed)' if study.resumed else ''}: {reach} reachable, "
              f"{len(ok)} meet every check (max axis error ≤ {study.threshold_deg:g}°); {study.seconds:.1f} s")
    out.print(f"solved in full: {study.count('solved')}; screened out: {study.count('bound_fails')} by their bound "
              f"(cannot pass), {study.count('dominated')} dominated (cannot be the best), "
              f"{study.count('unreachable')} unreachable")
    if 0 < len(ok) <= 10:
        out.print("meet: " + "; ".join(where(r) for r in ok))
    b = study.best
    if b is None:
        out.print("[red]no placement is reachable[/]")
    else:
        out.print(f"best: {where(b)}: max axis error {b.axis_error_max_deg:.3g}°, mean {b.axis_error_mean_deg:.3g}°"
                  + (f" → {study.best_folder}" if study.best_folder else ""))
        if study.best_reproduced is False:
            out.print("[red]warning[/]: solving the best placement again gave other axis errors than its row")
    out.print(f"outputs in {folder}: placements.csv, " + ("" if not plots else "placements.png, ") + "study.json"
              + (", best/" if study.best_folder else ""))
