"""The reference a user reads at the terminal: `gcss robots`, the robot error, `--help` (issue 34)."""

from __future__ import annotations

import pytest

from tests.conftest import invoke
from tests.test_task_errors import base_task, flat, run_bad, write


def test_robots_lists_the_arms_with_joints_end_effector_and_velocity_limits(runner):
    from gcss_cli.model.robots import load_arm

    r = invoke(runner, "robots")
    assert r.exit_code == 0, r.stderr
    text = flat(r.stdout)
    assert "velocitylimits[rad/s]" in text
    rows = [line.split("│")[1].strip() for line in r.stdout.splitlines() if line.startswith("│")]
    names = [n for n in rows if n]
    for name in ("panda", "ur5", "ur10", "xarm7", "kinova", "z1", "talos_arm"):
        arm = load_arm(name=name)
        assert name in names, name
        assert f"│{name}│{arm.n}:{flat(arm.joint_names[0])}," in text, name
        assert flat(arm.frame_name) in text
    # the Panda's URDF: 2.175 rad/s on joints 1-4, 2.61 on 5-7
    assert "2.175" in text and "2.61" in text
    for not_an_arm in ("allegro_right_hand", "baxter", "tiago", "double_pendulum"):
        assert not_an_arm not in names


def test_the_robot_error_lists_the_arms(runner, tmp_path):
    data = base_task()
    data["robot"]["name"] = "pnda"
    err = run_bad(runner, write(tmp_path, data), "robot.name", "did you mean 'panda'", "gcss robots")
    assert "available)" not in err
    for name in ("panda", "ur10", "xarm7", "kinova"):
        assert name in err


@pytest.mark.parametrize("command", ["optimize", "verify", "simulate", "place", "validate"])
def test_help_shows_no_type_after_a_flag(runner, command):
    r = invoke(runner, command, "--help")
    assert r.exit_code == 0
    assert "<bool>" not in r.stdout, r.stdout
    assert "<path>" in r.stdout  # the types of options that take a value stay


def test_help_keeps_units_in_brackets(runner):
    r = invoke(runner, "simulate", "--help")
    assert "angle[deg]" in flat(r.stdout), r.stdout
