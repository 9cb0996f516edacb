"""Generated task files (issue 4): valid ones run (exit 0 or 1), mutated ones are refused with exit 2 and a
message naming the file and the field — never a traceback."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from tests.conftest import invoke
from tests.test_task_errors import PANDA_KJ, flat

CENTER = (0.45, 0.0, 0.3)  # reachable by the Panda with the tool pointing down
SETTINGS = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow], "derandomize": True}


# --- valid tasks ---------------------------------------------------------------------------------------------

@st.composite
def valid_tasks(draw) -> dict:
    c = [CENTER[0] + draw(st.floats(-0.05, 0.05)), CENTER[1] + draw(st.floats(-0.05, 0.05)),
         CENTER[2] + draw(st.floats(-0.05, 0.05))]
    kind = draw(st.sampled_from(["line", "line-offset", "polyline", "circle"]))
    length = draw(st.floats(0.02, 0.12))
    ang = draw(st.floats(0, 2 * math.pi))
    d = [length * math.cos(ang), length * math.sin(ang), draw(st.floats(-0.01, 0.01))]
    if kind == "line":
        traj = {"type": "line", "start": [c[k] - d[k] / 2 for k in range(3)],
                "end": [c[k] + d[k] / 2 for k in range(3)]}
    elif kind == "line-offset":
        traj = {"type": "line", "start": c, "offset": d}
    elif kind == "polyline":
        turn = draw(st.floats(0.5, 2.5))
        e = [length * math.cos(ang + turn), length * math.sin(ang + turn), 0.0]
        traj = {"type": "polyline", "points": [[c[k] - d[k] for k in range(3)], c, [c[k] + e[k] for k in range(3)]]}
    else:
        traj = {"type": "circle", "center": c, "radius": draw(st.floats(0.02, 0.05)),
                "start_angle_deg": draw(st.floats(-180, 180)), "sweep_deg": draw(st.floats(30, 180))}
    traj["orientation"] = {"rpy_deg": [180, 0, 0]}
    traj["samples"] = draw(st.integers(5, 8))
    if draw(st.booleans()):
        traj["duration"] = draw(st.floats(2.0, 6.0))
    task = {
        "robot": {"name": "panda"},
        "trajectory": traj,
        "constraints": {"pose": draw(st.sampled_from([["x", "y", "z", "rx", "ry"], ["x", "y", "z", "rx", "ry", "rz"]]))},
        "stiffness": {"mode": draw(st.sampled_from(["along", "perpendicular"])),
                      "alpha": draw(st.floats(2, 20)), "space": draw(st.sampled_from(["xy", "xyz"])),
                      "joint": list(PANDA_KJ)},
    }
    if draw(st.booleans()):
        task["solver"] = {"maxiter": draw(st.integers(20, 200))}
    # one global search: what is tested does not depend on how many run (tests/cases.py)
    task.setdefault("solver", {})["searches"] = 1
    if draw(st.booleans()):
        task["verify"] = {"max_axis_error_deg": draw(st.floats(0.5, 10))}
    return task


def dump(task: dict, folder: Path) -> Path:
    path = folder / "task.yaml"
    path.write_text(yaml.safe_dump(task, sort_keys=False), encoding="utf-8")
    return path


@pytest.mark.slow
@settings(max_examples=6, **SETTINGS)
@given(task=valid_tasks())
def test_valid_tasks_run(task):
    with tempfile.TemporaryDirectory() as tmp:
        path = dump(task, Path(tmp))
        r = invoke(CliRunner(), "optimize", path, "-o", Path(tmp) / "out", "--no-plots", "--no-recording", "-q")
        assert r.exit_code in (0, 1), f"{yaml.safe_dump(task)}\n{r.stdout}{r.stderr}"
        assert "Traceback" not in r.stdout + r.stderr
        assert (Path(tmp) / "out" / "joints.csv").exists()


@settings(max_examples=25, **SETTINGS)
@given(task=valid_tasks())
def test_valid_tasks_validate(task):
    with tempfile.TemporaryDirectory() as tmp:
        r = invoke(CliRunner(), "validate", dump(task, Path(tmp)))
        assert r.exit_code == 0, f"{yaml.safe_dump(task)}\n{r.stdout}{r.stderr}"


# --- mutated tasks --------------------------------------------------------------------------------------------

def leaves(node, path=""):
    """(YAML field path, value) of every scalar leaf."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from leaves(v, f"{path}.{k}" if path else k)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from leaves(v, f"{path}[{i}]")
    else:
        yield path, node


def set_at(task: dict, path: str, value) -> None:
    """Set the leaf at a YAML field path like `trajectory.points[1][0]`."""
    import re

    parts = [p for p in re.split(r"\.|\[|\]", path) if p]
    node = task
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


# out-of-range values per field (the field's own rule, from the schema)
OUT_OF_RANGE = {
    "trajectory.samples": [1, 0, -3, 2_000_000],
    "trajectory.duration": [0, -1.0],
    "trajectory.radius": [0, -0.1],
    "trajectory.sweep_deg": [0],
    "stiffness.alpha": [1, 0.5, -2],
    "solver.maxiter": [0, -1],
    "verify.max_axis_error_deg": [-1],
}
REQUIRED = {  # key removed → field named in the message
    "robot": "robot", "trajectory": "trajectory", "stiffness": "stiffness", "stiffness.mode": "stiffness.mode",
    "stiffness.alpha": "stiffness.alpha", "trajectory.type": "trajectory.type", "robot.name": "robot",
}
SECTIONS = ["", "robot", "trajectory", "trajectory.orientation", "constraints", "stiffness"]
WRONG_TYPES = ["abc", [1, 2], {"a": 1}, True, None]


def remove(task: dict, path: str) -> None:
    *parents, last = path.split(".")
    node = task
    for p in parents:
        node = node[p]
    node.pop(last)


@st.composite
def mutated_tasks(draw) -> tuple[dict, str]:
    """A valid task with one defect, and the field path the message must name."""
    task = draw(valid_tasks())
    kind = draw(st.sampled_from(["wrong-type", "nan", "range", "missing", "unknown-key", "misspelt-choice",
                                 "robot"]))
    numeric = [(p, v) for p, v in leaves(task) if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if kind == "wrong-type":
        path, _ = draw(st.sampled_from(numeric))
        value = draw(st.sampled_from(WRONG_TYPES))
        if value is None and path.count("[") == 0 and path not in ("trajectory.samples",):
            value = "abc"  # null on an optional scalar means "use the default"
        set_at(task, path, value)
        return task, path
    if kind == "nan":
        path, _ = draw(st.sampled_from(numeric))
        set_at(task, path, draw(st.sampled_from([math.nan, math.inf, -math.inf])))
        return task, path
    if kind == "range":
        fields = [p for p in OUT_OF_RANGE if p in dict(leaves(task))]
        fields.append("stiffness.joint[k]")
        path = draw(st.sampled_from(fields))
        if path == "stiffness.joint[k]":
            path = f"stiffness.joint[{draw(st.integers(0, 6))}]"
            set_at(task, path, draw(st.sampled_from([0, -1.0, -1200])))
        else:
            set_at(task, path, draw(st.sampled_from(OUT_OF_RANGE[path])))
        return task, path
    if kind == "missing":
        path = draw(st.sampled_from(sorted(REQUIRED)))
        remove(task, path)
        return task, REQUIRED[path]
    if kind == "unknown-key":
        section = draw(st.sampled_from(SECTIONS))
        key = "zz_" + draw(st.text("abcdefghij_", min_size=1, max_size=8))
        node = task
        for p in filter(None, section.split(".")):
            node = node[p]
        node[key] = draw(st.sampled_from([1, "x", [1], {"a": 1}]))
        return task, f"{section}.{key}" if section else key
    if kind == "misspelt-choice":
        path = draw(st.sampled_from(["stiffness.mode", "stiffness.space", "trajectory.type", "robot.name",
                                     "constraints.pose[0]"]))
        value = dict(leaves(task))[path]
        set_at(task, path, value + draw(st.sampled_from(["x", "_", "2"])))
        return task, path
    # robot-stage defects: wrong vector lengths, q0 outside the limits, unknown frame
    defect = draw(st.sampled_from(["q0-length", "q0-limits", "kj-length", "frame"]))
    if defect == "q0-length":
        task["robot"]["q0"] = [0.0] * draw(st.sampled_from([0, 3, 6, 8]))
        return task, "robot.q0"
    if defect == "q0-limits":
        k = draw(st.integers(0, 6))
        q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
        q0[k] = draw(st.sampled_from([10.0, -10.0]))
        task["robot"]["q0"] = q0
        return task, f"robot.q0[{k}]"
    if defect == "kj-length":
        task["stiffness"]["joint"] = [100.0] * draw(st.sampled_from([1, 6, 8]))
        return task, "stiffness.joint"
    task["robot"]["end_effector"] = draw(st.sampled_from(["panda_hand_tc", "hand", "tool0"]))
    return task, "robot.end_effector"


def check_refused(r, path: Path, field: str, task: dict) -> None:
    text = r.stdout + r.stderr
    context = f"{yaml.safe_dump(task)}\nexpected field {field!r}\n{text}"
    assert r.exit_code == 2, context
    assert "Traceback" not in text, context
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert flat(str(path)) in flat(r.stderr), context
    assert flat(field) in flat(r.stderr), context


@settings(max_examples=40, **SETTINGS)
@given(case=mutated_tasks())
def test_mutated_tasks_are_refused_by_validate(case):
    task, field = case
    with tempfile.TemporaryDirectory() as tmp:
        path = dump(task, Path(tmp))
        check_refused(invoke(CliRunner(), "validate", path), path, field, task)


@settings(max_examples=8, **SETTINGS)
@given(case=mutated_tasks())
def test_mutated_tasks_are_refused_by_optimize(case):
    task, field = case
    with tempfile.TemporaryDirectory() as tmp:
        path = dump(task, Path(tmp))
        out = Path(tmp) / "out"
        check_refused(invoke(CliRunner(), "optimize", path, "-o", out, "--no-plots", "--no-recording"), path,
                      field, task)
        assert not out.exists()


@settings(max_examples=4, **SETTINGS)
@given(task=valid_tasks(), shift=st.sampled_from([[2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.5], [-1.5, -1.5, 0]]))
def test_far_away_paths_are_refused_before_optimising(task, shift):
    traj = task["trajectory"]
    for key in ("start", "end", "center"):
        if key in traj:
            traj[key] = [a + b for a, b in zip(traj[key], shift)]
    if "points" in traj:
        traj["points"] = [[a + b for a, b in zip(p, shift)] for p in traj["points"]]
    with tempfile.TemporaryDirectory() as tmp:
        path = dump(task, Path(tmp))
        r = invoke(CliRunner(), "optimize", path, "-o", Path(tmp) / "out", "--no-plots", "--no-recording")
        check_refused(r, path, "trajectory", task)
        assert "cannot be reached" in r.stderr
