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
