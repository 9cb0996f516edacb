"""The output folder as a target: which folders gcss may replace, which files in them are its
own, and the staging folder that replaces a folder whole only when complete.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from gcss_cli import host
from gcss_cli.errors import OutputError

# A folder holding one of these files was written by gcss and may be replaced whole.
OUTPUT_MARKERS = ("task.yaml", "joints.csv", "report.json")
# Every name `gcss optimize` and `gcss simulate` write into an output folder (and plots/);
# anything else there is the user's, and gcss never deletes it.
WRITTEN_FILES = frozenset({"task.yaml", "joints.csv", "stiffness.csv", "result.npz", "report.json", "recording.rrd",
                           "controller.csv", "active_stiffness.csv", "simulation.json", "simulation.npz", "simulation.rrd"})
WRITTEN_PLOTS = re.compile(r"(axis_error|joints|ellipses_top|controller|simulation_[a-z_]+)\.png")
# a file being written atomically (`.NAME.tmp-…`) next to its final name
PARTIAL = re.compile(r"\.(.+)\.tmp-.*")


def _written_by_gcss(name: str, pattern: re.Pattern[str] | None) -> bool:
    """Whether `name` (or the final name of a partial write) is one gcss writes (None: WRITTEN_FILES)."""
    partial = PARTIAL.fullmatch(name)
    name = partial.group(1) if partial else name
    return name in WRITTEN_FILES if pattern is None else bool(pattern.fullmatch(name))


def files_not_written_by_gcss(folder: Path) -> list[str]:
    """Paths (relative to `folder`) of entries that no gcss command writes there."""
    out = []
    for p in sorted(Path(folder).iterdir()):
        if p.name == "plots" and p.is_dir():
            out += [f"plots/{q.name}" for q in sorted(p.iterdir())
                    if not (q.is_file() and _written_by_gcss(q.name, WRITTEN_PLOTS))]
        elif not (p.is_file() and _written_by_gcss(p.name, None)):
            out.append(p.name + ("/" if p.is_dir() else ""))
    return out


def check_target(target: Path, overwrite: bool = True) -> None:
    """Refuse an output folder that must not be replaced (`OutputError`, exit 2), before any work."""
    target = Path(target)
    if target.exists() and not overwrite:
        raise OutputError(f"output folder exists and --no-overwrite was given: {target}", field="output")
    if target.exists() and not target.is_dir():
        raise OutputError(f"output path exists and is not a folder: {target}", field="output")
    try:
        resolved, cwd = target.resolve(), Path.cwd().resolve()
    except OSError as e:
        raise OutputError(f"cannot resolve the output folder {target}: {e}", field="output") from e
    if resolved == resolved.parent or resolved == cwd or resolved in cwd.parents:
        raise OutputError(f"refusing to replace {target}: it is the working folder or one of its parents; "
                          "give a dedicated output folder with -o", field="output")
    if target.is_dir():
        try:
            entries = [p.name for p in target.iterdir()]
        except OSError as e:
            raise OutputError(f"cannot read the output folder {target}: {e}", field="output") from e
        if entries and not any(m in entries for m in OUTPUT_MARKERS):
            raise OutputError(f"refusing to replace {target}: it exists, is not empty and holds no gcss output "
                              f"({', '.join(OUTPUT_MARKERS)}); give another folder with -o or remove it",
                              field="output")
        try:
            foreign = files_not_written_by_gcss(target)
        except OSError as e:
            raise OutputError(f"cannot read the output folder {target}: {e}", field="output") from e
        if foreign:
            shown = ", ".join(foreign[:10]) + (f" and {len(foreign) - 10} more" if len(foreign) > 10 else "")
            raise OutputError(f"refusing to replace {target}: it holds files gcss did not write ({shown}), which a "
                              "rerun would delete; move them out or give another folder with -o", field="output")
    _check_writable(target)


def _check_writable(target: Path) -> None:
    """`OutputError` unless a folder can be created next to `target` (where the outputs are
    staged), tried for real (permissions, a read-only mount, a file in the way) and undone.
    """
    parent = target.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent  # the folders that are missing would be created in it
    try:
        probe = tempfile.mkdtemp(prefix=f".{target.name}.probe-{os.getpid()}-", dir=parent)
        os.rmdir(probe)
    except OSError as e:
        raise OutputError(f"cannot write the output folder {target}: {e.strerror or e} in {parent}; give a "
                          "writable folder with -o", field="output") from e


@contextmanager
def staged_folder(target: Path, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces `target` whole.

    On any exception (or Ctrl-C, SIGTERM) the temporary folder is removed and `target` is
    left untouched; the swap itself cannot be interrupted half-way. The folder gets the mode
    of a plain `mkdir` (the user's umask).
    """
    target = Path(target)
    check_target(target, overwrite)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        remove_abandoned_staging(target)
        # the pid in the name tells a later run whether a process still owns the folder
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-{os.getpid()}-", dir=target.parent))
        host.follow_umask(tmp, folder=True)  # mkdtemp's 0700 would make the outputs private once renamed
    except OSError as e:
        raise OutputError(f"cannot create the output folder {target}: {e}", field="output") from e
    try:
        yield tmp
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot write the outputs into {target}: {e}; nothing was replaced",
                          field="output") from e
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    try:
        with host.interrupts_deferred():
            if target.exists():
                old = target.parent / f".{target.name}.old-{os.getpid()}"
                shutil.rmtree(old, ignore_errors=True)
                os.rename(target, old)
            try:
                os.rename(tmp, target)
            except OSError:
                if old is not None:
                    os.rename(old, target)  # put the earlier result back
                    old = None
                raise
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot move the outputs into {target}: {e}; the earlier folder was kept",
                          field="output") from e
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _alive(pid: int) -> bool:
    """Whether process `pid` runs (this one, or another user's, included)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


def remove_abandoned_staging(target: Path) -> list[Path]:
    """Remove the staging folders `.NAME.tmp-PID-*` (and `.NAME.old-PID`) next to `target`
    that a killed run left behind, i.e. whose process no longer runs; return them.

    A `.NAME.old-PID` is the earlier result moved aside during the swap: it is kept when
    `target` is missing, as it may then be the only copy.
    """
    target = Path(target)
    staging = re.compile(re.escape(f".{target.name}.") + r"(tmp|old)-(\d+)(-.*)?")
    removed: list[Path] = []
    try:
        siblings = list(target.parent.iterdir())
    except OSError:
        return removed
    for p in siblings:
        m = staging.fullmatch(p.name)
        if m is None or not p.is_dir() or _alive(int(m.group(2))):
            continue
        if m.group(1) == "old" and not target.exists():
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed
