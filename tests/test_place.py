"""gcss place: moved tasks, the grid, and studies on a local cluster and on a separate
Dask scheduler and worker (killed mid-way and resumed)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from gcss_cli.api.pipeline import load_and_resolve
from gcss_cli.errors import TaskError
from gcss_cli.study.grid import grid, moved_task
from gcss_cli.study.rows import COLUMNS
from gcss_cli.task.schema import task_from_dict

ROOT = Path(__file__).resolve().parents[1]
KJ_PAPER = [1200, 20, 1200, 20, 250, 20, 20]


def small_task(placement: dict, trajectory: dict | None = None) -> dict:
    """A 12-waypoint perpendicular bolt-like task, greedy (the optimiser's quality is not tested here)."""
    return {
        "name": "small",
        "robot": {"name": "panda", "q0": [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]},
        "trajectory": trajectory or {"type": "line", "start": [0.45, -0.1, 0.3], "end": [0.45, 0.1, 0.3],
                                     "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 12, "duration": 3.0},
        "constraints": {"pose": ["x", "y", "z", "rx", "ry"]},
        "stiffness": {"mode": "perpendicular", "alpha": 10, "space": "xy", "joint": KJ_PAPER},
        "solver": {"strategy": "greedy"},
        "verify": {"max_axis_error_deg": 0.1},
        "placement": placement,
    }


def resolved_of(d: dict, tmp_path: Path):
    return load_and_resolve(d, base_dir=tmp_path)[2]


def loaded_of(d: dict, tmp_path: Path):
    task, _, res = load_and_resolve(d, base_dir=tmp_path)
    return task, res


@pytest.mark.parametrize("trajectory", [
    None,
    {"type": "polyline", "points": [[0.4, -0.1, 0.3], [0.5, 0.0, 0.35], [0.45, 0.1, 0.3]], "samples": 9},
    # a tilted circle: its angle 0 follows the plane's basis, which does not turn with the normal
    {"type": "circle", "center": [0.45, 0.0, 0.35], "radius": 0.05, "normal": [0.3, 0.2, 1.0],
     "start_angle_deg": 20, "sweep_deg": 120, "samples": 9, "orientation": {"rpy_deg": [170, 10, 5]}},
    # no orientation and no start: both come from q0's pose and must move with the path
    {"type": "line", "offset": [0.0, 0.1, 0.0], "samples": 5},
])
def test_moved_path_is_the_path_moved_rigidly(trajectory, tmp_path):
    pivot = [0.4, 0.05, 0.0]
    d = small_task({"x": [0.05], "y": [-0.02], "z": [0.01], "rotation_deg": [0, 35], "pivot": pivot}, trajectory)
    task, res = loaded_of(d, tmp_path)
    (still, turned) = grid(task.placement)
    rz = Rotation.from_euler("z", 35, degrees=True).as_matrix()
    offset = np.array([0.05, -0.02, 0.01])
    moved = resolved_of(moved_task(task, res, turned), tmp_path)
    want = np.asarray(pivot) + (res.path.position - pivot) @ rz.T + offset
    np.testing.assert_allclose(moved.path.position, want, atol=1e-12)
    np.testing.assert_allclose(moved.path.rotation, rz @ res.path.rotation, atol=1e-12)
    np.testing.assert_allclose(moved.desired_world, res.desired_world @ rz.T, atol=1e-9)
    shifted = resolved_of(moved_task(task, res, still), tmp_path)
    np.testing.assert_allclose(shifted.path.position, res.path.position + offset, atol=1e-12)
    np.testing.assert_array_equal(shifted.path.rotation, res.path.rotation)


def test_the_original_placement_keeps_every_number(tmp_path):
    d = small_task({"x": [-0.1, 0.0]})
    task, res = loaded_of(d, tmp_path)
    original = next(p for p in grid(task.placement) if p.is_original)
    m = moved_task(task, res, original)
    assert m["trajectory"] == task_from_dict(d).model_dump(mode="json", exclude_none=True)["trajectory"]
    assert "placement" not in m


def test_grid_order_and_ranges():
    d = small_task({"x": {"min": -0.1, "max": 0.1, "step": 0.05}, "y": [0, 0.2], "rotation_deg": [0, 30],
                    "settings": [{"name": "stiff", "joint": [500] * 7}, {"alpha": 5}]})
    places = grid(task_from_dict(d).placement)
    assert len(places) == 5 * 2 * 2 * 2
    assert [p.index for p in places] == list(range(40))
    assert [p.offset[0] for p in places[:5]] == [-0.1, -0.05, 0.0, 0.05, 0.1]  # max included, no 0.1000…02
    assert places[5].offset[1] == 0.2 and places[10].rotation_deg == 30.0
    assert {p.setting_name for p in places[:20]} == {"stiff"} and places[20].setting_name == "setting 1"


def test_settings_replace_the_stiffness_keys(tmp_path):
    d = small_task({"settings": [{"joint_bounds": [10, 2000]}, {"mode": "along", "joint": [300] * 7}]})
    d["stiffness"].pop("joint", None)
    d["stiffness"]["joint_bounds"] = [1, 5000]
    task, res = loaded_of(d, tmp_path)
    a, b = (moved_task(task, res, p)["stiffness"] for p in grid(task.placement))
    assert a["joint_bounds"] == [10, 2000] and "joint" not in a  # Eq. 13 chooses Kj within the new bounds
    assert b["joint"] == [300] * 7 and b["mode"] == "along" and "joint_bounds" not in b


@pytest.mark.parametrize("placement, field", [
    ({"x": {"min": 0, "max": 0.1}}, "placement.x"),
    ({"y": {"min": 0.2, "max": 0.1, "step": 0.05}}, "placement.y"),
    ({"z": {"values": [0.0], "step": 0.1}}, "placement.z"),
    ({"rotation_deg": [0, "a"]}, "placement.rotation_deg.values[1]"),
    ({"settings": [{"alpha": 0.5}]}, "placement.settings[0].alpha"),
    ({"settings": [{"joint_bounds": [5, 1]}]}, "placement.settings[0].joint_bounds"),
    ({"pivto": [0, 0, 0]}, "placement.pivto"),
])
def test_bad_placement_sections_name_the_field(placement, field):
    with pytest.raises(TaskError) as e:
        task_from_dict(small_task(placement), "t.yaml")
    assert any(p.field == field for p in e.value.problems), str(e.value)


def test_a_worker_loads_an_arm_once_and_keeps_each_tasks_q0(monkeypatch, tmp_path):
    from gcss_cli.model import robots

    monkeypatch.setattr(robots, "_arm_cache", None)
    fresh = robots.load_arm("panda")
    assert robots.load_arm("panda").model is not fresh.model  # off by default: every call loads
    robots.cache_arms()
    first = robots.load_arm("panda", q0=[0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
    second = robots.load_arm("panda")
    assert second.model is first.model
    np.testing.assert_array_equal(second.q0, fresh.q0)  # the default q0, not the previous task's
    np.testing.assert_array_equal(first.q0, [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
    assert robots.load_arm("panda", end_effector="panda_hand").model is not first.model  # another spec
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(fresh.urdf_path.read_text())
    one = robots.load_arm(urdf=urdf, locked_joints=["panda_finger_joint1", "panda_finger_joint2"])
    urdf.write_text(urdf.read_text().replace('name="panda"', 'name="panda2"', 1))
    os.utime(urdf, ns=(time.time_ns() + 10**9,) * 2)
    two = robots.load_arm(urdf=urdf, locked_joints=["panda_finger_joint1", "panda_finger_joint2"])
    assert two.model is not one.model and two.name == "panda2"  # an edited URDF is loaded again


# --- through the command line ------------------------------------------------------------------

def gcss(*args, cwd: Path, wait: bool = True):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-m", "gcss_cli.cli", *map(str, args)]
    if not wait:
        return subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, check=False, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def rows_of(folder: Path) -> list[list[str]]:
    """placements.csv without its timing column (the only one that may differ between runs)."""
    with (folder / "placements.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == COLUMNS
    return [r[:-1] for r in rows[1:]]


def test_setting_that_does_not_fit_the_robot_is_bad_input(tmp_path):
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(small_task({"settings": [{"joint": [100, 100, 100]}]})))
    r = gcss("place", "t.yaml", "-o", "study", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "placement.settings[0]" in r.stderr and "stiffness.joint" in r.stderr
    assert not (tmp_path / "study").exists()


def test_resume_refuses_rows_of_another_study(tmp_path):
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(small_task({"x": [0.0, 0.1]})))
    (tmp_path / "study").mkdir()
    (tmp_path / "study" / "study.json").write_text(json.dumps({"study_sha256": "an earlier grid"}))
    (tmp_path / "study" / "placements.csv").write_text(",".join(COLUMNS) + "\n")
    r = gcss("place", "t.yaml", "-o", "study", "--resume", cwd=tmp_path)
    assert r.returncode == 2 and "belongs to another study" in r.stderr, r.stderr


STUDY = {"x": [0.0, 1.0], "rotation_deg": [0, 60, 90]}  # x = 1 m is beyond the Panda's reach


@pytest.fixture(scope="module")
def local_study(tmp_path_factory):
    """The study on a LocalCluster of 2 workers: the rows the other runs must reproduce."""
    tmp = tmp_path_factory.mktemp("place")
    (tmp / "t.yaml").write_text(yaml.safe_dump(small_task(STUDY)))
    r = gcss("place", "t.yaml", "-o", "local", "--workers", "2", cwd=tmp)
    assert r.returncode in (0, 1), r.stderr
    return tmp, r


@pytest.mark.slow
def test_local_study_rows_best_folder_and_heat_map(local_study):
    tmp, r = local_study
    rows = rows_of(tmp / "local")
    col = {c: k for k, c in enumerate(COLUMNS)}
    assert [int(row[0]) for row in rows] == list(range(6))
    far = [row for row in rows if float(row[col["x_m"]]) == 1.0]
    assert len(far) == 3 and all(row[col["reachable"]] == "false" and "cannot be reached" in row[col["note"]]
                                 for row in far)
    near = [row for row in rows if row[col["reachable"]] == "true"]
    assert len(near) == 3
    study = json.loads((tmp / "local" / "study.json").read_text())
    best = study["best"]
    assert r.returncode == (0 if any(row[col["passed"]] == "true" for row in rows) else 1)
    assert best["axis_error_max_deg"] == min(float(row[col["axis_error_max_deg"]]) for row in near
                                             if row[col["passed"]] == rows[best["index"]][col["passed"]])
    # the best folder: verify recomputes the row's error from joints.csv, and its task.yaml reproduces it
    recorded = np.loadtxt(tmp / "local" / "best" / "stiffness.csv", delimiter=",", skiprows=1)
    assert recorded[:, 1].max() == pytest.approx(best["axis_error_max_deg"], abs=1e-9)
    v = gcss("verify", "local/best", cwd=tmp)
    assert v.returncode == (0 if best["passed"] else 1), v.stdout
    again = gcss("optimize", "local/best/task.yaml", "-o", "again", "--no-plots", "--no-recording", cwd=tmp)
    assert again.returncode == (0 if best["passed"] else 1), again.stderr
    assert (tmp / "again" / "joints.csv").read_bytes() == (tmp / "local" / "best" / "joints.csv").read_bytes()
    # its task.yaml is the path moved by the row's offset and rotation (about the line's middle)
    moved = yaml.safe_load((tmp / "local" / "best" / "task.yaml").read_text())["trajectory"]
    offset = np.array([float(rows[best["index"]][col[c]]) for c in ("x_m", "y_m", "z_m")])
    rz = Rotation.from_euler("z", float(rows[best["index"]][col["rotation_deg"]]), degrees=True).as_matrix()
    middle = np.array([0.45, 0.0, 0.3])
    for key, point in (("start", [0.45, -0.1, 0.3]), ("end", [0.45, 0.1, 0.3])):
        np.testing.assert_allclose(moved[key], middle + rz @ (np.array(point) - middle) + offset, atol=1e-12)
    png = (tmp / "local" / "placements.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_screened_study_gives_the_pass_fail_and_best_of_a_full_solve_of_each(local_study):
    """The default study (screened) against `--no-screen` (every placement solved in full):
    the same reachability, pass/fail and best placement; a row screened out fails when solved,
    above its bound; a row solved in both is the same row."""
    tmp, _ = local_study
    r = gcss("place", "t.yaml", "-o", "full", "--workers", "2", "--no-screen", "--no-plots", "--no-recording",
             cwd=tmp)
    assert r.returncode in (0, 1), r.stderr
    col = {c: k for k, c in enumerate(COLUMNS)}
    screened, full = rows_of(tmp / "local"), rows_of(tmp / "full")
    assert {row[col["screened"]] for row in full} <= {"solved", "unreachable"}
    assert {row[col["screened"]] for row in screened} >= {"bound_fails", "solved", "unreachable"}
    for a, b in zip(screened, full, strict=True):
        assert (a[col["reachable"]], a[col["passed"]]) == (b[col["reachable"]], b[col["passed"]])
        if a[col["screened"]] in ("bound_fails", "dominated"):
            assert b[col["passed"]] == "false" and float(b[col["axis_error_max_deg"]]) >= float(a[col["bound_max_deg"]])
        else:
            assert a == b
    best = [json.loads((tmp / d / "study.json").read_text())["best"] for d in ("local", "full")]
    assert best[0]["index"] == best[1]["index"] and best[0]["axis_error_max_deg"] == best[1]["axis_error_max_deg"]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A Dask scheduler and two worker processes (one `dask worker`), separate processes on the loopback interface."""
    tmp = tmp_path_factory.mktemp("cluster")
    dask = Path(sys.executable).with_name("dask")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    info = tmp / "scheduler.json"
    sched = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                              "--scheduler-file", info], env=env, cwd=tmp, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    worker = None
    try:
        deadline = time.monotonic() + 60
        address = None
        while address is None and time.monotonic() < deadline:
            try:  # the scheduler writes the file in steps: it may exist and still be empty
                address = json.loads(info.read_text())["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.1)
        assert address is not None, "the dask scheduler wrote no address within 60 s"
        worker = subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--nworkers", "2", "--no-dashboard",
                                   "--host", "127.0.0.1"], env=env, cwd=tmp, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        yield address
    finally:
        for p in (worker, sched):
            if p is not None:
                p.terminate()
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()


@pytest.mark.slow
def test_scheduler_study_gives_the_local_rows(local_study, cluster):
    tmp, _ = local_study
    r = gcss("place", "t.yaml", "-o", "remote", "--scheduler", cluster, "--no-plots", "--no-recording", cwd=tmp)
    assert r.returncode in (0, 1), r.stderr
    assert rows_of(tmp / "remote") == rows_of(tmp / "local")
    assert (tmp / "remote" / "best" / "joints.csv").read_bytes() == (tmp / "local" / "best" / "joints.csv").read_bytes()
    # the images and the recording were left out, as asked
    assert not (tmp / "remote" / "placements.png").exists() and "placements.png" not in r.stdout
    assert not (tmp / "remote" / "best" / "plots").exists() and not (tmp / "remote" / "best" / "recording.rrd").exists()


@pytest.mark.slow
def test_killed_study_resumes_to_the_same_rows(local_study, cluster):
    tmp, _ = local_study
    p = gcss("place", "t.yaml", "-o", "killed", "--scheduler", cluster, "--no-plots", "--no-recording", cwd=tmp,
             wait=False)
    csv_file = tmp / "killed" / "placements.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        if csv_file.exists() and len(csv_file.read_text().splitlines()) >= 2:  # header + a row
            break
        time.sleep(0.02)
    assert p.poll() is None, "the study ended before it could be killed"
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    kept = sum(len(row) == len(COLUMNS) - 1 for row in rows_of(tmp / "killed"))  # complete rows
    assert 1 <= kept < 6
    r = gcss("place", "t.yaml", "-o", "killed", "--scheduler", cluster, "--resume", "--no-plots", "--no-recording",
             cwd=tmp)
    assert r.returncode in (0, 1), r.stderr
    assert f"({kept} resumed)" in r.stdout, r.stdout
    assert rows_of(tmp / "killed") == rows_of(tmp / "local")


def test_example_study_is_valid_and_holds_its_own_placement(tmp_path):
    """tasks/placement/*.yaml: checked against the schema and the robot; the full studies
    take minutes (docs/placement.md gives their commands)."""
    examples = sorted((ROOT / "tasks" / "placement").glob("*.yaml"))
    assert examples
    for path in examples:
        task, _, res = load_and_resolve(path)
        places = grid(task.placement)
        assert len(places) >= 100 and sum(p.is_original for p in places) == len(task.placement.settings or [None])
        for p in places[:3] + places[-3:]:
            resolved_of(moved_task(task, res, p), tmp_path)
