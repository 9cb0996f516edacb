"""The slow writers (DIR/plots/*.png with matplotlib, DIR/recording.rrd with Rerun) in
worker processes forked when a command starts.

Importing matplotlib and rerun takes about as long as solving a 1000-waypoint path; the
workers do it while the parent solves. Once the task is resolved, the plots worker also
draws what the task alone fixes of each plot (`prepare`: the task layers). After the solve
the workers draw the rest of the plots and write the recording side by side from the
result arrays, so the outputs add little wall time. Where `fork` is not available
(Windows, macOS' default is kept) the writers run in the calling process, one after the
other.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from gcss_cli import host

WORKER_NICENESS = 5  # the writers' priority below the solve's (a niceness increment)


def _worker_start() -> None:
    import os

    # The solve is the critical path: the imports that overlap it take the spare core, not its
    os.nice(WORKER_NICENESS)


def _preload_plots() -> None:
    _worker_start()
    from gcss_cli.output.plots import warm_up

    warm_up()


def _preload_recording(quiet: bool) -> None:
    _worker_start()
    from gcss_cli.output.recording import _configure_quiet, warm_up

    _configure_quiet(quiet)  # before rerun starts logging
    warm_up()


def _prepare_plots(arrays: dict[str, Any], scheduled: bool) -> None:
    from gcss_cli.output.plots import prepare

    prepare(arrays, scheduled=scheduled)


def _write_plots(arrays: dict[str, Any], folder: Path) -> list[Path]:
    from gcss_cli.output.plots import write_plots

    return write_plots(arrays, folder, parallel=True)


def _write_recording(arrays: dict[str, Any], path: Path, checks: list[dict[str, Any]] | None, quiet: bool) -> Path:
    from gcss_cli.output.recording import write_recording

    return write_recording(arrays, path, checks=checks, quiet=quiet)


def _done(fn: Callable[..., Any], *args: Any) -> Future[Any]:
    f: Future[Any] = Future()
    try:
        f.set_result(fn(*args))
    except Exception as e:  # noqa: BLE001 (re-raised by .result(), as from a worker)
        f.set_exception(e)
    return f


class Writers:
    """Worker processes for the plots and the recording; start them early, `close()` at the end."""

    def __init__(self, plots: bool = True, recording: bool = True, quiet: bool = False) -> None:
        self.quiet = quiet
        self._pools: dict[str, ProcessPoolExecutor] = {}
        self.start(plots=plots, recording=recording)

    def start(self, plots: bool = False, recording: bool = False) -> None:
        """Fork the named workers that are not running yet; each imports its library at once.
        A worker forked after this process has imported what it needs (NumPy, Pinocchio) shares
        those imports; one forked before imports them again, on the other core.
        """
        if not host.fork_available():
            return
        # forked now, so the imports overlap the solve; they end with this process (host.forked_pool)
        if plots and "plots" not in self._pools:
            self._pools["plots"] = host.forked_pool(1, _preload_plots)
        if recording and "recording" not in self._pools:
            self._pools["recording"] = host.forked_pool(1, _preload_recording, (self.quiet,))

    def submit(self, worker: str, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        """fn(*args) in the "plots" or the "recording" worker (in this process, at once, where
        there is none); fn and args must pickle.
        """
        pool = self._pools.get(worker)
        return pool.submit(fn, *args) if pool else _done(fn, *args)

    def prepare(self, arrays: dict[str, Any], scheduled: bool = False) -> None:
        """Have the plots worker draw the plots' task layers from a task's arrays
        (`files.task_arrays`) while the task is solved (`plots.prepare`); nothing where there
        is no worker.
        """
        if "plots" in self._pools:
            self._pools["plots"].submit(_prepare_plots, arrays, scheduled)

    def plots(self, arrays: dict[str, Any], folder: Path) -> Future[list[Path]]:
        """Write the PNGs of `arrays` into `folder` in the plots worker (`plots.write_plots`)."""
        return self.submit("plots", _write_plots, arrays, folder)

    def recording(self, arrays: dict[str, Any], path: Path,
                  checks: list[dict[str, Any]] | None = None) -> Future[Path]:
        """Write the recording of `arrays` to `path` in the recording worker (`recording.write_recording`)."""
        return self.submit("recording", _write_recording, arrays, path, checks, self.quiet)

    def close(self, abort: bool = False) -> None:
        """Stop the workers; `abort` kills unfinished work (on an error or Ctrl-C)."""
        if abort:
            # every worker first: a worker forked later holds the read end of an earlier
            # one's job pipe, so a job still being written to a killed worker (one that was
            # importing) blocks its pool's shutdown until the later worker is gone too
            for pool in self._pools.values():
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()
        for pool in self._pools.values():
            pool.shutdown(wait=True, cancel_futures=True)
        self._pools.clear()

    @contextmanager
    def stopped_on_error(self) -> Iterator[None]:
        """Kill the workers at once when the block fails, before its temporary folder goes."""
        try:
            yield
        except BaseException:
            self.close(abort=True)
            raise

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(abort=exc_type is not None)
