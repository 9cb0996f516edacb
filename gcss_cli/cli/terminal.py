"""The terminal: the one rich Console setup of every command's output, in a module that
imports nothing of the solver, so that an error message can be printed at any moment (a
Ctrl-C during the solver's imports included).
"""

from __future__ import annotations

from rich.console import Console


def console(stderr: bool = False) -> Console:
    """The console of every command's output (stdout, or stderr), 120 columns, no highlighting."""
    return Console(stderr=stderr, highlight=False, soft_wrap=False, width=120)
