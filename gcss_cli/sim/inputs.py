"""What `gcss simulate` reads from an output folder: result.npz, task.yaml and the arm, and
the quantities every scenario derives from them (path axes, times, stiffness per waypoint).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gcss_cli.errors import GcssError, OutputError
from gcss_cli.output.files import load_result
from gcss_cli.task.simulate import Simulate

if TYPE_CHECKING:
    from gcss_cli.model.robots import Arm
    from gcss_cli.task.schema import Task

DEFAULT_UNIFORM = (20.0, 1200.0)  # N·m/rad: the paper's compliant and stiff modes


@dataclass
class SimInputs:
    """An output folder as `gcss simulate` reads it: result.npz's arrays, the task, its
    `simulate:` settings (with the command line's overrides) and the arm.
    """

    folder: Path
    arrays: dict[str, Any]
    task: Task
    sim: Simulate
    arm: Arm


def load_inputs(folder: Path) -> SimInputs:
    """Read DIR/result.npz and DIR/task.yaml; `OutputError` when DIR is not a gcss output folder."""
    from gcss_cli.model.robots import load_arm
    from gcss_cli.task.schema import load_task

    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError("not a folder; give the output folder of `gcss optimize`", file=folder)
    missing = [f for f in ("result.npz", "task.yaml") if not (folder / f).exists()]
    if missing:
        raise OutputError(f"not a gcss output folder: {', '.join(missing)} missing (run `gcss optimize` first)",
                          file=folder)
    arrays = load_result(folder, ("t", "q", "kj", "joint_names", "position", "tangent", "baseline_q", "urdf",
                                  "timed", "end_effector"))
    task, _ = load_task(folder / "task.yaml")
    r = task.robot
    urdf = Path(r.urdf) if r.urdf else None
    names = [str(j) for j in arrays["joint_names"]]
    try:
        arm = load_arm(name=r.name, urdf=urdf, end_effector=r.end_effector, locked_joints=r.locked_joints, q0=r.q0)
    except GcssError:
        arm = None
    if (arm is None or list(arm.joint_names) != names) and r.locked_joints == []:
        # task.yaml may list `locked_joints: []` for "the robot's default": lock what result.npz lacks
        arm = load_arm(name=r.name, urdf=urdf, end_effector=r.end_effector, locked_joints=None, q0=r.q0)
    if arm is None or list(arm.joint_names) != names:
        raise OutputError("joint names of result.npz do not match the robot of task.yaml", file=folder)
    return SimInputs(folder, arrays, task, task.simulate or Simulate(), arm)


def scheduled_kj(arrays: dict[str, Any]) -> np.ndarray:
    """(N,n) joint stiffness at every waypoint [N·m/rad]: result.npz's `kj_path` (a
    stiffness schedule, or the constant Kj on every row), else `kj` on every row.
    """
    q = np.asarray(arrays["q"], float)
    if "kj_path" in arrays and np.shape(arrays["kj_path"]) == q.shape:
        return np.asarray(arrays["kj_path"], float)
    return np.tile(np.asarray(arrays["kj"], float), (len(q), 1))


def uniform_bounds(inp: SimInputs) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint (compliant, stiff) Kj: simulate.uniform_stiffness, else stiffness.joint_bounds, else 20/1200."""
    n = inp.arm.n
    if inp.sim.uniform_stiffness is not None:
        lo, hi = inp.sim.uniform_stiffness
        return np.full(n, lo), np.full(n, hi)
    if inp.task.stiffness.joint_bounds is not None:
        pairs = np.array(inp.task.stiffness.bound_pairs(n), float)
        return pairs[:, 0].copy(), pairs[:, 1].copy()
    chosen_within = inp.arrays.get("kj_bounds")  # task.yaml keeps the chosen Kj, result.npz its bounds
    if chosen_within is not None and chosen_within.shape == (n, 2) and np.all(np.isfinite(chosen_within)):
        return chosen_within[:, 0].copy(), chosen_within[:, 1].copy()
    return np.full(n, DEFAULT_UNIFORM[0]), np.full(n, DEFAULT_UNIFORM[1])


def path_frames(tangent: np.ndarray) -> np.ndarray:
    """(…,3) tangents → (…,3,3) rows along, lateral, normal (see simulate_schema)."""
    t = tangent / np.linalg.norm(tangent, axis=-1, keepdims=True)
    lat = np.cross(np.array([0.0, 0.0, 1.0]), t)
    small = np.linalg.norm(lat, axis=-1) < 1e-6
    if np.any(small):
        lat[small] = np.cross(np.array([0.0, 1.0, 0.0]), t[small])  # vertical tangent: lateral = world x (or −x)
    lat /= np.linalg.norm(lat, axis=-1, keepdims=True)
    nor = np.cross(t, lat)
    return np.stack([t, lat, nor], axis=-2)


def trajectory_times(arrays: dict[str, Any], sim: Simulate) -> np.ndarray:
    """(N,) time of each waypoint from 0 [s]: result.npz's `t` when timed, else spread evenly over
    `simulate.duration` (default max(1 s, 1 s per 100 waypoints)).
    """
    t = np.asarray(arrays["t"], float)
    n = len(t)
    if bool(arrays["timed"]):
        return np.asarray(t - t[0])
    dur = sim.duration if sim.duration is not None else max(1.0, n / 100.0)
    return np.linspace(0.0, dur, n)


def active_world(arrays: dict[str, Any], key: str = "active_k_world") -> np.ndarray | None:
    """(N,3,3) active Cartesian stiffness per waypoint [N/m, world] from result.npz
    (`active_k_world` for the optimised q, `baseline_active_k_world` for the baseline), or None.
    """
    k = arrays.get(key)
    return None if k is None else np.asarray(k, float)
