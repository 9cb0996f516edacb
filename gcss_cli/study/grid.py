"""The grid of a placement study: its placements, and each placement's task (the path moved).

A placement rotates the task's path by `rotation_deg` [deg] about the vertical through the
pivot, then shifts it by an offset [m, world], optionally with one of several stiffness
settings (the task's `placement:` section).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial.transform import Rotation

from gcss_cli.errors import TaskError

if TYPE_CHECKING:
    from gcss_cli.core.setting import Resolved
    from gcss_cli.task.placement import Placement as PlacementSection
    from gcss_cli.task.placement import Setting
    from gcss_cli.task.schema import Task


@dataclass(frozen=True)
class Placement:
    """One point of the grid: the path rotated by `rotation_deg` [deg] about the vertical
    through the pivot, then shifted by `offset` [m, world]; with one stiffness setting.
    """

    index: int
    offset: tuple[float, float, float]
    rotation_deg: float
    setting: int | None  # index into placement.settings, None when the task gives none
    setting_name: str

    @property
    def is_original(self) -> bool:
        """The task's own placement (no shift, no rotation)."""
        return self.offset == (0.0, 0.0, 0.0) and self.rotation_deg == 0.0


def grid(placement: PlacementSection) -> list[Placement]:
    """Every placement of a task's `placement:` section, in index order: settings outermost,
    then rotations, z, y and x (x varies fastest).
    """
    settings: list[Setting | None] = [*placement.settings] if placement.settings else [None]
    out: list[Placement] = []
    for s, setting in enumerate(settings):
        name = "" if setting is None else (setting.name or f"setting {s}")
        for rot in placement.rotation_deg.grid():
            for z in placement.z.grid():
                for y in placement.y.grid():
                    for x in placement.x.grid():
                        out.append(Placement(len(out), (x, y, z), rot, None if setting is None else s, name))
    return out


def grid_size(placement: PlacementSection) -> str:
    """'36 placements (x 3 × y 3 × rotation_deg 2 × settings 2)': how many the grid gives and
    from which axes (those with one value left out), for a message before the study starts.
    """
    axes = [(k, len(getattr(placement, k).grid())) for k in ("x", "y", "z", "rotation_deg")]
    axes.append(("settings", len(placement.settings or [None])))
    count = math.prod(n for _, n in axes)
    shown = " × ".join(f"{k} {n}" for k, n in axes if n > 1)
    return f"{count} placement{'' if count == 1 else 's'}" + (f" ({shown})" if shown else "")


def beyond_reach_placements(task: Task, resolved: Resolved) -> list[int]:
    """Indices of the placements whose moved path leaves the arm's reach (`reach.beyond_reach`,
    no IK): the check `gcss validate` makes of a `placement:` section.
    """
    from pydantic import TypeAdapter

    from gcss_cli.api.resolve import reach_problems
    from gcss_cli.task.schema import Trajectory

    if task.trajectory.type == "csv":
        return []  # refused by `moved_task` (exit 2) before any placement is solved
    assert task.placement is not None  # asked of a task with a `placement:` section
    adapter: TypeAdapter[Trajectory] = TypeAdapter(Trajectory)
    out = []
    for p in grid(task.placement):
        moved = adapter.validate_python(moved_task(task, resolved, p)["trajectory"])
        if reach_problems(resolved.arm, moved, task.constraints.pose, resolved.task_file.parent):
            out.append(p.index)
    return out


def _rz(deg: float) -> np.ndarray:
    """The rotation matrix (3,3) of `deg` [deg] about the world's z axis."""
    matrix: np.ndarray = Rotation.from_euler("z", deg, degrees=True).as_matrix()
    return matrix


def moved_task(task: Task, resolved: Resolved, placement: Placement) -> dict[str, Any]:
    """The task of one placement, as a mapping for `optimize_task`: the path's points shifted
    (and rotated about the vertical through the pivot), its orientation turned with it, the
    setting's stiffness keys applied. Defaults the move changes (a line's start, the path's
    orientation, both taken from the arm's q0 when omitted) are written out; the URDF path
    is made absolute, so the mapping means the same in any folder. The original placement
    keeps every number of the task as it was.

    Args:
        task: the loaded task (with a `placement:` section).
        resolved: the same task resolved against the robot (`api.pipeline.load_and_resolve`).
        placement: the grid point.

    Returns:
        The moved task, as read from YAML.

    Raises:
        TaskError: the task's path is a CSV file (not moved).
    """
    t: dict[str, Any] = task.model_dump(mode="json", exclude_none=True)
    pl = t.pop("placement")
    t.pop("output", None)
    t["name"] = f"{task.name or resolved.task_file.stem}-placement-{placement.index}"
    if "urdf" in t["robot"]:
        t["robot"]["urdf"] = str((resolved.task_file.parent / t["robot"]["urdf"]).resolve())
    traj = t["trajectory"]
    if traj["type"] == "csv":
        raise TaskError("a placement study moves line, polyline and circle paths; this task's path is a CSV file "
                        "(move its points in the file instead)", field="placement", file=resolved.task_file)
    offset = np.array(placement.offset)
    move: Callable[[Any], list[float]]
    if placement.rotation_deg == 0.0:
        def move(p: Any) -> list[float]:  # no pivot arithmetic: the original placement keeps its numbers exactly
            return [float(v) for v in np.asarray(p, float) + offset]
    else:
        rz = _rz(placement.rotation_deg)
        pivot = np.array(pl["pivot"]) if "pivot" in pl else resolved.path.position.mean(axis=0)

        def move(p: Any) -> list[float]:
            return [float(v) for v in pivot + rz @ (np.asarray(p, float) - pivot) + offset]

        world_R_tool = Rotation.from_matrix(rz @ resolved.path.rotation[0])  # the held orientation turns too
        traj["orientation"] = {"quat_xyzw": [float(v) for v in world_R_tool.as_quat()]}
    _move_path(traj, move, placement.rotation_deg, resolved.path.position[0])
    if placement.setting is not None:
        assert task.placement is not None and task.placement.settings  # the grid's settings come from it
        setting = task.placement.settings[placement.setting]
        _apply_setting(t["stiffness"], setting.model_dump(mode="json", exclude_none=True))
    return t


def _move_path(traj: dict[str, Any], move: Callable[[Any], list[float]], rotation_deg: float,
               first: np.ndarray) -> None:
    """Move the trajectory mapping's points in place with `move`, turning its directions by
    `rotation_deg` [deg] about z; a line without `start` starts at `first` (n,) [m], its first waypoint.
    """
    if traj["type"] == "line":
        traj.setdefault("start", [float(v) for v in first])
        traj["start"] = move(traj["start"])
        if "end" in traj:
            traj["end"] = move(traj["end"])
        elif rotation_deg != 0.0:
            traj["offset"] = [float(v) for v in _rz(rotation_deg) @ np.array(traj["offset"])]
    elif traj["type"] == "polyline":
        traj["points"] = [move(p) for p in traj["points"]]
    else:  # circle: centre moved, normal turned; angle 0 follows the turned basis (path._circle_basis)
        traj["center"] = move(traj["center"])
        if rotation_deg != 0.0:
            from gcss_cli.task.path import _circle_basis

            rz = _rz(rotation_deg)
            e1, _ = _circle_basis(np.array(traj["normal"], float))
            normal = rz @ np.array(traj["normal"], float)
            f1, f2 = _circle_basis(normal)
            turned = rz @ e1
            traj["normal"] = [float(v) for v in normal]
            traj["start_angle_deg"] = float(traj["start_angle_deg"]
                                            + math.degrees(math.atan2(turned @ f2, turned @ f1)))


def _apply_setting(st: dict[str, Any], setting: dict[str, Any]) -> None:
    """Apply a stiffness setting's keys to the task's `stiffness` mapping in place: a `joint`
    without `joint_bounds` drops the task's bounds, `joint_bounds` without `joint` its joint.
    """
    setting.pop("name", None)
    if "joint" in setting and "joint_bounds" not in setting:
        st.pop("joint_bounds", None)
    if "joint_bounds" in setting and "joint" not in setting:
        st.pop("joint", None)
    st.update(setting)
