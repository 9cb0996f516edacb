"""Every problem of a task file in one report.

When the schema refuses a file, the sections that do validate are still checked against
the robot (its name, frame, locked joints, q0, the number of joint stiffnesses) and the
path against the arm's reach, so a file with a schema typo and a misspelt robot name gets
both messages at once instead of one per attempt.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import TypeAdapter, ValidationError

from gcss_cli.errors import GcssError, Problem, TaskError
from gcss_cli.task.schema import Constraints, Robot, Task, Trajectory
from gcss_cli.task.schema import load_task as _load_task
from gcss_cli.task.schema import task_from_dict as _task_from_dict


def load_task(path: str | Path) -> tuple[Task, dict[str, Any]]:
    """`task.load_task`, with the robot and reach problems of the valid sections added to a schema error."""
    try:
        return _load_task(path)
    except TaskError as e:
        raise _with_section_problems(e, Path(path).parent, str(path)) from None


def task_from_dict(raw: dict[str, Any], file: str = "", base_dir: str | Path | None = None) -> Task:
    """`task.task_from_dict`, likewise; relative URDF and CSV paths resolve against `base_dir`."""
    try:
        return _task_from_dict(raw, file)
    except TaskError as e:
        raise _with_section_problems(e, Path(base_dir or "."), file) from None


def _with_section_problems(err: TaskError, base: Path, file: str) -> TaskError:
    if not isinstance(err.raw, dict):
        return err  # not a schema error (missing file, YAML syntax): nothing else to check
    found = [Problem(p.reason, p.field, p.file or file) for p in section_problems(err.raw, base)]
    new = [p for p in found if not any(p.field == q.field and p.reason == q.reason for q in err.problems)]
    if not new:
        return err
    out = TaskError(err.problems + new)
    out.raw = err.raw
    return out


def section_problems(raw: dict[str, Any], base: Path) -> list[Problem]:
    """Robot, joint and reach problems of the sections of `raw` that pass the schema on their own."""
    from gcss_cli.api.resolve import joint_count_problem, reach_problems
    from gcss_cli.model.robots import load_arm

    try:
        robot = Robot.model_validate(raw.get("robot"))
    except ValidationError:
        return []  # the schema error already names it; without a robot nothing else can be checked
    urdf = None
    if robot.urdf is not None:
        urdf = Path(robot.urdf) if Path(robot.urdf).is_absolute() else base / robot.urdf
    problems: list[Problem] = []
    try:
        arm = load_arm(name=robot.name, urdf=urdf, end_effector=robot.end_effector,
                       locked_joints=robot.locked_joints, q0=robot.q0, problems=problems)
    except GcssError as e:
        return list(e.problems)
    stiffness = raw.get("stiffness")
    joint = stiffness.get("joint") if isinstance(stiffness, dict) else None
    if isinstance(joint, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in joint):
        wrong = joint_count_problem(joint, arm, "stiffness.joint")
        if wrong is not None:
            problems.append(wrong)
    try:
        trajectory = TypeAdapter(Trajectory).validate_python(raw.get("trajectory"))
        pose = Constraints.model_validate(raw.get("constraints", {})).pose
    except ValidationError:
        return problems
    return problems + reach_problems(arm, trajectory, pose, base)
