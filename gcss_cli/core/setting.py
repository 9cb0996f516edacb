"""What the solvers need to know of a task: arrays, and the task's solver and verify sections as validated."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcss_cli.model.clearance import Clearance
from gcss_cli.model.ellipse import MAJOR_RATIO
from gcss_cli.model.robots import Arm
from gcss_cli.task.path import SampledPath
from gcss_cli.task.sections import Solver, Verify


@dataclass
class Resolved:
    """Everything the later stages need, checked against the robot: arrays and small
    settings, no schema inside.
    """

    task_file: Path  # where the task came from (for messages)
    arm: Arm
    path: SampledPath
    sel: np.ndarray  # (m,3) rows of S
    desired: np.ndarray  # (N,m) unit desired major axis, S coordinates
    pose_idx: np.ndarray  # held pose components (indices into x,y,z,rx,ry,rz)
    kj: np.ndarray | None  # (n,) fixed joint stiffness [N·m/rad], or None
    kj_bounds: np.ndarray | None  # (n,2) [N·m/rad], or None
    mode: str  # along | perpendicular
    alpha: float  # Eq. 11
    space: str  # xy | xz | yz | xyz
    held: tuple[str, ...]  # held pose components, by name (x, y, z, rx, ry, rz)
    solver: Solver  # the task's sections as validated (frozen): their defaults are the schema's
    verify: Verify
    # (n,) largest change of Kj: [N·m/rad/s] when the path is timed, [N·m/rad per waypoint]
    # when not; None: Kj is constant along the path
    kj_rate: np.ndarray | None = None
    # the scene's clearance (`model.clearance`); None: nothing checked (no pair to check)
    clearance: Clearance | None = None
    clearance_activation: float = 0.05  # [m] pairs within this of the margin enter the constraints
    clearance_unchecked: str = ""  # why the scene could not be checked (its check fails then), or ""
    # ((n,) acceleration [rad/s²], (n,) jerk [rad/s³]) within which a controller plays a timed
    # path (its `controller:` section); None: the trajectory method knows only the step bounds
    motion_limits: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def scheduled(self) -> bool:
        """Whether Kj changes along the path (a schedule, within `kj_rate`)."""
        return self.kj_rate is not None

    def kj_steps(self) -> np.ndarray:
        """(N−1, n) largest change of Kj between consecutive waypoints [N·m/rad]."""
        assert self.kj_rate is not None
        dt = np.diff(self.path.t) if self.path.timed else np.ones(self.path.n - 1)
        steps: np.ndarray = dt[:, None] * self.kj_rate[None, :]
        return steps

    @property
    def major_ratio(self) -> float:
        """The least λ1/λ2 the exact-axis conditions ask in 3-D: the task's
        `verify.min_major_ratio`, and at least `ellipse.MAJOR_RATIO` (where the two largest
        stiffnesses are equal the major axis is undefined, so 1 is never aimed at).
        """
        return max(MAJOR_RATIO, float(self.verify.min_major_ratio))

    @property
    def desired_world(self) -> np.ndarray:
        """The desired direction per waypoint in world coordinates (N,3), unit."""
        world: np.ndarray = self.desired @ self.sel
        return world
