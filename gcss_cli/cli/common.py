"""What every command shares: the typer application, the error handling that turns gcss
errors and signals into one message and an exit code, and the default output folder.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, ParamSpec, TypeVar

import typer

# One BLAS thread, set before NumPy loads (a user's own setting wins): the solve's matrices
# are a few rows (6×7, 7×7), so more threads do not make it faster, and between calls they
# spin on the core that the output writers import and draw on (docs/recording.md).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from gcss_cli.cli.messages import INTERRUPTED, KEPT
from gcss_cli.errors import GcssError

if TYPE_CHECKING:
    from gcss_cli.task.schema import Task

P = ParamSpec("P")
R = TypeVar("R")

app = typer.Typer(
    name="gcss",
    help="Geometric Cartesian stiffness shaping (Knežević et al. 2024): find joint configurations along an "
         "end-effector path so the major axis of the Cartesian stiffness ellipse points along (or across) "
         "the motion.\n\nExit codes: 0 checks pass, 1 a check fails, 2 bad input.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _flags_without_type() -> None:
    """Help without `<bool>` after a flag (`--no-plots`, `--help`): a flag takes no value.
    Typer 0.29 prints the type of every option, flags included; only the flags' is dropped.
    """
    from typer.core import TyperOption

    shown = TyperOption.display_type_rich
    if getattr(shown, "gcss_flags_untyped", False):
        return

    def display_type_rich(self: TyperOption, ctx: Any) -> Any:
        return None if self.is_flag and self.metavar is None else shown(self, ctx)

    display_type_rich.gcss_flags_untyped = True  # type: ignore[attr-defined]
    TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]


_flags_without_type()


def fail(message: str, code: int = 2) -> NoReturn:
    """Print `message` as one error line on stderr and exit with `code`."""
    from rich.markup import escape

    from gcss_cli.cli.terminal import console

    # one line however long (the terminal wraps it): a path broken by a newline cannot be copied
    console(stderr=True).print(f"[bold red]error[/]: {escape(message)}", soft_wrap=True)
    raise typer.Exit(code)


def handles_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Turn gcss errors into one message and exit 2; Ctrl-C into exit 130 and SIGTERM into exit
    143 (128 + the signal's number, as a shell reports a process the signal ended), in any stage.
    """

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        import signal

        from gcss_cli import host

        # SIGINT too: a process started in the background by a shell inherits it ignored,
        # and then Python raises no KeyboardInterrupt for a SIGINT sent to it
        with host.interrupts_raise():
            try:
                return fn(*args, **kwargs)
            except GcssError as e:
                fail(str(e), e.exit_code)
            except KeyboardInterrupt as e:
                how = "terminated (SIGTERM)" if getattr(e, "signum", None) == signal.SIGTERM else INTERRUPTED
                fail(f"{how}; {KEPT}", getattr(e, "exit_code", 130))

    return wrapper


def warn(text: str) -> None:
    """A warning on stderr, also with -q (it says an output is incomplete)."""
    from rich.markup import escape

    from gcss_cli.cli.terminal import console

    console(stderr=True).print(f"[yellow]warning[/]: {escape(text)}", soft_wrap=True)


def default_folder(spec: Task, task: Path) -> Path:
    """The task's `output`, else out/<name>; both relative to the working directory, as -o is."""
    return Path(spec.output) if spec.output else Path("out") / (spec.name or task.stem)
