"""What gcss asks of the operating system: interrupts that end a command in any stage,
child processes that end with their parent however it ends, and output files and
folders made with the user's umask.

Interrupts: `interrupts_raise()` makes SIGINT and SIGTERM raise `Interrupted` (a
`KeyboardInterrupt` that says which signal came, so the command exits 128 + its number).
A library that calls back into Python and catches what the callback raises (CasADi's
IPOPT does) must hand the exception back to its caller: `check()` raises it there from
the signal that was received.

Children: `forked_pool` forks worker processes that ignore Ctrl-C (the parent stops
them), die silently on SIGTERM, and die when the parent dies (Linux: PR_SET_PDEATHSIG;
elsewhere a thread that watches the parent); `stopped_with` kills them at once when the
block that uses them fails.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path
from typing import Any

INTERRUPTS = (signal.SIGINT, signal.SIGTERM)
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_POLL_S = 0.2  # where there is no PR_SET_PDEATHSIG: how often a child looks for its parent [s]

_received: list[int] = []  # the interrupting signals received since `interrupts_raise` (a signal handler appends)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM ended the work; `signum` is which (the exit code is 128 + signum)."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        """The shell's code for a process ended by this signal: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


_polled: list[bool] = []  # non-empty within `interrupts_polled`: the handler only records the signal
_raising: list[bool] = []  # non-empty within `interrupts_raise`: the signals received there are recorded


def _raise(signum: int, frame: object) -> None:
    _received.append(signum)
    if not _polled:
        raise Interrupted(signum)


@contextmanager
def interrupts_polled() -> Iterator[None]:
    """Within the block, an interrupting signal is only recorded, for the code that runs there
    to poll `received()` and stop (a solver's iteration callback); `Interrupted` is raised
    when the block ends. For a library that would catch the exception (and print it).
    """
    _polled.append(True)
    try:
        yield
    finally:
        _polled.pop()
    check()


def received() -> int | None:
    """The first interrupting signal received since `interrupts_raise`, or None."""
    return _received[0] if _received else None


def check() -> None:
    """Raise `Interrupted` when an interrupting signal was received (after a library call that
    may have caught the exception its handler raised).
    """
    signum = received()
    if signum is not None:
        raise Interrupted(signum)


@contextmanager
def interrupts_raise() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM raise `Interrupted` in the main thread (also a
    SIGINT that a background shell job inherited ignored); the handlers before are restored
    after, and the signals received are forgotten (the `Interrupted` raised carries its own), so a
    later call in the same process (a library caller that went on) is not stopped by them.
    Elsewhere than the main thread, nothing changes.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received.clear()
    previous = {s: signal.signal(s, _raise) for s in INTERRUPTS}
    _raising.append(True)
    try:
        yield
    finally:
        _raising.pop()
        for s, handler in previous.items():
            signal.signal(s, handler)
        _received.clear()


@contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the few instructions of the block (a folder swap), then
    raise `Interrupted` for the first that came.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: got.append(signum)) for s in INTERRUPTS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if got:
        if _raising:  # recorded for the enclosing `interrupts_raise` block only (it forgets them at its end)
            _received.extend(got)
        raise Interrupted(got[0])


@contextmanager
def _held_while_forking() -> Iterator[None]:
    """Block SIGINT and SIGTERM in this thread while it forks: a child starts with them
    blocked and unblocks them once its own handlers are set (`_child_start`), so it never
    runs the parent's handler; the parent gets a signal that came meanwhile afterwards.
    """
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, INTERRUPTS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def end_with_parent(parent: int) -> None:
    """In a child just forked from `parent` (a pid): end it when the parent ends, however the
    parent ends (`kill -9` included). Linux: the kernel sends SIGKILL (PR_SET_PDEATHSIG);
    elsewhere a daemon thread polls the parent every PARENT_POLL_S.
    """
    armed = False
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            armed = ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent:  # the parent ended before the request took hold
        os._exit(1)
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _watch_parent(parent: int) -> None:
    import time

    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def _child_start(parent: int, initializer: Callable[..., Any] | None, initargs: tuple[Any, ...]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the parent stops us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's (or anyone's) SIGTERM ends us silently
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, INTERRUPTS)
    end_with_parent(parent)
    if initializer is not None:
        initializer(*initargs)


def fork_available() -> bool:
    """Can worker processes be forked here (not on Windows)?"""
    return "fork" in multiprocessing.get_all_start_methods()


def forked_pool(workers: int, initializer: Callable[..., Any] | None = None, initargs: tuple[Any, ...] = (),
                start: Callable[[], Any] | None = int) -> ProcessPoolExecutor:
    """A pool of `workers` forked processes that end with this one (see the module's
    docstring); `initializer(*initargs)` runs in each first. `start` (a picklable call) is
    submitted at once, so that the processes fork now (None: at the first submit).
    """
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"), initializer=_child_start,
                               initargs=(os.getpid(), initializer, initargs))
    if start is not None:
        with _held_while_forking():
            pool.submit(start)
    return pool


def submit_forking(pool: ProcessPoolExecutor, fn: Callable[..., Any], *args: Any) -> Any:
    """`pool.submit(fn, *args)` with the interrupts held while it may fork the pool's processes."""
    with _held_while_forking():
        return pool.submit(fn, *args)


def stop(pool: ProcessPoolExecutor) -> None:
    """End the pool's processes now (unfinished work is lost) and shut it down."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


@contextmanager
def stopped_with(pool: ProcessPoolExecutor) -> Iterator[ProcessPoolExecutor]:
    """Use `pool` in the block; shut it down after, and when the block fails (an interrupt
    included) end its processes first, so that the failure is not held up by their work.
    A pool broken by the same interrupt (its processes got the signal too) raises
    `Interrupted`, not `BrokenProcessPool`.
    """
    try:
        yield pool
    except BrokenProcessPool:
        stop(pool)
        check()
        raise
    except BaseException:
        stop(pool)
        raise
    pool.shutdown(wait=True)


def umask() -> int:
    """The process's umask (read without changing it where /proc says it; else set and put back)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def follow_umask(path: Path, folder: bool) -> None:
    """Give `path` the mode a plain `mkdir` or `open` would have given it (0777 or 0666 less
    the umask): for what `tempfile` made private (0700 / 0600) before it takes its final name.
    """
    os.chmod(path, (0o777 if folder else 0o666) & ~umask())


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """The BLAS libraries NumPy and SciPy load (OpenBLAS, MKL) run on one thread inside the
    block, whatever OPENBLAS_NUM_THREADS says: a sum split over threads adds in another
    order, and on a task whose Eq. 13 or sweep passes near a tie (two stiffnesses equal) the
    last bits decide the result. With it, the CLI and the API, with any thread setting,
    compute the same joints.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield

