"""One error root for gcss. Every user-facing failure is a `GcssError` with a file,
a field and a reason, so the CLI can print one clear line and exit 2.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass
class Problem:
    """One thing wrong with the input: where (file, field) and why."""

    reason: str
    field: str = ""
    file: str = ""

    def __str__(self) -> str:
        where = ": ".join(p for p in (self.file, self.field) if p)
        return f"{where}: {self.reason}" if where else self.reason


class GcssError(Exception):
    """Root of the errors gcss raises for bad input (exit code 2)."""

    exit_code = 2

    def __init__(self, problems: list[Problem] | str, *, file: str | Path = "", field: str = ""):
        if isinstance(problems, str):
            problems = [Problem(problems, field=field, file=str(file))]
        self.problems = problems
        super().__init__("\n".join(str(p) for p in problems))


class TaskError(GcssError):
    """The task file is missing, unreadable or does not follow the schema."""

    raw: dict[str, Any] | None = None  # the mapping that failed the schema, so its valid sections can still be checked


class RobotError(GcssError):
    """The robot, its frame or its joints do not match the task."""


class PathError(GcssError):
    """The end-effector path is degenerate or cannot be reached."""


class OutputError(GcssError):
    """An output folder cannot be written or read back."""


def index_ranges(idx: Iterable[int]) -> str:
    """Waypoint indices for a message: [0, 1, 2, 5, 7, 8] → '0–2, 5, 7–8'."""
    idx = [int(i) for i in idx]
    out, start = [], None
    for k, i in enumerate(idx):
        if start is None:
            start = i
        if k + 1 == len(idx) or idx[k + 1] != i + 1:
            out.append(f"{start}" if start == i else f"{start}–{i}")
            start = None
    return ", ".join(out)


def did_you_mean(word: str, options: list[str] | tuple[str, ...], n: int = 3) -> str:
    """A ' (did you mean ...?)' hint for a misspelt name, or '' when nothing is close."""
    import difflib

    close = difflib.get_close_matches(word, list(options), n=n, cutoff=0.6)
    return f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
