"""Nothing late (issue 34): SIGINT, SIGTERM and `kill -9` of a real `gcss optimize` in its
global search and in its whole-path problem (IPOPT), with forked searches and writers running."""

from __future__ import annotations

import copy
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.cases import FAST_LINE_TASK
from tests.conftest import invoke
from tests.test_outputs_safety import leftovers, snapshot, write

# 12 waypoints of the fast line, two searches side by side: the sweep misses, so the global
# searches run (the second in a forked process), then the whole-path problem, each for seconds
LONG_TASK = copy.deepcopy(FAST_LINE_TASK)
LONG_TASK["trajectory"]["samples"] = 12
LONG_TASK["solver"] = {"searches": 2, "maxiter": 50}
STAGES = {"global search": "global search", "whole-path problem": "whole-path problem, axis held exactly"}
IN_STAGE_S = 0.5  # how long after a stage's log line the signal comes: inside the stage's work
HONOURED_WITHIN_S = 1.0


@pytest.fixture
def earlier(tmp_path, runner):
    """An earlier output folder (of a small task), a long task to rerun into it, and a snapshot."""
    out = tmp_path / "out"
    r = invoke(runner, "optimize", write(tmp_path), "-o", out, "--no-plots", "--no-recording", "-q")
    assert r.exit_code == 0, r.stdout + r.stderr
    task = tmp_path / "long.yaml"
    task.write_text(yaml.safe_dump(LONG_TASK))
    return task, out, snapshot(out)


def start_until(task: Path, out: Path, stage: str) -> tuple[subprocess.Popen, str]:
    """`gcss optimize` (plots and recording on, so the writers run too) until the log says
    `stage` started; then IN_STAGE_S more."""
    exe = Path(sys.executable).with_name("gcss")
    proc = subprocess.Popen([str(exe), "optimize", str(task), "-o", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=task.parent)
    seen = ""
    while STAGES[stage] not in seen:
        line = proc.stderr.readline()
        if not line:
            proc.kill()
            pytest.fail(f"the run ended before its {stage}: {seen}")
        seen += line
    time.sleep(IN_STAGE_S)
    assert proc.poll() is None, f"the run ended during its {stage}: {seen}"
    return proc, seen


def descendants(pid: int) -> set[int]:
    """The processes below `pid` (children, theirs, ...), from /proc."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - found
        found |= frontier
    return found


def running(pids: set[int]) -> set[int]:
    """Those of `pids` that still run (a zombie has ended)."""
    alive = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(p)
    return alive


needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")


@pytest.mark.slow
@needs_proc
@pytest.mark.parametrize("stage", list(STAGES))
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_ends_the_run_at_once_and_keeps_the_earlier_folder(earlier, stage, signum):
    """Within HONOURED_WITHIN_S of the signal the run has said so and every child has ended
    (the process's own exit then takes Python's shutdown, about 0.3 s here when the machine
    is not shared); exit 128 + the signal, one line, the earlier folder byte-identical."""
    task, out, before = earlier
    proc, seen = start_until(task, out, stage)
    children = descendants(proc.pid)
    assert children, "no forked search or writer to end"
    t0 = time.perf_counter()
    proc.send_signal(signum)
    said = still_running = None
    for line in proc.stderr:  # until the process closes it
        seen += line
        if said is None and line.startswith("error:"):
            said, still_running = time.perf_counter() - t0, running(children)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 128 + signum, seen
    assert "Traceback" not in seen and "Exception" not in seen and "CasADi" not in seen, seen
    assert seen.splitlines()[-1].endswith("earlier outputs were left as they were"), seen
    assert " done" not in seen, seen  # the progress log does not call an interrupted run done
    assert snapshot(out) == before
    assert leftovers(out.parent) == []
    assert said is not None and said <= HONOURED_WITHIN_S, f"the run said it stopped {said} s after the signal"
    assert still_running == set()  # the forked search and the writers had ended by then


@pytest.mark.slow
@needs_proc
@pytest.mark.parametrize("stage", list(STAGES))
def test_kill_9_leaves_no_process_behind(earlier, stage):
    task, out, before = earlier
    proc, _ = start_until(task, out, stage)
    children = descendants(proc.pid)
    assert children, "no forked search or writer to end"
    proc.kill()
    proc.wait(timeout=10)
    deadline = time.monotonic() + 2.0
    while running(children) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert running(children) == set()
    assert snapshot(out) == before


def test_a_caught_signal_does_not_stop_the_next_call_in_the_process():
    """A library caller catches the `Interrupted` of a signal (inside gcss's handler block, or
    inside a deferred folder swap outside it) and goes on: nothing of the signal is left for
    the next solve to find (`host.received()` is what IPOPT's callback polls)."""
    import os

    from gcss_cli import host

    with pytest.raises(host.Interrupted), host.interrupts_raise():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1.0)  # the handler raises here
    assert host.received() is None
    with pytest.raises(host.Interrupted), host.interrupts_deferred():
        os.kill(os.getpid(), signal.SIGTERM)
    assert host.received() is None
    host.check()  # raises nothing
