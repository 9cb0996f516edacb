"""Stage 1 — resolve: load the robot, sample the path, derive the desired axes."""

from __future__ import annotations

from collections.abc import Sequence, Sized
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from gcss_cli.core.setting import Resolved
from gcss_cli.errors import GcssError, PathError, Problem, RobotError, index_ranges
from gcss_cli.model import ellipse
from gcss_cli.model.clearance import Clearance
from gcss_cli.model.collision import MOUNTING_PLANE, Obstacle
from gcss_cli.model.kinematics import POSE_INDEX, kinematics
from gcss_cli.model.reach import beyond_reach
from gcss_cli.model.robots import Arm, load_arm
from gcss_cli.task.path import sample_path
from gcss_cli.task.scene import MountingPlane
from gcss_cli.task.schema import Stiffness, Task, Trajectory

# A tangent whose projection onto S is shorter than this has no direction in S.
MIN_PROJECTED_TANGENT = 1e-6
# Joint stiffness [N·m/rad] outside this range makes the compliance under/overflow.
KJ_RANGE = (1e-6, 1e12)


def resolve(task: Task, task_file: Path) -> Resolved:
    """Load the arm and sample the path; raise `GcssError` naming the field on mismatch."""
    base = task_file.parent
    r = task.robot
    urdf = None
    if r.urdf is not None:
        urdf = Path(r.urdf) if Path(r.urdf).is_absolute() else (base / r.urdf)
    problems: list[Problem] = []
    arm = load_arm(name=r.name, urdf=urdf, end_effector=r.end_effector, locked_joints=r.locked_joints, q0=r.q0,
                   problems=problems)
    n = arm.n
    st = task.stiffness
    kj, bounds = _stiffness_values(st, arm, problems)
    kj_rate = None
    if st.schedule is not None:
        rate = st.schedule.rate_limit
        kj_rate = np.full(n, float(rate)) if isinstance(rate, (int, float)) else np.asarray(rate, dtype=float)
        wrong_count = None if isinstance(rate, (int, float)) else joint_count_problem(rate, arm,
                                                                                      "stiffness.schedule.rate_limit")
        if wrong_count is not None:
            problems.append(wrong_count)
    if task.controller is not None:  # the limits the controller needs, named before anything is computed
        from gcss_cli.control.limits import limit_problems

        problems += limit_problems(arm, task)
    if problems:
        problems += reach_problems(arm, task.trajectory, task.constraints.pose, base)  # one report for all
        raise RobotError([Problem(p.reason, p.field, p.file or str(task_file)) for p in problems])
    k0 = kinematics(arm, arm.q0)
    path = sample_path(task.trajectory, k0.position, k0.rotation, base)
    if not (np.all(np.isfinite(path.position)) and np.all(np.isfinite(path.rotation))
            and np.all(np.isfinite(path.tangent)) and np.all(np.isfinite(path.t))):
        raise PathError("the sampled path is not finite (overflow in the path's numbers?)", field="trajectory",
                        file=task_file)
    sel = ellipse.selection(st.space)
    desired, norm = ellipse.desired_axes(path.tangent, sel)
    flat = np.flatnonzero(norm < MIN_PROJECTED_TANGENT)
    if flat.size:
        raise PathError(
            f"the path tangent has no component in stiffness space '{st.space}' at waypoint(s) "
            f"{', '.join(map(str, flat[:8]))}{' …' if flat.size > 8 else ''}: no desired axis there; "
            "choose a space that contains the motion (e.g. xyz)",
            field="stiffness.space", file=task_file)
    pose_idx = np.array([POSE_INDEX[c] for c in task.constraints.pose], dtype=int)
    clearance = scene_clearance(task, arm, task_file)
    unchecked = clearance if isinstance(clearance, str) else ""
    clearance = None if isinstance(clearance, str) else clearance
    motion_limits = _motion_limits(arm, task) if path.timed else None
    if motion_limits is not None and path.n > 1:
        # the played spline between two waypoints inside the limits overshoots them by at most
        # a·h²/8 (|q̈| ≤ a): the waypoints keep that much room, so the played motion stays inside
        arm = arm.within(motion_limits[0] * float(np.diff(path.t).max()) ** 2 / 8.0)
    return Resolved(task_file=task_file, arm=arm, path=path, sel=sel, desired=desired, pose_idx=pose_idx, kj=kj,
                    kj_bounds=bounds, mode=st.mode, alpha=st.alpha, space=st.space, held=tuple(task.constraints.pose),
                    solver=task.solver, verify=task.verify,
                    kj_rate=kj_rate, clearance=clearance, clearance_activation=task.scene.activation,
                    clearance_unchecked=unchecked,
                    motion_limits=motion_limits)


def _stiffness_values(st: Stiffness, arm: Arm, problems: list[Problem]) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The task's fixed Kj (n,) and Kj bounds (n, 2) [N·m/rad], each None when not given or
    wrong; what is wrong is appended to `problems`, naming the field.
    """
    n = arm.n
    kj = None
    lo_k, hi_k = KJ_RANGE
    if st.joint is not None:
        kj = np.asarray(st.joint, dtype=float)
        wrong_count = joint_count_problem(st.joint, arm, "stiffness.joint")
        if wrong_count is not None:
            problems.append(wrong_count)
        for k, v in enumerate(kj):
            if not lo_k <= v <= hi_k:
                problems.append(Problem(f"{v:g} N·m/rad is outside the supported range {lo_k:g} … {hi_k:g}",
                                        field=f"stiffness.joint[{k}]"))
    bounds = None
    if st.joint_bounds is not None:
        try:
            bounds = np.asarray(st.bound_pairs(n), dtype=float)
        except ValueError as e:
            problems.append(Problem(str(e), field="stiffness.joint_bounds"))
        else:
            if bounds.shape != (n, 2):
                problems.append(Problem(
                    f"has {len(bounds)} pairs; give one pair or {n} (one per joint of '{arm.name}')",
                    field="stiffness.joint_bounds"))
                bounds = None
            elif not np.all((bounds >= lo_k) & (bounds <= hi_k)):
                problems.append(Problem(f"bounds must lie in the supported range {lo_k:g} … {hi_k:g} N·m/rad",
                                        field="stiffness.joint_bounds"))
                bounds = None
    return kj, bounds


def scene_clearance(task: Task, arm: Arm, task_file: Path) -> Clearance | str | None:
    """The task's `scene:` as the arm's `Clearance` (None when no pair is checked; why not,
    when the URDF's collision meshes cannot be loaded); a missing file of the task raises
    `GcssError` naming its field.
    """
    sc, base = task.scene, task_file.parent
    problems: list[Problem] = []

    def local(name: str, field: str) -> Path:
        path = Path(name) if Path(name).is_absolute() else base / name
        if not path.is_file():
            problems.append(Problem(f"file not found: {path}", field=field, file=str(task_file)))
        return path

    obstacles = []
    if sc.mounting_plane is not False:
        plane = MountingPlane() if sc.mounting_plane is True else sc.mounting_plane
        obstacles.append(Obstacle(MOUNTING_PLANE, "plane", position=tuple(plane.point),
                                  rotation=_frame_with_z(np.asarray(plane.normal, dtype=float))))
    for k, o in enumerate(sc.obstacles):
        rot = Rotation.from_euler("xyz", o.rpy_deg, degrees=True).as_matrix()
        size: tuple[float, ...] = ()
        mesh = None
        if o.box is not None:
            size = tuple(o.box)
        elif o.cylinder is not None:
            size = (o.cylinder.radius, o.cylinder.length)
        elif o.sphere is not None:
            size = (o.sphere.radius,)
        elif o.mesh is not None:
            mesh, size = local(o.mesh.file, f"scene.obstacles[{k}].mesh.file"), tuple(o.mesh.scale)
        obstacles.append(Obstacle(o.name or f"obstacle {k}", o.shape, size, tuple(o.position), rot, mesh))
    srdf = None
    if sc.self_collision:
        srdf = local(sc.srdf, "scene.srdf") if sc.srdf is not None else arm.srdf_path
    if problems:
        raise GcssError(problems)
    dirs = [Path(d) if Path(d).is_absolute() else base / d for d in (task.robot.package_dirs or [])]
    try:
        clearance = Clearance(arm, obstacles, sc.margin, srdf=srdf, package_dirs=dirs)
    except ValueError as e:  # Pinocchio cannot find a collision mesh of the URDF
        return f"the URDF's collision geometry could not be loaded ({e}); give robot.package_dirs"
    return clearance if clearance.active else None


def _frame_with_z(normal: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit `normal`."""
    z = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _motion_limits(arm: Arm, task: Task) -> tuple[np.ndarray, np.ndarray] | None:
    """The controller's acceleration and jerk limits [rad/s², rad/s³] as it uses them, when the
    task has a `controller:` section (the limits were checked with the other problems).
    """
    if task.controller is None:
        return None
    from gcss_cli.control.limits import arm_limit

    scale = task.controller.acceleration_scale
    return (scale * np.asarray(arm_limit(arm, task, "acceleration"), float),
            scale * np.asarray(arm_limit(arm, task, "jerk"), float))


def joint_count_problem(values: Sized, arm: Arm, field: str) -> Problem | None:
    """A per-joint list whose length is not the arm's number of actuated joints, or None."""
    if len(values) == arm.n:
        return None
    return Problem(f"has {len(values)} values; '{arm.name}' has {arm.n} actuated joints "
                   f"({', '.join(arm.joint_names)})", field=field)


def reach_problems(arm: Arm, trajectory: Trajectory, pose: Sequence[str], base: Path) -> list[Problem]:
    """The path's waypoints that lie beyond the arm's reach (`reach.beyond_reach`, no IK),
    for a report that collects every problem of a file; the path's own problem (e.g. a bad
    CSV) when it cannot be sampled; [] when the position is not held.
    """
    if not {"x", "y", "z"} <= set(pose):
        return []
    k0 = kinematics(arm, arm.q0)
    try:
        path = sample_path(trajectory, k0.position, k0.rotation, base)
    except GcssError as e:
        return list(e.problems)
    far, beyond, ball = beyond_reach(arm, path.position)
    if ball is None or not far.any():
        return []
    idx = np.flatnonzero(far)
    centre = [round(float(v), 3) for v in ball[0]]
    return [Problem(f"{idx.size} of {path.n} waypoints lie beyond the arm's reach: waypoint(s) {index_ranges(idx)}, "
                    f"up to {beyond.max():.3g} m beyond (the end effector stays within {ball[1]:.3g} m of {centre})",
                    field="trajectory")]


def with_file(err: GcssError, file: Path) -> GcssError:
    """Fill in the task file on problems raised without one."""
    for p in err.problems:
        p.file = p.file or str(file)
    err.args = ("\n".join(str(p) for p in err.problems),)
    return err
