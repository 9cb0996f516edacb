"""Nothing lost (issue 4): interrupted runs, --no-overwrite, damaged output folders, determinism."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.conftest import invoke
from tests.test_task_errors import base_task, flat

FILES = ("task.yaml", "joints.csv", "stiffness.csv", "result.npz", "report.json")


def write(folder: Path, **trajectory) -> Path:
    data = base_task()
    data["trajectory"].update(trajectory)
    path = folder / "task.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def optimize(runner, task, out, *extra):
    return invoke(runner, "optimize", task, "-o", out, "--no-plots", "--no-recording", "-q", *extra)


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def leftovers(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if ".tmp-" in p.name or ".old-" in p.name]


@pytest.fixture
def previous(tmp_path, runner):
    """A task and a complete earlier output folder of it."""
    task = write(tmp_path)
    out = tmp_path / "out"
    r = optimize(runner, task, out)
    assert r.exit_code == 0, r.stdout + r.stderr
    return task, out, snapshot(out)


# --- interrupted runs keep the previous result -------------------------------------------------------------

def test_keyboard_interrupt_while_optimising(previous, runner, monkeypatch):
    from gcss_cli.api import pipeline

    task, out, before = previous

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "optimize", interrupted)
    r = optimize(runner, task, out)
    assert r.exit_code == 130
    assert "interrupted" in r.stderr and "Traceback" not in r.stderr
    assert snapshot(out) == before
    assert leftovers(out.parent) == []


def test_keyboard_interrupt_while_writing(previous, runner, monkeypatch):
    from gcss_cli.output import files as outputs

    task, out, before = previous
    real = outputs.write_core

    def half_written(run, folder):
        real(run, folder)
        (folder / "joints.csv").write_text("t,broken\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(outputs, "write_core", half_written)
    r = optimize(runner, task, out)
    assert r.exit_code == 130
    assert snapshot(out) == before
    assert leftovers(out.parent) == []


def test_disk_error_while_writing_is_exit_2_and_keeps_previous(previous, runner, monkeypatch):
    from gcss_cli.output import files as outputs

    task, out, before = previous

    def disk_full(run, folder):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(outputs, "write_core", disk_full)
    r = optimize(runner, task, out)
    assert r.exit_code == 2, r.stdout + r.stderr
    assert "No space left" in r.stderr and "nothing was replaced" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1  # however long the path, not wrapped: it can be copied
    assert snapshot(out) == before
    assert leftovers(out.parent) == []


def test_bad_input_keeps_previous(previous, runner):
    task, out, before = previous
    task.write_text(task.read_text().replace("samples: 6", "samples: x"))
    r = optimize(runner, task, out)
    assert r.exit_code == 2
    assert snapshot(out) == before


def test_rerun_replaces_the_folder_whole(previous, runner):
    """What gcss wrote there (an older `gcss simulate`'s files too) is replaced whole."""
    task, out, _ = previous
    (out / "simulation.json").write_text("{}")  # an older `gcss simulate` of the earlier result
    (out / "plots").mkdir()
    (out / "plots" / "simulation_tracking.png").write_bytes(b"png")
    (out / ".report.json.tmp-123").write_text("")  # a killed atomic write
    write(task.parent, samples=7)
    r = optimize(runner, task, out)
    assert r.exit_code in (0, 1), r.stdout + r.stderr
    assert not (out / "simulation.json").exists() and not (out / "plots").exists()
    assert all((out / f).exists() for f in FILES)
    assert len((out / "joints.csv").read_text().splitlines()) == 8
    assert leftovers(out.parent) == []


def test_files_gcss_did_not_write_are_never_deleted(previous, runner):
    """A user's notes in an earlier output folder: the rerun refuses (exit 2), names them, keeps everything."""
    task, out, _ = previous
    (out / "notes.txt").write_text("my notes")
    (out / "plots").mkdir()
    (out / "plots" / "sketch.png").write_bytes(b"mine")
    before = snapshot(out)
    r = optimize(runner, task, out)
    assert r.exit_code == 2, r.stdout + r.stderr
    assert "notes.txt" in r.stderr and "plots/sketch.png" in r.stderr and "did not write" in r.stderr
    assert snapshot(out) == before


def test_staging_folder_of_a_killed_run_is_removed_by_the_next_run(tmp_path, runner):
    """`kill -9` while the outputs are staged leaves `.out.tmp-PID-*`; the next run into `out`
    removes it once that process is gone, and leaves one that a live process owns."""
    out = tmp_path / "out"
    script = ("import sys, time; from pathlib import Path; from gcss_cli.output.files import staged_folder\n"
              "with staged_folder(Path(sys.argv[1])) as tmp:\n"
              "    (tmp / 'joints.csv').write_bytes(b'x' * 100000)\n"
              "    print(tmp, flush=True)\n"
              "    time.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, "-c", script, str(out)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    staged = Path(proc.stdout.readline().strip())
    proc.kill()  # SIGKILL: no cleanup runs
    proc.wait(timeout=30)
    proc.stdout.close()
    assert staged.is_dir() and staged.name.startswith(f".out.tmp-{proc.pid}-")
    live = tmp_path / f".out.tmp-{os.getpid()}-inuse"  # owned by a running process: this one
    live.mkdir()
    r = optimize(runner, write(tmp_path), out)
    assert r.exit_code == 0, r.stdout + r.stderr
    assert not staged.exists()
    assert live.is_dir()
    assert sorted(leftovers(tmp_path)) == [live.name]


def test_sigint_to_a_real_process_keeps_previous(tmp_path, runner):
    """Ctrl-C in a terminal: a long run gets SIGINT mid-way; the earlier folder stays, no temp folder."""
    out = tmp_path / "out"
    small = write(tmp_path)
    assert optimize(runner, small, out).exit_code == 0
    before = snapshot(out)
    long = tmp_path / "long.yaml"
    data = base_task()
    data["trajectory"].update(samples=20000, start=[0.45, -0.15, 0.3], end=[0.45, 0.15, 0.3])
    long.write_text(yaml.safe_dump(data))
    exe = Path(sys.executable).with_name("gcss")
    proc = subprocess.Popen([str(exe), "optimize", str(long), "-o", str(out), "--no-plots", "--no-recording"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = ""
    # off a terminal the stages are logged on stderr: interrupt once the baseline IK runs (it
    # takes seconds for these 20000 waypoints)
    while "baseline IK" not in seen:
        line = proc.stderr.readline()
        assert line, f"the run ended before its baseline IK: {seen}"
        seen += line
    assert proc.poll() is None, "the run finished before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
        err = seen + err
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert snapshot(out) == before
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("delay_s", [0.3, 0.45, 0.7])
def test_sigint_during_start_up_is_one_line(tmp_path, delay_s):
    """Ctrl-C while the command still imports (the solver's libraries, the workers forking):
    exit 130 with the one line, not the warnings or the traceback of a library imported a
    second time."""
    exe = Path(sys.executable).with_name("gcss")
    proc = subprocess.Popen([str(exe), "optimize", str(write(tmp_path)), "-o", str(tmp_path / "out")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    if proc.returncode in (0, 1):  # this machine was done before the signal came
        return
    lines = [line for line in out.splitlines() if not line.startswith("gcss [")]  # the stage log
    assert proc.returncode in (130, -signal.SIGINT), out
    # nothing at all where the signal came before the command's own handler (Python's start-up)
    assert lines in ([], ["error: interrupted; earlier outputs were left as they were"]), out


def test_output_folder_follows_the_umask(tmp_path, runner):
    """The folder, plots/ and every file (the plots and the recording, written by the
    workers, included) get the mode of a plain mkdir and open: 0777 / 0666 less the umask
    (here 027: 750 and 640; tests/test_simulate.py has 022 and simulate's files)."""
    out = tmp_path / "out"
    mask = 0o027
    previous = os.umask(mask)
    try:
        r = invoke(runner, "optimize", write(tmp_path), "-o", out, "-q")
    finally:
        os.umask(previous)
    assert r.exit_code == 0, r.stdout + r.stderr
    paths = [out, *out.rglob("*")]
    assert out / "plots" / "axis_error.png" in paths and out / "recording.rrd" in paths
    wrong = {str(p): oct(p.stat().st_mode & 0o777) for p in paths
             if p.stat().st_mode & 0o777 != (0o777 if p.is_dir() else 0o666) & ~mask}
    assert wrong == {}


def test_staged_folder_swap_defers_sigint(tmp_path):
    """A SIGINT arriving during the rename pair is delivered after it: the target is never missing."""
    from gcss_cli.output import files as outputs

    target = tmp_path / "out"
    target.mkdir()
    (target / "task.yaml").write_text("old")
    real_rename = os.rename
    calls = []

    def rename(a, b):
        calls.append((a, b))
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # between moving the old folder away and the new one in
        real_rename(a, b)

    with pytest.raises(KeyboardInterrupt), pytest.MonkeyPatch.context() as mp:
        mp.setattr(outputs.os, "rename", rename)
        with outputs.staged_folder(target) as tmp:
            (tmp / "task.yaml").write_text("new")
    assert (target / "task.yaml").read_text() == "new"
    assert leftovers(tmp_path) == []


ABORT_WHILE_A_JOB_IS_SENT = """
import time
import numpy as np
from gcss_cli.output.writers import Writers
writers = Writers(plots=True, recording=False)
writers.start(recording=True)  # forked after the plots worker, as in gcss optimize
# more than a pipe holds, sent while the plots worker is still importing matplotlib
writers.prepare({"position": np.zeros((100_000, 3)), "joint_names": np.array(["j1"])})
time.sleep(0.05)
t0 = time.perf_counter()
writers.close(abort=True)
print(f"closed in {time.perf_counter() - t0:.2f} s")
"""


def test_aborting_the_writers_while_a_job_is_sent_to_them_ends_at_once(tmp_path):
    """Ctrl-C while a large job is still being written to a worker that is importing: every
    worker is killed before any pool is shut down, so closing does not wait for the job."""
    res = subprocess.run([sys.executable, "-c", ABORT_WHILE_A_JOB_IS_SENT], check=False, cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert float(res.stdout.split()[2]) < 5.0, res.stdout


# --- --no-overwrite and folders that must not be replaced ---------------------------------------------------

def test_no_overwrite_refuses_before_computing(previous, runner, monkeypatch):
    from gcss_cli.api import pipeline

    task, out, before = previous

    def must_not_run(*a, **k):
        raise AssertionError("computed although --no-overwrite refuses")

    monkeypatch.setattr(pipeline, "run", must_not_run)
    r = optimize(runner, task, out, "--no-overwrite")
    assert r.exit_code == 2, r.stdout + r.stderr
    assert "--no-overwrite" in r.stderr and flat(str(out)) in flat(r.stderr)
    assert snapshot(out) == before


def test_no_overwrite_runs_when_folder_is_new(tmp_path, runner):
    r = optimize(runner, write(tmp_path), tmp_path / "fresh", "--no-overwrite")
    assert r.exit_code == 0, r.stdout + r.stderr


def test_refuses_to_replace_a_folder_that_is_not_gcss_output(tmp_path, runner):
    task = write(tmp_path)
    precious = tmp_path / "home"
    precious.mkdir()
    (precious / "thesis.tex").write_text("years of work")
    r = optimize(runner, task, precious)
    assert r.exit_code == 2
    assert "holds no gcss output" in r.stderr
    assert (precious / "thesis.tex").read_text() == "years of work"


def test_refuses_the_working_folder(tmp_path, runner, monkeypatch):
    task = write(tmp_path)
    monkeypatch.chdir(tmp_path)
    r = optimize(runner, task, Path("."))
    assert r.exit_code == 2
    assert "working folder" in r.stderr
    assert task.exists()


def test_output_path_is_a_file(tmp_path, runner):
    task = write(tmp_path)
    (tmp_path / "afile").write_text("x")
    r = optimize(runner, task, tmp_path / "afile")
    assert r.exit_code == 2 and "not a folder" in r.stderr


# --- verify on damaged folders --------------------------------------------------------------------------------

def damage(out: Path, how: str) -> str:
    """Damage one file; return the file's name."""
    if how == "missing joints":
        (out / "joints.csv").unlink()
        return "joints.csv"
    if how == "truncated joints":
        text = (out / "joints.csv").read_bytes()
        (out / "joints.csv").write_bytes(text[: len(text) // 2])
        return "joints.csv"
    if how == "joints rows cut":
        lines = (out / "joints.csv").read_text().splitlines()
        (out / "joints.csv").write_text("\n".join(lines[:3]) + "\n")
        return "joints.csv"
    if how == "empty joints":
        (out / "joints.csv").write_text("")
        return "joints.csv"
    if how == "missing task":
        (out / "task.yaml").unlink()
        return "task.yaml"
    if how == "truncated task":
        text = (out / "task.yaml").read_text()
        (out / "task.yaml").write_text(text[: len(text) // 3])
        return "task.yaml"
    if how == "truncated stiffness":
        text = (out / "stiffness.csv").read_bytes()
        (out / "stiffness.csv").write_bytes(text[: len(text) // 2])
        return "stiffness.csv"
    if how == "truncated npz":
        text = (out / "result.npz").read_bytes()
        (out / "result.npz").write_bytes(text[:100])
        return "result.npz"
    raise ValueError(how)


def test_joints_csv_error_counts_lines_and_waypoints_like_the_other_messages(previous, runner):
    """Lines from 1 (the header is line 1), waypoints from 0, in every message."""
    _, out, _ = previous
    lines = (out / "joints.csv").read_text().splitlines()
    lines[4] = lines[4].replace(",", ",x", 1)  # waypoint 3
    (out / "joints.csv").write_text("\n".join(lines) + "\n")
    r = invoke(runner, "verify", out)
    assert r.exit_code == 2, r.stdout + r.stderr
    assert "line 5 (waypoint 3)" in r.stderr


@pytest.mark.parametrize("how", ["missing joints", "truncated joints", "joints rows cut", "empty joints",
                                 "missing task", "truncated task", "truncated stiffness", "truncated npz"])
def test_verify_unreadable_file_is_exit_2(previous, runner, how):
    _, out, _ = previous
    name = damage(out, how)
    r = invoke(runner, "verify", out)
    assert r.exit_code == 2, r.stdout + r.stderr
    assert name in r.stderr and "Traceback" not in r.stderr


def _edit_joint(out: Path):
    lines = (out / "joints.csv").read_text().splitlines()
    cells = lines[3].split(",")
    cells[2] = repr(float(cells[2]) + 0.2)
    lines[3] = ",".join(cells)
    (out / "joints.csv").write_text("\n".join(lines) + "\n")


def _edit_stiffness(out: Path):
    lines = (out / "stiffness.csv").read_text().splitlines()
    cells = lines[2].split(",")
    cells[1] = "45.0"
    lines[2] = ",".join(cells)
    (out / "stiffness.csv").write_text("\n".join(lines) + "\n")


EDITS = {
    "joint value edited": (_edit_joint, ["position_error_m", "result_npz_matches"]),
    "stiffness row edited": (_edit_stiffness, ["stiffness_csv_matches"]),
    "task alpha edited": (lambda out: (out / "task.yaml").write_text(
        (out / "task.yaml").read_text().replace("alpha: 10", "alpha: 5")), ["stiffness_csv_matches"]),
    "stiffness.csv missing": (lambda out: (out / "stiffness.csv").unlink(), ["outputs_complete", "stiffness.csv"]),
    "result.npz missing": (lambda out: (out / "result.npz").unlink(), ["outputs_complete", "result.npz"]),
    "report.json truncated": (lambda out: (out / "report.json").write_text('{"checks": ['),
                              ["report_json_readable", "report.json"]),
}


@pytest.mark.parametrize("case", sorted(EDITS))
def test_verify_edited_folder_fails_checks(previous, runner, case):
    _, out, _ = previous
    edit, expected = EDITS[case]
    edit(out)
    r = invoke(runner, "verify", out)
    assert r.exit_code == 1, r.stdout + r.stderr
    for e in expected:
        assert e in r.stdout, r.stdout
    rep = json.loads((out / "report.json").read_text())
    assert rep["passed"] is False


def test_verify_untouched_folder_passes(previous, runner):
    _, out, _ = previous
    r = invoke(runner, "verify", out)
    assert r.exit_code == 0, r.stdout + r.stderr


def test_verify_missing_folder(tmp_path, runner):
    r = invoke(runner, "verify", tmp_path / "nope")
    assert r.exit_code == 2 and "not found" in r.stderr


# --- determinism and provenance -------------------------------------------------------------------------------

def test_same_task_gives_bit_identical_joints(tmp_path, runner):
    task = write(tmp_path)
    for name in ("a", "b"):
        r = optimize(runner, task, tmp_path / name)
        assert r.exit_code == 0, r.stdout + r.stderr
    a, b = (tmp_path / "a"), (tmp_path / "b")
    assert (a / "joints.csv").read_bytes() == (b / "joints.csv").read_bytes()
    assert (a / "stiffness.csv").read_bytes() == (b / "stiffness.csv").read_bytes()
    assert (a / "task.yaml").read_bytes() == (b / "task.yaml").read_bytes()
    ra, rb = (json.loads((d / "report.json").read_text()) for d in (a, b))
    assert ra["task_sha256"] == rb["task_sha256"]
    assert np.array_equal(np.load(a / "result.npz")["q"], np.load(b / "result.npz")["q"])


def test_report_records_versions_and_task_hash(previous):
    from gcss_cli import __version__

    _, out, _ = previous
    rep = json.loads((out / "report.json").read_text())
    assert rep["gcss_version"] == __version__
    for dep in ("python", "numpy", "scipy", "pin", "pydantic"):
        assert rep["dependencies"].get(dep), dep
    # the hash is of the task as run, i.e. of DIR/task.yaml
    as_run = yaml.safe_load((out / "task.yaml").read_text())
    assert rep["task_sha256"] == hashlib.sha256(json.dumps(as_run, sort_keys=True).encode()).hexdigest()


def test_task_as_run_reproduces(previous, runner, tmp_path):
    _, out, _ = previous
    again = tmp_path / "again"
    shutil.copy(out / "task.yaml", tmp_path / "as_run.yaml")
    r = optimize(runner, tmp_path / "as_run.yaml", again)
    assert r.exit_code == 0, r.stdout + r.stderr
    assert (again / "joints.csv").read_bytes() == (out / "joints.csv").read_bytes()


# --- numerics at the edges ------------------------------------------------------------------------------------

def test_stretched_arm_gives_finite_numbers(tmp_path):
    """Near-singular configurations (arm stretched up / forward): every reported figure stays finite."""
    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.core.evaluate import evaluate
    from gcss_cli.model import ellipse

    _, _, res = load_and_resolve(write(tmp_path))
    q = np.tile(res.arm.q0, (res.path.n, 1))
    q[0] = [0, 0, 0, -0.0698, 0, 0, 0]  # straight up, elbow at its limit
    q[1] = [0, 1.5, 0, -0.0698, 0, -0.0175, 0]  # stretched forward
    q[2] = np.clip(np.zeros(7), res.arm.lower, res.arm.upper)
    for space in ("xy", "xyz"):
        res.sel = ellipse.selection(space)
        res.desired = np.tile(np.eye(res.sel.shape[0])[0], (res.path.n, 1))
        for kj in (np.array([1200, 20, 1200, 20, 250, 20, 20], float), np.full(7, 1e-6), np.full(7, 1e12)):
            ev = evaluate(res, q, kj)
            for name in ("theta_deg", "axis_error_deg", "beta", "ratio", "lambda_max", "lambda_min", "objective",
                         "major_axis", "stiffness"):
                assert np.all(np.isfinite(getattr(ev, name))), (space, kj[0], name)
            summary = ev.summary()
            assert isinstance(summary["singular_waypoints"], list)
            json.dumps(summary, allow_nan=False)
