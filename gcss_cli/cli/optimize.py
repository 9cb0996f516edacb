"""`gcss optimize`: every stage, the outputs, the tables and the verdict, with progress on stderr."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from gcss_cli.cli.common import default_folder, handles_errors, warn
from gcss_cli.cli.hints import explain_failure

if TYPE_CHECKING:

    from gcss_cli.api.pipeline import Run
    from gcss_cli.core.setting import Resolved

StageProgress = Callable[[str, int, int], None]  # (stage, done, total)


@handles_errors
def optimize(
    task: Annotated[Path, typer.Argument(metavar="TASK", help="task YAML file")],
    output: Annotated[Path | None, typer.Option("-o", "--output", help="output folder (default: task's `output`, else out/<name>)")] = None,
    no_overwrite: Annotated[bool, typer.Option("--no-overwrite", help="refuse to run when the output folder exists")] = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="skip DIR/plots/*.png")] = False,
    no_recording: Annotated[bool, typer.Option("--no-recording", help="skip DIR/recording.rrd")] = False,
    quiet: Annotated[bool, typer.Option("-q", "--quiet", help="print only the verdict line")] = False,
    yes: Annotated[bool, typer.Option("--yes", help="go ahead with a task estimated to take minutes or gigabytes")] = False,
    certify: Annotated[bool, typer.Option("--certify", help="also bound the mean axis error of any executable "
                                                            "trajectory (as solver.certify: true)")] = False,
) -> None:
    """Run every stage (resolve, baseline IK, initial stiffness, optimise, verify) and write the outputs.

    Writes task.yaml, joints.csv, stiffness.csv, result.npz, report.json, recording.rrd and plots/ into the
    output folder, which is replaced whole only when complete.
    """
    from gcss_cli.output.writers import Writers

    # The plots worker forks first, and imports matplotlib on the other core while this process
    # imports the solver (nothing of which it needs) and solves; the recording worker forks once
    # the solver is imported, so it shares Pinocchio and SciPy.
    with Writers(plots=not no_plots, recording=False, quiet=quiet) as writers:
        from gcss_cli import IMPORTED_AT
        from gcss_cli.api.pipeline import run
        from gcss_cli.api.preflight import load_task
        from gcss_cli.output import files as outputs

        t_start = IMPORTED_AT  # timings_s.total: from the package's import on
        spec, _ = load_task(task)  # cheap: the schema, so that the output folder is checked before computing
        name = spec.name or task.stem
        folder = output or default_folder(spec, task)
        outputs.check_target(folder, overwrite=not no_overwrite)
        writers.start(recording=not no_recording)
        progress_cb, finish = _progress(quiet)

        def resolved(res: Resolved) -> None:  # before any stage computes
            from gcss_cli.api.size import check_size

            check_size(res, spec.trajectory, yes)
            writers.prepare(outputs.task_arrays(res), res.scheduled)

        try:
            r = run(task, progress=progress_cb, on_resolved=resolved, certify_result=certify)
        except BaseException:
            finish(False)
            raise
        finish(True)
        outputs.write_run(r, folder, overwrite=not no_overwrite, plots=not no_plots, recording=not no_recording,
                          t_start=t_start, quiet=quiet, warn=warn, writers=writers)
    _verdict(r, folder, name, quiet)


def _verdict(r: Run, folder: Path, name: str, quiet: bool) -> None:
    """The tables (not with -q), the PASS/FAIL line and, on a failure, why; exit 0 or 1."""
    from gcss_cli.cli.summary import (
        active_line,
        certificate_line,
        checks_table,
        comparison_table,
        shortfall,
        timings_line,
    )
    from gcss_cli.cli.terminal import console

    out = console()
    ev = r.verification.evaluation
    if not quiet:
        out.print(comparison_table(f"{name}: {r.resolved.arm.name}, {r.resolved.mode}, space "
                                   f"{r.resolved.space}, α={r.resolved.alpha:g}, {r.resolved.path.n} waypoints",
                                   r.baseline_eval, r.baseline.q, ev, r.optimized.q, r.kj_path))
        out.print(checks_table(r.verification.checks))
        out.print(timings_line(r.timings_s))
        if r.active is not None:
            out.print(active_line(r.active.summary()))
        if r.certificate is not None:
            out.print(certificate_line(r.certificate.summary(float(ev.axis_error_deg.mean()))), soft_wrap=True)
    miss = shortfall(ev, r.resolved.verify.max_axis_error_deg) if r.axis_missed else ""
    if r.passed:
        out.print(f"[green]PASS[/]: outputs in {folder}", soft_wrap=True)
        raise typer.Exit(0)
    if r.optimized.budget_ended:
        out.print(f"the time budget (solver.time_limit_s = {r.resolved.solver.time_limit_s:g} s) ended the search: "
                  f"the best executable trajectory found by then is the result ({r.optimized.chosen})")
    failed = ", ".join(c.name for c in r.verification.checks if not c.passed)
    if quiet:  # one line, however long: the verdict, the shortfall and where the outputs are
        out.print(f"[red]FAIL[/] ({failed}){': ' + miss if miss else ''}; outputs in {folder}", soft_wrap=True)
        raise typer.Exit(1)
    out.print(f"[red]FAIL[/] ({failed}){': ' + miss if miss else ''}")
    explain_failure(out, r, miss)
    out.print(f"outputs in {folder}")
    raise typer.Exit(1)


def _progress(quiet: bool) -> tuple[StageProgress | None, Callable[[bool], None]]:
    """Progress on stderr: a bar per stage in a terminal; elsewhere (a CI log, a pipe) a line
    when a stage starts and every LOG_EVERY_S within a long one, with the elapsed time.
    Returns (the callback, finish(done)): `done` is False when the run failed or was interrupted.
    """
    if quiet:
        return None, lambda done: None
    if not sys.stderr.isatty():
        return _progress_lines()
    from rich.console import Console
    from rich.progress import Progress

    bar = Progress(transient=True, console=Console(stderr=True))
    state: dict[str, Any] = {}

    def cb(stage: str, i: int, n: int) -> None:
        if n <= 1 or (stage == "sweep" and n < 200):  # one-step stages and short sweeps: no bar worth it
            return
        if not state:
            bar.start()
        if stage not in state:  # one bar per stage: the sweep, the global search, ...
            state[stage] = bar.add_task(stage, total=n)
        bar.update(state[stage], completed=i, total=n)

    return cb, lambda done: bar.stop()


LOG_EVERY_S = 10.0


def _progress_lines() -> tuple[StageProgress, Callable[[bool], None]]:
    import time

    t0 = time.perf_counter()
    state: dict[str, Any] = {"stage": None, "said": t0}

    def say(text: str) -> None:
        print(f"gcss [{time.perf_counter() - t0:7.1f} s] {text}", file=sys.stderr, flush=True)

    def cb(stage: str, i: int, n: int) -> None:
        now = time.perf_counter()
        if stage != state["stage"]:
            state["stage"], state["said"] = stage, now
            say(f"{stage}" + (f": {n} waypoints" if n > 1 else ""))
        elif n > 1 and now - state["said"] >= LOG_EVERY_S:
            state["said"] = now
            say(f"{stage}: {i} of {n} waypoints done, {n - i} left")

    def finish(done: bool) -> None:  # `done` only when the run ended: an error or interrupt says its own line
        if done and state["stage"]:
            say("done")

    return cb, finish
