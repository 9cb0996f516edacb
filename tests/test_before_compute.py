"""Every problem found before computing, each reported once and at once (issue 34)."""

from __future__ import annotations

import numpy as np
import yaml

from tests.conftest import invoke
from tests.test_task_errors import base_task, flat, run_bad, write


def test_text_for_a_number_is_refused_naming_the_field(runner, tmp_path):
    data = base_task()
    data["stiffness"]["alpha"] = "10"
    err = run_bad(runner, write(tmp_path, data), "stiffness.alpha", "expected a number", "'10'")
    assert err.count("stiffness.alpha") == 1


def test_text_in_joint_bounds_is_refused(runner, tmp_path):
    data = base_task()
    del data["stiffness"]["joint"]
    data["stiffness"]["joint_bounds"] = [20, "1200"]
    run_bad(runner, write(tmp_path, data), "stiffness.joint_bounds[1]", "expected a number")


def test_numbers_written_with_an_exponent_are_numbers(tmp_path):
    """PyYAML (YAML 1.1) reads `1e-8` as text; the task loader reads it as the number it is."""
    from gcss_cli.task.schema import load_task

    text = yaml.safe_dump(base_task(), sort_keys=False) + "solver: {ftol: 1e-8, ctol: 5E-7}\nverify: {max_position_error_m: +2e-4}\n"
    task, raw = load_task(write(tmp_path, text=text))
    assert task.solver.ftol == 1e-8 and task.solver.ctol == 5e-7 and task.verify.max_position_error_m == 2e-4
    assert isinstance(raw["solver"]["ftol"], float)
    # text that only looks like one stays text
    text = yaml.safe_dump(base_task(), sort_keys=False).replace("name: panda", "name: 1e5x")
    _, raw = load_task(write(tmp_path, text=text))
    assert raw["robot"]["name"] == "1e5x"


def test_every_bad_cell_of_a_csv_path_at_once(runner, tmp_path):
    (tmp_path / "path.csv").write_text("t,x,y,z\n0,0.45,-0.05,0.3\n1,0.45,-0.03,0.3\n2,nan,-0.01,0.3\n"
                                       "3,0.45,0.01,0.3\n4,0.45,,0.3\n5,0.45,0.05,0.3\n")
    data = base_task()
    data["trajectory"] = {"type": "csv", "file": "path.csv", "orientation": {"rpy_deg": [180, 0, 0]}}
    err = run_bad(runner, write(tmp_path, data), "line 4 (waypoint 2), column 'x': must be finite",
                  "line 6 (waypoint 4), column 'y': empty")
    assert flat(err).index("line4") < flat(err).index("line6")


def test_q0_in_degrees_gets_one_degrees_hint(runner, tmp_path):
    data = base_task()
    q0_rad = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
    data["robot"]["q0"] = [round(float(v), 2) for v in np.rad2deg(q0_rad)]
    err = run_bad(runner, write(tmp_path, data), "robot.q0", "degrees?")
    assert err.count("degrees?") == 1
    assert "outside the joint limits" in err and err.count("outside the joint limits") == 1


def test_q0_a_little_outside_is_not_called_degrees(runner, tmp_path):
    data = base_task()
    data["robot"]["q0"] = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 3.0]  # panda_joint7: ±2.8973
    err = run_bad(runner, write(tmp_path, data), "robot.q0[6]", "outside the joint limits")
    assert "degrees" not in err


# --- checks that used to be found only after computing ---------------------------------------------------

def ur10_controller_task() -> dict:
    """A UR10 task with a `controller:` section and no acceleration limits (none are published)."""
    return {"robot": {"name": "ur10"},
            "trajectory": {"type": "line", "start": [0.6, -0.1, 0.4], "end": [0.6, 0.1, 0.4],
                           "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 6, "duration": 2.0},
            "constraints": {"pose": ["x", "y", "z", "rx", "ry"]},
            "stiffness": {"mode": "along", "alpha": 10, "space": "xy", "joint": [500, 500, 500, 50, 50, 50]},
            "controller": {}}


def test_validate_finds_missing_controller_limits(runner, tmp_path):
    run_bad(runner, write(tmp_path, ur10_controller_task()), "controller.acceleration_limit",
            "no vendor-published acceleration limits")


def test_optimize_finds_missing_controller_limits_before_any_stage_computes(tmp_path):
    import pytest

    import gcss_cli as gcss

    stages: list[str] = []
    with pytest.raises(gcss.GcssError, match="controller.acceleration_limit"):
        gcss.optimize_task(ur10_controller_task(), progress=lambda stage, i, n: stages.append(stage))
    assert stages == ["resolve"]


def test_unwritable_output_folder_is_found_before_computing(runner, tmp_path):
    (tmp_path / "a-file").write_text("not a folder")
    task = write(tmp_path, base_task())
    r = invoke(runner, "optimize", task, "-o", tmp_path / "a-file" / "out", "--no-plots", "--no-recording")
    assert r.exit_code == 2, r.stdout + r.stderr
    assert "cannot write the output folder" in r.stderr and "baseline" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "task.yaml"]


def test_validate_checks_the_output_folder(runner, tmp_path):
    (tmp_path / "a-file").write_text("not a folder")
    data = base_task()
    data["output"] = str(tmp_path / "a-file" / "out")
    run_bad(runner, write(tmp_path, data), "output", "cannot write the output folder")


def placement_task(placement: dict) -> dict:
    data = base_task()
    data["placement"] = placement
    return data


def test_place_says_how_many_placements_before_starting(runner, tmp_path):
    """A CSV path is refused by the study (exit 2) after the count is said."""
    (tmp_path / "p.csv").write_text("t,x,y,z\n0,0.45,-0.05,0.3\n1,0.45,0.05,0.3\n")
    data = placement_task({"x": {"min": -0.1, "max": 0.1, "step": 0.1}, "y": [-0.05, 0.0, 0.05],
                           "rotation_deg": [0, 90], "settings": [{"name": "a"}, {"name": "b", "alpha": 5}]})
    data["trajectory"] = {"type": "csv", "file": "p.csv", "orientation": {"rpy_deg": [180, 0, 0]}}
    r = invoke(runner, "place", write(tmp_path, data), "-o", tmp_path / "study")
    assert r.exit_code == 2
    assert "36placements(x3×y3×rotation_deg2×settings2)toscreen,thensolve" in flat(r.stdout), r.stdout


def test_validate_gives_the_grid_size_and_the_placements_beyond_reach(runner, tmp_path):
    r = invoke(runner, "validate", write(tmp_path, placement_task({"x": [0.0, 0.1, 2.0]})))
    assert r.exit_code == 0, r.stderr
    assert "placement:3placements(x3);1movethepathbeyondthearm'sreach(placements2)" in flat(r.stdout), r.stdout


# --- the size guard -------------------------------------------------------------------------------------

def test_a_large_task_is_refused_before_computing_unless_told_to_go_ahead(runner, tmp_path):
    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.api.size import check_size

    data = base_task()
    data["trajectory"]["samples"] = 200_000
    r = invoke(runner, "optimize", write(tmp_path, data), "-o", tmp_path / "out", "--no-plots", "--no-recording")
    assert r.exit_code == 2
    text = flat(r.stderr)
    assert "trajectory.samples:200000waypoints:atleast~2.9minofcomputing,~0.96GBofmemoryand~0.46GB" in text, text
    assert "--yes" in text and "solver.time_limit_s" in text and "baseline" not in r.stderr
    assert not (tmp_path / "out").exists()
    task, _, res = load_and_resolve(data)
    assert check_size(res, task.trajectory, go_ahead=True).large
    data["solver"] = {"time_limit_s": 30}
    task, _, res = load_and_resolve(data)
    assert check_size(res, task.trajectory, go_ahead=False).seconds > 60


def test_an_ordinary_task_passes_the_size_guard():
    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.api.size import check_size

    task, _, res = load_and_resolve(base_task())
    assert not check_size(res, task.trajectory, go_ahead=False).large


# --- hints: keys valid for the task, no promise that does not hold --------------------------------------

def named_keys_invalid(text: str, trajectory) -> list[str]:
    """The `section.key` names in `text` that the task's schema does not take (the trajectory's
    keys are those of its type)."""
    import re

    from gcss_cli.task.schema import Task

    bad = []
    for section, key in re.findall(r"\b(robot|trajectory|constraints|stiffness|solver|verify|controller|placement)"
                                   r"\.([a-z_]+)", text):
        model = type(trajectory) if section == "trajectory" else Task.model_fields[section].annotation
        model = next(a for a in getattr(model, "__args__", (model,)) if hasattr(a, "model_fields"))
        if key not in model.model_fields:
            bad.append(f"{section}.{key}")
    return bad


def corner_hint_text(trajectory) -> str:
    """What `gcss optimize` prints about a corner the joints cannot turn through in time, on a
    timed path of the given trajectory section: the diagnosis's hints, as the CLI words them."""
    from types import SimpleNamespace

    from rich.console import Console

    from gcss_cli.cli.hints import render_hint
    from gcss_cli.diagnose.hints import failure_hints

    turn = SimpleNamespace(turn_deg=90.0, waypoint=10, missed=3, pair_step_bounds=2.5, pair_waypoint=10)
    branch = SimpleNamespace(start=20, end=30, waypoint=25, joint="panda_joint4", times_bound=2.0, set_dims=0)
    room = ("duration_s", 12.0, 6.0)
    res = SimpleNamespace(path=SimpleNamespace(timed=True), kj=None, kj_bounds=None,
                          verify=SimpleNamespace(max_axis_error_deg=1.0))
    diagnosis = SimpleNamespace(axis_turn=turn, corner_room=room, exact_branch=branch, exact_branch_room=room,
                                bound_deg=np.zeros(40))
    out = Console(record=True, width=400)
    for hint in failure_hints(res, trajectory, [], diagnosis, np.full(40, 5.0), axis_missed=True):
        render_hint(out, hint)
    return out.export_text()


def test_path_hints_name_keys_the_path_takes():
    from gcss_cli.task.schema import CsvPath, LinePath

    csv = CsvPath(type="csv", file="p.csv")
    line = LinePath(type="line", start=[0, 0, 0], end=[1, 0, 0], samples=10, duration=2.0)
    for trajectory, expected in ((csv, "CSV file"), (line, "trajectory.duration")):
        text = corner_hint_text(trajectory)
        assert expected in text and "that branch fits" in text, text
        assert named_keys_invalid(text, trajectory) == [], text


def test_controller_hints_name_keys_the_path_takes():
    """The controller's limit and pose checks name the duration and the waypoint count in keys
    the path's type takes."""
    from gcss_cli.task.path import path_keys
    from gcss_cli.task.schema import CirclePath, CsvPath, LinePath, PolylinePath

    paths = [CsvPath(type="csv", file="p.csv"), LinePath(type="line", end=[1, 0, 0]),
             PolylinePath(type="polyline", points=[[0, 0, 0], [1, 0, 0]]),
             CirclePath(type="circle", center=[0, 0, 0], radius=0.1)]
    for trajectory in paths:
        keys = path_keys(trajectory)
        text = f"{keys.samples} {keys.duration} {keys.more_samples} {keys.fewer_samples} {keys.more_time}"
        assert named_keys_invalid(text, trajectory) == [], text


def test_the_joint_bounds_hint_promises_nothing():
    """Following it made the per-waypoint reachable mean worse (26.9° → 44°) on a task."""
    from gcss_cli.cli.hints import KJ_HINT

    assert "stiffness.joint_bounds" in KJ_HINT and "better or worse" in KJ_HINT


def test_validate_notes_a_large_task(runner, tmp_path):
    data = base_task()
    data["trajectory"]["samples"] = 200_000
    r = invoke(runner, "validate", write(tmp_path, data))
    assert r.exit_code == 0, r.stderr
    assert "large:200000waypoints" in flat(r.stdout) and "--yes" in r.stdout
    assert "IKfromq0wasnotrun" in flat(r.stdout)


def test_command_line_disturbances_read_numbers_as_the_task_file_does():
    import pytest

    from gcss_cli.cli.simulate import simulate_settings
    from gcss_cli.errors import TaskError
    from gcss_cli.task.simulate import Simulate

    def settings(text: str) -> Simulate:
        return simulate_settings(Simulate(), [text], None, False, None, None, None, None, False)

    assert settings("{force: [1e1, 0, -2.5E-1]}").disturbances[0].force == [10.0, 0.0, -0.25]
    with pytest.raises(TaskError, match=r"simulate\.disturbances\.0\.force\.0"):
        settings("{force: ['10', 0, 0]}")


def test_strict_scalars_lax_containers():
    """A value of another kind is refused in every section (flags too); the Python API may
    still give tuples, NumPy arrays and NumPy numbers."""
    import pytest

    from gcss_cli.errors import TaskError
    from gcss_cli.task.schema import task_from_dict

    for section, key, value in (("controller", "approach", "no"), ("simulate", "hold", "1"),
                                ("solver", "maxiter", "20")):
        data = base_task()
        data[section] = {key: value}
        with pytest.raises(TaskError, match=rf"{section}\.{key}: expected"):
            task_from_dict(data)
    data = base_task()
    data["trajectory"].update(start=(0.45, -0.05, 0.3), samples=np.int64(6))
    data["stiffness"].update(joint=np.array(data["stiffness"]["joint"], float), alpha=np.float64(10))
    task = task_from_dict(data)
    assert task.trajectory.samples == 6 and task.stiffness.alpha == 10 and task.trajectory.start == [0.45, -0.05, 0.3]
