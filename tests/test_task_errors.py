"""Bad input, case by case: exit 2, one message naming the file and the field, no traceback (issue 4)."""

from __future__ import annotations

import re

import pytest
import yaml

from tests.conftest import invoke

PANDA_KJ = [1200, 20, 1200, 20, 250, 20, 20]


def base_task() -> dict:
    """A small valid Panda task (6 waypoints, ~0.2 s to optimise)."""
    return {
        "robot": {"name": "panda"},
        "trajectory": {"type": "line", "start": [0.45, -0.05, 0.3], "end": [0.45, 0.05, 0.3],
                       "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 6},
        "constraints": {"pose": ["x", "y", "z", "rx", "ry"]},
        "stiffness": {"mode": "along", "alpha": 10, "space": "xy", "joint": list(PANDA_KJ)},
    }


def flat(text: str) -> str:
    """Whitespace-free text: the console may wrap long paths and messages."""
    return "".join(text.split())


def write(tmp_path, data=None, text=None, name="task.yaml"):
    path = tmp_path / name
    path.write_text(text if text is not None else yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def run_bad(runner, path, *expected, command="validate"):
    """Run a command on a bad task; check exit 2, the file, every expected fragment, no traceback."""
    args = [command, path] + (["-o", path.parent / "out", "--no-plots", "--no-recording"] if command == "optimize" else [])
    r = invoke(runner, *args)
    text = r.stdout + r.stderr
    assert r.exit_code == 2, text
    assert "Traceback" not in text
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert flat(str(path)) in flat(r.stderr), r.stderr
    for e in expected:
        assert flat(e) in flat(r.stderr), f"{e!r} not in {r.stderr}"
    return r.stderr


def mutate(change):
    data = base_task()
    change(data)
    return data


# --- schema: field path as written in YAML, what was found, what is allowed ------------------------------

SCHEMA_CASES = {
    "misspelt top-level section": (
        lambda d: d.__setitem__("constraint", d.pop("constraints")),
        ["constraint", "unknown key", "did you mean 'constraints'", "allowed here"]),
    "misspelt nested key": (
        lambda d: d["trajectory"].__setitem__("orientation", {"rpy_dg": [180, 0, 0]}),
        ["trajectory.orientation.rpy_dg", "did you mean 'rpy_deg'", "rpy_deg, quat_xyzw"]),
    "misspelt trajectory key": (
        lambda d: d["trajectory"].__setitem__("sample", d["trajectory"].pop("samples")),
        ["trajectory.sample", "did you mean 'samples'"]),
    "wrong trajectory type": (
        lambda d: d["trajectory"].__setitem__("type", "lin"),
        ["trajectory.type", "'lin'", "did you mean 'line'", "line, polyline, circle, csv"]),
    "missing trajectory type": (
        lambda d: d["trajectory"].pop("type"),
        ["trajectory.type", "missing", "line, polyline, circle, csv"]),
    "samples not a number": (
        lambda d: d["trajectory"].__setitem__("samples", "many"),
        ["trajectory.samples", "whole number", "'many'"]),
    "samples a boolean": (
        lambda d: d["trajectory"].__setitem__("samples", True),
        ["trajectory.samples", "number", "true"]),
    "samples too small": (
        lambda d: d["trajectory"].__setitem__("samples", 1),
        ["trajectory.samples", "≥ 2", "found 1"]),
    "offset element not a number": (
        lambda d: (d["trajectory"].pop("end"), d["trajectory"].__setitem__("offset", ["a", 0, 0])),
        ["trajectory.offset[0]", "expected a number", "'a'"]),
    "offset too short": (
        lambda d: (d["trajectory"].pop("end"), d["trajectory"].__setitem__("offset", [0.1, 0])),
        ["trajectory.offset", "at least 3", "found 2"]),
    "missing section": (
        lambda d: d.pop("stiffness"),
        ["stiffness", "required key is missing"]),
    "missing key": (
        lambda d: d["stiffness"].pop("mode"),
        ["stiffness.mode", "required key is missing"]),
    "mode misspelt": (
        lambda d: d["stiffness"].__setitem__("mode", "alng"),
        ["stiffness.mode", "along, perpendicular", "did you mean 'along'"]),
    "space not allowed": (
        lambda d: d["stiffness"].__setitem__("space", "xw"),
        ["stiffness.space", "xy, xz, yz, xyz", "'xw'"]),
    "alpha not above 1": (
        lambda d: d["stiffness"].__setitem__("alpha", 0.5),
        ["stiffness.alpha", "> 1", "0.5"]),
    "section is a list": (
        lambda d: d.__setitem__("robot", ["panda"]),
        ["robot", "expected a mapping"]),
    "section is text": (
        lambda d: d.__setitem__("solver", "fast"),
        ["solver", "expected a mapping", "'fast'"]),
    "pose component unknown": (
        lambda d: d["constraints"].__setitem__("pose", ["x", "y", "q"]),
        ["constraints.pose[2]", "'q'", "x, y, z, rx, ry, rz"]),
    "joint stiffness zero": (
        lambda d: d["stiffness"]["joint"].__setitem__(1, 0),
        ["stiffness.joint[1]", "> 0", "found 0"]),
    "joint stiffness negative": (
        lambda d: d["stiffness"]["joint"].__setitem__(3, -20),
        ["stiffness.joint[3]", "> 0", "-20"]),
    "bounds unordered": (
        lambda d: (d["stiffness"].pop("joint"), d["stiffness"].__setitem__("joint_bounds", [1200, 20])),
        ["stiffness.joint_bounds", "lower bound 1200 is above upper bound 20"]),
    "per-joint bounds unordered": (
        lambda d: (d["stiffness"].pop("joint"),
                   d["stiffness"].__setitem__("joint_bounds", [[1, 2]] * 3 + [[7, 1]] + [[1, 2]] * 3)),
        ["stiffness.joint_bounds[3]", "lower bound 7 is above upper bound 1"]),
    "bounds of three": (
        lambda d: (d["stiffness"].pop("joint"), d["stiffness"].__setitem__("joint_bounds", [1, 2, 3])),
        ["stiffness.joint_bounds", "one pair [lower, upper]"]),
    "neither joint nor bounds": (
        lambda d: d["stiffness"].pop("joint"),
        ["stiffness", "'joint'", "'joint_bounds'"]),
    "name with a slash": (
        lambda d: d.__setitem__("name", "../elsewhere"),
        ["name", "without '/'"]),
    "circle radius zero": (
        lambda d: d.__setitem__("trajectory", {"type": "circle", "center": [0.45, 0, 0.3], "radius": 0}),
        ["trajectory.radius", "> 0"]),
    "circle sweep zero": (
        lambda d: d.__setitem__("trajectory", {"type": "circle", "center": [0.45, 0, 0.3], "radius": 0.1,
                                               "sweep_deg": 0}),
        ["trajectory.sweep_deg", "must not be 0"]),
}


@pytest.mark.parametrize("case", sorted(SCHEMA_CASES))
def test_schema_error(tmp_path, runner, case):
    change, expected = SCHEMA_CASES[case]
    run_bad(runner, write(tmp_path, mutate(change)), *expected)


NAN_INF = {
    "nan in start": ("start: [0.45, -0.05, 0.3]", "start: [.nan, -0.05, 0.3]", "trajectory.start[0]", ".nan"),
    "inf alpha": ("alpha: 10", "alpha: .inf", "stiffness.alpha", ".inf"),
    "nan joint stiffness": ("joint: [1200, 20,", "joint: [1200, .nan,", "stiffness.joint[1]", ".nan"),
    "-inf in q0": ("robot: {name: panda}", "robot: {name: panda, q0: [0, -.inf, 0, -2.3, 0, 1.5, 0.7]}",
                   "robot.q0[1]", "-.inf"),
    "nan bound": ("joint: [1200, 20, 1200, 20, 250, 20, 20]", "joint_bounds: [.nan, 1200]",
                  "stiffness.joint_bounds[0]", ".nan"),
}

BASE_TEXT = """robot: {name: panda}
trajectory:
  type: line
  start: [0.45, -0.05, 0.3]
  end: [0.45, 0.05, 0.3]
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 6
constraints: {pose: [x, y, z, rx, ry]}
stiffness: {mode: along, alpha: 10, space: xy, joint: [1200, 20, 1200, 20, 250, 20, 20]}
"""


@pytest.mark.parametrize("case", sorted(NAN_INF))
def test_nan_and_inf_refused(tmp_path, runner, case):
    old, new, field, found = NAN_INF[case]
    assert old in BASE_TEXT
    run_bad(runner, write(tmp_path, text=BASE_TEXT.replace(old, new)), field, "finite", found)


def test_several_errors_reported_together(tmp_path, runner):
    text = (BASE_TEXT.replace("samples: 6", "samples: x").replace("alpha: 10", "alpha: -1")
            .replace("constraints:", "constrains:"))
    err = run_bad(runner, write(tmp_path, text=text), "trajectory.samples", "stiffness.alpha", "constrains")
    assert err.count(str(tmp_path.name)) >= 3  # one line per problem, each naming the file


# --- the file itself --------------------------------------------------------------------------------------

def test_missing_file(tmp_path, runner):
    run_bad(runner, tmp_path / "nope.yaml", "file not found")


def test_yaml_syntax_error_has_line_and_column(tmp_path, runner):
    run_bad(runner, write(tmp_path, text=BASE_TEXT.replace("samples: 6", "samples: [6")),
            "YAML syntax error", "line 8, column")


def test_yaml_tab_indentation(tmp_path, runner):
    run_bad(runner, write(tmp_path, text=BASE_TEXT.replace("  samples: 6", "\tsamples: 6")), "YAML", "line 7")


@pytest.mark.parametrize("text", ["", "# only a comment\n", "\n\n"])
def test_empty_file(tmp_path, runner, text):
    run_bad(runner, write(tmp_path, text=text), "empty", "robot:")


@pytest.mark.parametrize("text, found", [("- robot\n- trajectory\n", "a list"), ("hello\n", "'hello'"),
                                         ("42\n", "42")])
def test_top_level_not_a_mapping(tmp_path, runner, text, found):
    run_bad(runner, write(tmp_path, text=text), "top level", found, "expected a mapping")


def test_duplicate_key(tmp_path, runner):
    err = run_bad(runner, write(tmp_path, text=BASE_TEXT + "robot: {name: ur5}\n"), "duplicate key 'robot'",
                  "line 10", "first at line 1")
    assert "ur5" not in err  # the duplicate is refused, not silently taken


def test_duplicate_nested_key(tmp_path, runner):
    run_bad(runner, write(tmp_path, text=BASE_TEXT.replace("samples: 6", "samples: 6\n  samples: 8")),
            "duplicate key 'samples'")


def test_not_utf8(tmp_path, runner):
    path = tmp_path / "task.yaml"
    path.write_bytes(b"robot: \xff\xfe\n")
    run_bad(runner, path, "cannot read")


def test_folder_instead_of_file(tmp_path, runner):
    run_bad(runner, tmp_path, "folder")


# --- checks that need the robot -------------------------------------------------------------------------

ROBOT_CASES = {
    "misspelt robot": (lambda d: d["robot"].__setitem__("name", "pandaa"),
                       ["robot.name", "unknown robot 'pandaa'", "did you mean 'panda'"]),
    "misspelt frame": (lambda d: d["robot"].__setitem__("end_effector", "panda_hand_tc"),
                       ["robot.end_effector", "unknown frame", "did you mean 'panda_hand_tcp'", "panda_link0"]),
    "misspelt locked joint": (lambda d: d["robot"].__setitem__("locked_joints", ["panda_finger_joint"]),
                              ["robot.locked_joints", "did you mean", "panda_finger_joint1"]),
    "q0 too short": (lambda d: d["robot"].__setitem__("q0", [0, 0, 0]),
                     ["robot.q0", "has 3 values", "7 actuated joints", "panda_joint7"]),
    "q0 outside limits": (lambda d: d["robot"].__setitem__("q0", [0, -0.785, 0, -2.356, 0, 1.571, 9]),
                          ["robot.q0[6]", "panda_joint7", "outside the joint limits"]),
    "joint stiffness length": (lambda d: d["stiffness"].__setitem__("joint", [1, 2]),
                               ["stiffness.joint", "has 2 values", "7 actuated joints"]),
    "joint stiffness out of range": (lambda d: d["stiffness"]["joint"].__setitem__(0, 1e300),
                                     ["stiffness.joint[0]", "supported range"]),
    "per-joint bounds count": (
        lambda d: (d["stiffness"].pop("joint"), d["stiffness"].__setitem__("joint_bounds", [[1, 2], [3, 4]])),
        ["stiffness.joint_bounds", "has 2 pairs", "7"]),
    "joint stiffness and its bounds both given": (
        lambda d: d["stiffness"].__setitem__("joint_bounds", [30, 1200]),
        ["stiffness.joint", "stiffness.joint_bounds", "both given", "keep one"]),
    "urdf missing": (lambda d: d.__setitem__("robot", {"urdf": "nope.urdf"}), ["robot.urdf", "not found", "nope.urdf"]),
    "zero-length line": (lambda d: d["trajectory"].__setitem__("end", [0.45, -0.05, 0.3]),
                         ["trajectory.end", "zero length"]),
    "repeated polyline points": (
        lambda d: d.__setitem__("trajectory", {"type": "polyline", "samples": 6,
                                               "points": [[0.45, 0, 0.3], [0.45, 0, 0.3], [0.45, 0.1, 0.3]]}),
        ["trajectory.points[1]", "coincide"]),
    "tiny circle sweep repeats points": (
        lambda d: d.__setitem__("trajectory", {"type": "circle", "center": [0.45, 0, 0.3], "radius": 0.05,
                                               "sweep_deg": 1e-12, "samples": 6}),
        ["trajectory", "repeat"]),
}


@pytest.mark.parametrize("case", sorted(ROBOT_CASES))
def test_robot_checks(tmp_path, runner, case):
    change, expected = ROBOT_CASES[case]
    run_bad(runner, write(tmp_path, mutate(change)), *expected)


def test_robot_problems_collected_together(tmp_path, runner):
    def change(d):
        d["robot"]["q0"] = [0, -0.785, 0, -2.356, 0, 5, 9]
        d["stiffness"]["joint"] = [1200, 20, 1200]

    run_bad(runner, write(tmp_path, mutate(change)), "robot.q0[5]", "robot.q0[6]", "stiffness.joint", "has 3 values")


def test_bad_input_writes_nothing(tmp_path, runner):
    path = write(tmp_path, mutate(lambda d: d["robot"].__setitem__("q0", [0, 0, 0])))
    run_bad(runner, path, "robot.q0", command="optimize")
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["task.yaml"]


# --- CSV paths: resolved against the task file's folder, row/column named --------------------------------

def csv_task(tmp_path, csv_text, name="path.csv"):
    sub = tmp_path / "tasks"
    sub.mkdir()
    if csv_text is not None:
        (sub / name).write_text(csv_text)
    data = base_task()
    data["trajectory"] = {"type": "csv", "file": name, "orientation": {"rpy_deg": [180, 0, 0]}}
    return write(sub, data)


def test_csv_resolved_against_task_folder(tmp_path, runner, monkeypatch):
    path = csv_task(tmp_path, "t,x,y,z\n0,0.45,-0.05,0.3\n1,0.45,0,0.3\n2,0.45,0.05,0.3\n")
    monkeypatch.chdir(tmp_path)  # not the task's folder
    r = invoke(runner, "validate", path)
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "3 waypoints" in r.stdout


def test_csv_missing_file(tmp_path, runner):
    run_bad(runner, csv_task(tmp_path, None, name="missing.csv"), "trajectory.file", "not found",
            str(tmp_path / "tasks" / "missing.csv"))


CSV_CASES = {
    "not a number": ("t,x,y,z\n0,0.45,0,0.3\n1,0.45,abc,0.3\n", ["line 3 (waypoint 1)", "column 'y'", "'abc'"]),
    "short row": ("t,x,y,z\n0,0.45,0,0.3\n1,0.45\n", ["line 3 (waypoint 1)", "column 'y'", "missing"]),
    "nan cell": ("t,x,y,z\n0,0.45,0,nan\n1,0.45,0.1,0.3\n", ["line 2 (waypoint 0)", "column 'z'", "finite"]),
    "no header": ("0,0.45,0,0.3\n1,0.45,0.1,0.3\n", ["header lacks", "t, x, y, z"]),
    "times go back": ("t,x,y,z\n0,0.45,0,0.3\n\n1,0.45,0.05,0.3\n0.5,0.45,0.1,0.3\n", ["line 5 (waypoint 2)", "column 't'",
                                                                                       "increase"]),
    "repeated point": ("t,x,y,z\n0,0.45,0,0.3\n1,0.45,0,0.3\n2,0.45,0.1,0.3\n", ["line(s) 3 (waypoint 1)", "repeat"]),
    "partial quaternion": ("t,x,y,z,qx,qy\n0,0.45,0,0.3,0,0\n1,0.45,0.1,0.3,0,0\n", ["qx, qy", "qz, qw"]),
    "zero quaternion": ("t,x,y,z,qx,qy,qz,qw\n0,0.45,0,0.3,1,0,0,0\n1,0.45,0.1,0.3,0,0,0,0\n",
                        ["line 3 (waypoint 1)", "zero quaternion"]),
    "empty": ("", ["empty"]),
    "one row": ("t,x,y,z\n0,0.45,0,0.3\n", ["at least 2"]),
}


@pytest.mark.parametrize("case", sorted(CSV_CASES))
def test_csv_errors(tmp_path, runner, case):
    text, expected = CSV_CASES[case]
    run_bad(runner, csv_task(tmp_path, text), "trajectory.file", "path.csv", *expected)


# --- unreachable waypoints: found before optimising -----------------------------------------------------

def test_target_two_metres_away(tmp_path, runner):
    def change(d):
        d["trajectory"]["start"] = [2.45, -0.05, 0.3]
        d["trajectory"]["end"] = [2.45, 0.05, 0.3]

    err = run_bad(runner, write(tmp_path, mutate(change)), "trajectory", "6 of 6 waypoints cannot be reached",
                  "waypoint(s) 0–5", "beyond the arm's reach", command="optimize")
    assert "m" in err
    assert not (tmp_path / "out").exists()


def test_partially_reachable_line(tmp_path, runner):
    def change(d):
        d["trajectory"]["end"] = [1.5, 0.0, 0.3]
        d["trajectory"]["samples"] = 10

    err = run_bad(runner, write(tmp_path, mutate(change)), "trajectory", "of 10 waypoints cannot be reached",
                  command="optimize")
    assert "waypoint(s) 0" not in err  # the first waypoints are reachable
    assert "–9" in err  # … the far end is not
    assert "closest IK solution is" in err
    # the one number a user needs to move the path: how far the arm reaches, and from where
    assert re.search(r"reaches at most [0-9.]+ m from \[", " ".join(err.split())), err


# --- every problem of a file in one report: schema, robot, frame, joints, reach ----------------------------

def test_joint_and_joint_bounds_together_are_refused_before_computing(tmp_path, runner):
    path = write(tmp_path, mutate(lambda d: d["stiffness"].__setitem__("joint_bounds", [20, 1200])))
    err = run_bad(runner, path, "stiffness.joint", "stiffness.joint_bounds", "both given", command="optimize")
    assert "Kj" in err
    assert not (tmp_path / "out").exists()


def test_schema_typos_and_a_misspelt_robot_in_one_report(tmp_path, runner):
    """Three schema typos and a robot-name typo: all four in the first report."""
    def change(d):
        d["robot"]["name"] = "pandaa"
        d["trajectory"]["samples"] = "x"
        d["stiffness"]["alpha"] = -1
        d["constrains"] = d.pop("constraints")

    err = run_bad(runner, write(tmp_path, mutate(change)), "trajectory.samples", "stiffness.alpha", "constrains",
                  "robot.name", "unknown robot 'pandaa'", "did you mean 'panda'")
    assert err.count(str(tmp_path.name)) >= 4  # one line per problem, each naming the file


def test_schema_typo_with_wrong_frame(tmp_path, runner):
    def change(d):
        d["robot"]["end_effector"] = "panda_hnd"
        d["stiffness"]["mode"] = "alng"

    run_bad(runner, write(tmp_path, mutate(change)), "stiffness.mode", "did you mean 'along'",
            "robot.end_effector", "unknown frame 'panda_hnd'")


def test_schema_typo_joint_count_and_unreachable_path_in_one_report(tmp_path, runner):
    def change(d):
        d["stiffness"]["mode"] = "alng"
        d["stiffness"]["joint"] = [1200, 20, 1200]
        d["trajectory"]["start"] = [2.45, -0.05, 0.3]
        d["trajectory"]["end"] = [2.45, 0.05, 0.3]

    run_bad(runner, write(tmp_path, mutate(change)), "stiffness.mode", "stiffness.joint", "has 3 values",
            "trajectory", "6 of 6 waypoints lie beyond the arm's reach", "waypoint(s) 0–5")


def test_wrong_q0_and_unreachable_path_in_one_report(tmp_path, runner):
    """The schema passes; the robot checks and the reach check report together."""
    def change(d):
        d["robot"]["q0"] = [0, 0, 0]
        d["trajectory"]["start"] = [2.45, -0.05, 0.3]
        d["trajectory"]["end"] = [2.45, 0.05, 0.3]

    run_bad(runner, write(tmp_path, mutate(change)), "robot.q0", "has 3 values", "trajectory",
            "beyond the arm's reach")


def test_dict_task_reports_every_problem_too():
    """The Python API: a mapping with a schema typo and a misspelt robot gets both problems."""
    from gcss_cli import GcssError, optimize_task

    data = mutate(lambda d: (d["robot"].__setitem__("name", "pandaa"), d["stiffness"].__setitem__("alpha", 0)))
    with pytest.raises(GcssError) as e:
        optimize_task(data)
    fields = {p.field for p in e.value.problems}
    assert {"robot.name", "stiffness.alpha"} <= fields
