"""The task's `trajectory:` section: a line, polyline, circle or CSV path, and its orientation."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Self

from pydantic import Field, field_validator, model_validator

from gcss_cli.task.types import Float, Int, Strict, Vec3


class Orientation(Strict):
    """End-effector orientation held along the path (world frame)."""

    rpy_deg: Vec3 | None = None
    quat_xyzw: Annotated[list[Float], Field(min_length=4, max_length=4)] | None = None

    @model_validator(mode="after")
    def _one_of(self) -> Self:
        if (self.rpy_deg is None) == (self.quat_xyzw is None):
            raise ValueError("give exactly one of 'rpy_deg' or 'quat_xyzw'")
        if self.quat_xyzw is not None and math.sqrt(sum(v * v for v in self.quat_xyzw)) < 1e-9:
            raise ValueError("'quat_xyzw' must not be the zero quaternion")
        return self


class _PathBase(Strict):
    orientation: Orientation | None = None
    samples: Int = Field(100, ge=2, le=1_000_000, description="waypoints, both ends included")
    duration: Float | None = Field(None, gt=0, description="s; when set the path is timed")


class LinePath(_PathBase):
    """Straight line from `start` to `end` (or `start + offset`) [m, world]."""

    type: Literal["line"]
    start: Vec3 | None = None
    end: Vec3 | None = None
    offset: Vec3 | None = None

    @model_validator(mode="after")
    def _end_or_offset(self) -> Self:
        if (self.end is None) == (self.offset is None):
            raise ValueError("give exactly one of 'end' or 'offset'")
        return self


class PolylinePath(_PathBase):
    """Corners [m, world], sampled evenly by arc length."""

    type: Literal["polyline"]
    points: Annotated[list[Vec3], Field(min_length=2)]


class CirclePath(_PathBase):
    """Arc of a circle [m]; angle 0 is world x projected into the plane (y if normal ∥ x)."""

    type: Literal["circle"]
    center: Vec3
    radius: Float = Field(gt=0)
    normal: Vec3 = [0.0, 0.0, 1.0]  # noqa: RUF012 (a pydantic field: copied per instance)
    start_angle_deg: Float = 0.0
    sweep_deg: Float = 360.0

    @field_validator("sweep_deg")
    @classmethod
    def _sweeps(cls, v: Any) -> Any:
        if v == 0:
            raise ValueError("must not be 0 (a circle path has to move); found 0")
        return v

    @field_validator("normal")
    @classmethod
    def _nonzero(cls, v: Any) -> Any:
        if math.sqrt(sum(x * x for x in v)) < 1e-9:
            raise ValueError("normal must not be the zero vector")
        return v


class CsvPath(Strict):
    """Waypoints from a CSV file with columns t,x,y,z and optional qx,qy,qz,qw."""

    type: Literal["csv"]
    file: str
    orientation: Orientation | None = None


Trajectory = Annotated[LinePath | PolylinePath | CirclePath | CsvPath, Field(discriminator="type")]
