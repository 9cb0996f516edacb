"""The `simulate:` section of a task file: what `gcss simulate DIR` runs in MuJoCo.

Path-relative axes ("frame: path") are (along, lateral, normal): along = the path
tangent, lateral = normalise(z_world × along) (horizontal, across the path; world x
when the tangent is vertical), normal = along × lateral.
"""

from __future__ import annotations

from typing import Annotated, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

from gcss_cli.task.types import Bool, Float, Int

Vec3 = Annotated[list[Float], Field(min_length=3, max_length=3)]
Scenario = Literal["gcss", "baseline", "compliant", "stiff"]
SCENARIOS: tuple[Scenario, ...] = ("gcss", "baseline", "compliant", "stiff")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ForceDisturbance(_Strict):
    """A force on the end effector [N], constant (start 0, no end) or a step/pulse in time [s]."""

    force: Vec3
    frame: Literal["path", "world"] = "path"
    start: Float = Field(0.0, ge=0, description="s from the start of the motion")
    end: Float | None = Field(None, gt=0, description="s; none = until the end of the run")

    @model_validator(mode="after")
    def _order(self) -> Self:
        if self.end is not None and self.end <= self.start:
            raise ValueError(f"end {self.end} must be after start {self.start}")
        return self


class Slot(_Strict):
    """A rigid slot (two boxes) along the path from its start, rotated about the start by
    `angle_deg` about the path normal — the paper's rotated aluminium profile.
    """

    angle_deg: Float = Field(0.0, ge=-45, le=45)
    length: Float | None = Field(None, gt=0, description="m; default 2/3 of the path length (then free space)")
    clearance: Float = Field(0.001, ge=0, description="m, each side of the bolt")
    bolt_radius: Float = Field(0.004, gt=0, description="m, sphere carried at the end-effector frame")
    friction: Float = Field(0.3, ge=0, description="sliding friction coefficient bolt/slot")
    wall_thickness: Float = Field(0.01, gt=0)
    wall_height: Float = Field(0.2, gt=0, description="m, tall enough that the bolt cannot leave over the top")


class Probe(_Strict):
    """Static deflection probe: hold each waypoint, push with `force` N along and `force` N
    across the path, settle, compare with the linear prediction C·F.
    """

    force: Float = Field(2.0, gt=0, description="N per axis (along and lateral)")
    waypoints: Int | None = Field(None, ge=2, description="probe this many waypoints evenly spread; none = all")
    tolerance: Float = Field(0.10, gt=0, description="relative |d_sim − C·F| / |C·F| allowed")
    max_settle: Float = Field(5.0, gt=0, description="s of simulated time per waypoint at most")
    enabled: Bool = True


class Simulate(_Strict):
    """MuJoCo scenarios for `gcss simulate DIR`."""

    duration: Float | None = Field(None, gt=0, description="s for untimed results; default 1 s per 100 waypoints")
    hold: Float = Field(1.0, ge=0, description="s simulated after the trajectory end (reference held)")
    timestep: Float = Field(0.001, gt=0, le=0.01)
    damping_ratio: Float = Field(0.7, gt=0, description="D_i = 2 ζ sqrt(Kj_i M_ii)")
    armature: Float = Field(0.1, ge=0, description="kg·m² reflected rotor inertia added per joint")
    end_tolerance: Float = Field(0.005, gt=0, description="m: final EE within this of the path end = reached")
    force_limit: Float | None = Field(None, gt=0, description="N: interaction force above it stops the robot")
    force_filter: Float = Field(0.01, ge=0, description="s: first-order low-pass of the force the limit sees "
                                "(a robot's external-force estimate is filtered; 0 = raw)")
    uniform_stiffness: Annotated[list[Annotated[Float, Field(gt=0)]], Field(min_length=2, max_length=2)] | None = None
    scenarios: list[Scenario] = list(SCENARIOS)
    disturbances: list[ForceDisturbance] = []
    slot: Slot | None = None
    probe: Probe = Probe()

    @model_validator(mode="after")
    def _checks(self) -> Self:
        if len(set(self.scenarios)) != len(self.scenarios) or not self.scenarios:
            raise ValueError("scenarios: give each of gcss, baseline, compliant, stiff at most once (at least one)")
        if self.uniform_stiffness is not None and self.uniform_stiffness[0] > self.uniform_stiffness[1]:
            raise ValueError("uniform_stiffness: [compliant, stiff] with compliant ≤ stiff")
        return self
