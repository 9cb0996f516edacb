"""`gcss verify`: the checks recomputed from each output folder's joints.csv, as tables, JSON or JUnit."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from gcss_cli.cli.common import handles_errors
from gcss_cli.errors import GcssError

if TYPE_CHECKING:
    from rich.console import Console

    from gcss_cli.output.ci import FolderResult


@handles_errors
def verify(
    folders: Annotated[list[Path], typer.Argument(metavar="DIR...", help="output folders of `gcss optimize` (one or more)")],
    task: Annotated[Path | None, typer.Option("--task", help="task file (default: DIR/task.yaml)")] = None,
    quiet: Annotated[bool, typer.Option("-q", "--quiet", help="print only each folder's verdict line")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print a JSON array on stdout instead of the tables: one object per folder (checks with their values and limits, metrics)")] = False,
    junit: Annotated[Path | None, typer.Option("--junit", help="write a JUnit XML report to this file: one test case per check per folder")] = None,
) -> None:
    """Recompute everything from DIR/joints.csv and the task, check the thresholds, write DIR/report.json
    (not with a --task other than DIR/task.yaml: a what-if leaves the record as it is),
    for each folder given (more than one: then a summary line).

    Exit 0 when every check passes, 1 when one fails, 2 when a file is missing or unreadable or report.json
    cannot be written; over many folders, the worst of theirs.
    """
    import json

    from gcss_cli.cli.terminal import console
    from gcss_cli.output import ci

    out = console()
    results = [_verify_folder(folder, task, out, tables=not (quiet or as_json), verdict=not as_json)
               for folder in folders]
    if junit is not None:
        ci.write_junit(results, junit)
    if as_json:
        print(json.dumps([ci.as_json(r) for r in results], indent=2, allow_nan=False))
    elif len(results) > 1:
        out.print(ci.summary_line(results))
    raise typer.Exit(ci.worst_exit_code(results))


def _same_file(a: Path, b: Path) -> bool:
    """Whether a and b are the same file, or files of the same bytes."""
    try:
        return a.resolve() == b.resolve() or a.read_bytes() == b.read_bytes()
    except OSError:
        return False


def _verify_folder(folder: Path, task: Path | None, out: Console, tables: bool, verdict: bool) -> FolderResult:
    """`gcss verify` of one folder as an `output.ci.FolderResult`: with `tables` its tables,
    with `verdict` its verdict line, on stdout; an unreadable folder's error on stderr.
    """
    from rich.markup import escape

    from gcss_cli.cli.summary import checks_table, comparison_table
    from gcss_cli.cli.terminal import console
    from gcss_cli.output import ci
    from gcss_cli.output import files as outputs
    from gcss_cli.output.folder import verify_folder, write_verification

    err = console(stderr=True)
    try:
        fv = verify_folder(folder, task)
    except GcssError as e:
        err.print(f"[bold red]error[/]: {escape(str(e))}", soft_wrap=True)
        return ci.FolderResult(folder, error=str(e))
    result = ci.FolderResult(folder, fv.verification.checks, metrics=outputs.metrics(fv.verification.evaluation, fv.q))
    if tables:
        out.print(comparison_table(f"verify {folder}: recomputed from joints.csv", None, None,
                                   fv.verification.evaluation, fv.q, fv.kj))
        out.print(checks_table(fv.verification.checks))
    # the folder's record is of its own task: checked against another (a what-if), it stays
    own = task is None or _same_file(Path(task), folder / "task.yaml")
    try:
        if own:
            write_verification(folder / "report.json", fv)
    except GcssError as e:  # the checks stand (in --json and --junit too); the folder is exit 2
        err.print(f"[bold red]error[/]: {escape(str(e))}", soft_wrap=True)
        result.error = str(e)
        return result
    if not verdict:
        return result
    if not own:
        out.print(escape(f"{folder / 'report.json'} left as it is: checked against {task}, not the folder's "
                         "task.yaml"), soft_wrap=True)
    failed = ", ".join(c.name for c in result.checks if not c.passed)
    line = "[green]PASS[/]" if not failed else f"[red]FAIL[/] ({failed})"
    out.print(f"{line}: {escape(str(folder))}", soft_wrap=True)
    return result
