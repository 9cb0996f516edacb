"""The task's `robot:`, `constraints:`, `stiffness:`, `solver:`, `verify:` and `controller:` sections."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Self, cast

from pydantic import ConfigDict, Field, field_validator, model_validator

from gcss_cli.task.messages import bad
from gcss_cli.task.types import Bool, Float, Int, Strict

PoseComponent = Literal["x", "y", "z", "rx", "ry", "rz"]
POSE_COMPONENTS: tuple[PoseComponent, ...] = ("x", "y", "z", "rx", "ry", "rz")


class Robot(Strict):
    """An example-robot-data arm by `name`, or a `urdf` path (relative to the task file)."""

    name: str | None = None
    urdf: str | None = None
    end_effector: str | None = None
    locked_joints: list[str] | None = None
    q0: list[Float] | None = Field(None, description="rad, one per actuated joint")
    package_dirs: list[str] | None = Field(
        None, description="folders holding the packages of the URDF's `package://` meshes (relative to the task "
                          "file); searched before ROS_PACKAGE_PATH and the URDF's own folders")

    @model_validator(mode="after")
    def _name_or_urdf(self) -> Self:
        if (self.name is None) == (self.urdf is None):
            raise ValueError("give exactly one of 'name' or 'urdf'")
        return self


class Constraints(Strict):
    """`constraints:` which components of the end-effector pose are held on the path."""

    pose: list[PoseComponent] = list(POSE_COMPONENTS)  # noqa: RUF012 (a pydantic field: copied per instance)

    @field_validator("pose")
    @classmethod
    def _unique(cls, v: Any) -> Any:
        if len(set(v)) != len(v):
            raise ValueError("pose components must not repeat")
        if not v:
            raise ValueError("hold at least one pose component")
        return [c for c in POSE_COMPONENTS if c in v]


class Schedule(Strict):
    """Joint stiffness chosen at every waypoint within `joint_bounds` (variable-stiffness
    actuators, joint-impedance control), changing at most `rate_limit` per joint.
    """

    rate_limit: Annotated[Float, Field(ge=0)] | Annotated[list[Annotated[Float, Field(ge=0)]], Field(min_length=1)] = (
        Field(description="largest change of each joint's stiffness: N·m/rad per second when the path is timed, "
                          "per waypoint when it is not; one value, or one per joint"))


class Active(Strict):
    """The active stiffness a controller adds where the passive shaping falls short
    (docs/method.md, "Active stiffness"): at every waypoint the least positive semi-definite
    Cartesian stiffness that puts the total's major axis on the task's with λmax/λmin ≥
    `min_ratio` (default α) where the passive major axis misses the axis threshold; zero where
    it meets the threshold alone (as the passive result is verified).
    """

    kind: Literal["cartesian"] = Field(
        "cartesian", description="cartesian: a stiffness [N/m] on the end-effector position in the stiffness space, "
                                 "as a Cartesian impedance controller adds it (its joint-space image is in result.npz)")
    max_eigenvalue: Float | None = Field(None, gt=0, description="N/m; the largest active stiffness the controller "
                                                                 "may add in any direction, per waypoint")
    min_ratio: Float | None = Field(None, ge=1, description="λmax/λmin the total must reach where the active part "
                                                            "is needed; default α. 1: the major axis alone")
    ratio_margin: Float = Field(1e-9, ge=0, le=0.1, description="relative margin on α the active part leaves, so that "
                                                                "round-off never puts a ratio below α")


class Stiffness(Strict):
    """Eq. 9–11: mode, α and joint stiffness Kj [N·m/rad]; optionally an active part."""

    mode: Literal["along", "perpendicular"]
    alpha: Float = Field(gt=1, description="maximal axis ratio λmax/λmin (Eq. 11)")
    space: Literal["xy", "xz", "yz", "xyz"] = "xyz"
    joint: Annotated[list[Annotated[Float, Field(gt=0)]], Field(min_length=1)] | None = None
    joint_bounds: list[float] | list[list[float]] | None = None
    schedule: Schedule | None = None
    active: Active | None = None

    @field_validator("joint_bounds", mode="before")
    @classmethod
    def _bounds(cls, v: Any) -> Any:
        """One pair [lower, upper] or one pair per joint; every bound finite, > 0, lower ≤ upper.

        Checked by hand so that the message names the exact entry (`joint_bounds[3][0]`).
        """
        if v is None:
            return v
        shape = "expected one pair [lower, upper] or one pair per joint [[lower, upper], ...]"
        if not isinstance(v, list) or not v:
            raise bad(shape, "", v)
        flat = not any(isinstance(x, list) for x in v)
        pairs = [v] if flat else v
        out = []
        for k, pair in enumerate(pairs):
            at = "" if flat else f"[{k}]"
            if not isinstance(pair, list) or len(pair) != 2:
                raise bad(shape, at, pair)
            vals = []
            for j, x in enumerate(pair):
                if isinstance(x, bool) or not isinstance(x, (int, float)):
                    raise bad("expected a number", f"{at}[{j}]", x)
                f = float(x)
                if not math.isfinite(f) or f <= 0:
                    raise bad("a stiffness bound must be finite and > 0", f"{at}[{j}]", x)
                vals.append(f)
            if vals[0] > vals[1]:
                raise bad(f"lower bound {vals[0]:g} is above upper bound {vals[1]:g}", at, pair)
            out.append(vals)
        return out[0] if flat else out

    @model_validator(mode="after")
    def _joint_or_bounds(self) -> Self:
        if self.joint is None and self.joint_bounds is None:
            raise ValueError("give 'joint' (fixed Kj) or 'joint_bounds' (Kj chosen by the initial-stiffness stage)")
        if self.joint is not None and self.joint_bounds is not None:
            # one would silently win over the other: refused like every other ambiguity
            raise ValueError("stiffness.joint (a fixed Kj) and stiffness.joint_bounds (Kj chosen within them by "
                             "the initial-stiffness stage, Eq. 13) are both given; keep one of them")
        if self.schedule is not None and self.joint_bounds is None:
            raise ValueError("stiffness.schedule chooses Kj at every waypoint within stiffness.joint_bounds: "
                             "give joint_bounds (instead of joint)")
        return self

    def bound_pairs(self, n: int) -> list[tuple[float, float]]:
        """Per-joint (lower, upper) [N·m/rad]; one pair is repeated for every joint."""
        b = self.joint_bounds
        if b is None:
            return []
        if all(isinstance(v, (int, float)) for v in b):
            one = cast(list[float], b)
            if len(one) != 2:
                raise ValueError("joint_bounds: one pair [lower, upper] or one pair per joint")
            return [(float(one[0]), float(one[1]))] * n
        pairs = cast(list[list[float]], b)
        for pair in pairs:
            if len(pair) != 2:
                raise ValueError("joint_bounds: each entry must be a pair [lower, upper]")
        return [(float(lo), float(hi)) for lo, hi in pairs]


# The waypoint solvers' stopping tolerance where the task gives no `solver.ftol`, a rule per
# method: gn-sqp stops once an iteration lowers ‖r‖² by less than this fraction (below 1e-8
# Gauss–Newton on a nonzero residual only adds linear-rate iterations); scipy's SLSQP once
# its objective changes by less than this absolute amount.
DEFAULT_FTOL = {"gn-sqp": 1e-8, "slsqp": 1e-10}
_FTOL_TEXT = {method: f"{value:g}".replace("e-0", "e-") for method, value in DEFAULT_FTOL.items()}  # 1e-8, not 1e-08


class Solver(Strict):
    """`solver:` the method, strategy and tolerances of the optimise stage."""

    model_config = ConfigDict(frozen=True)  # the stages receive it as it is (merged with Strict's)

    ftol: Float | None = Field(None, gt=0, description="the waypoint solver's stopping tolerance; default: "
                                                       f"{_FTOL_TEXT['gn-sqp']} for gn-sqp (relative decrease), "
                                                       f"{_FTOL_TEXT['slsqp']} for slsqp (absolute)")
    ctol: Float = Field(1e-6, gt=0, description="pose constraint tolerance [m, rad]: a waypoint holding the pose to "
                                                 "this counts as solved (gn-sqp projects onto the pose to 1e-10, or "
                                                 "to ctol where that is tighter)")
    maxiter: Int = Field(200, ge=1)
    method: Literal["gn-sqp", "slsqp"] = Field("gn-sqp", description="gn-sqp: gcss's Gauss–Newton SQP; slsqp: scipy's (the paper's)")
    strategy: Literal["global", "greedy"] = Field(
        "global", description="greedy: the paper's per-waypoint sweep; global: the sweep, and where it misses, a "
                              "global search over each waypoint's self-motion manifold refined as one whole-path problem")
    time_limit_s: Float | None = Field(None, gt=0, description="s; when set, the search returns the best executable "
                                                               "trajectory found by then")
    searches: Int = Field(2, ge=1, le=16, description="independent global searches (random seeds seed, seed + 1, "
                                                      "…), side by side in processes where there are cores; the best "
                                                      "result is kept")
    seed: Int = Field(0, ge=0, description="the first global search's random seed")
    initial_stiffness_waypoints: Int = Field(3, ge=3, description="Eq. 13 uses 3: first, middle, last")
    initial_stiffness_starts: Int = Field(4, ge=1)
    jump_threshold_rad: Float = Field(0.5, gt=0, description="largest joint step between waypoints when untimed")
    certify: Bool = Field(False, description="also compute a lower bound on the mean axis error of any executable "
                                             "trajectory and the result's gap to it, where each waypoint's "
                                             "self-motion is a curve (docs/diagnostics.md)")

    def ftol_for(self, method: str | None = None) -> float:
        """The stopping tolerance of `method` (default: the task's `method`): `ftol` as the
        task gives it, else DEFAULT_FTOL of the method.
        """
        return self.ftol if self.ftol is not None else DEFAULT_FTOL[method or self.method]


class Verify(Strict):
    """`verify:` the thresholds of the independent checks."""

    model_config = ConfigDict(frozen=True)  # the stages receive it as it is (merged with Strict's)

    max_axis_error_deg: Float = Field(1.0, ge=0)
    max_position_error_m: Float = Field(1e-4, gt=0)
    max_orientation_error_rad: Float = Field(1e-3, gt=0)
    min_major_ratio: Float = Field(1.01, ge=1, description="3-D ellipsoid along the motion: the least λ1/λ2 "
                                                            "(largest over second-largest stiffness) at every "
                                                            "waypoint, so the major axis is distinct; the exact-axis "
                                                            "conditions ask it too (at least 1.01); 1 accepts any")


class Controller(Strict):
    """The controller-rate trajectory (`controller.csv`); every key optional.

    rate_hz 1000: the Panda's (libfranka) and ros2_control's usual joint-impedance rate.
    acceleration_limit [rad/s²] and jerk_limit [rad/s³] per joint: default the vendor's where
    published (Panda: libfranka kMaxJointAcceleration, kMaxJointJerk); velocity limits are
    the URDF's.
    """

    rate_hz: Float = Field(1000.0, gt=0, le=100_000, description="Hz, controller sample rate")
    acceleration_limit: Annotated[list[Annotated[Float, Field(gt=0)]], Field(min_length=1)] | None = Field(
        None, description="rad/s² per joint; default the vendor's (Panda: libfranka)")
    jerk_limit: Annotated[list[Annotated[Float, Field(gt=0)]], Field(min_length=1)] | None = Field(
        None, description="rad/s³ per joint; default the vendor's (Panda: libfranka)")
    velocity_scale: Float = Field(1.0, gt=0, le=1, description="fraction of the URDF velocity limits used")
    acceleration_scale: Float = Field(1.0, gt=0, le=1, description="fraction of the acceleration limits used")
    approach: Bool = Field(True, description="start with a rest-to-rest move from robot.q0 to the first waypoint")
    rest_to_rest: Bool = Field(True, description="zero velocity at both ends of the path")
