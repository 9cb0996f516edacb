"""The task's `placement:` section: the grid of a `gcss place` study."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Self

from pydantic import Field, field_validator, model_validator

from gcss_cli.task.sections import Stiffness
from gcss_cli.task.types import Float, Strict, Vec3


class GridAxis(Strict):
    """Values along one axis of a placement grid: a list (`values`), or `min`, `max` and
    `step` (min, min + step, … up to max, max included when it lies on the grid).
    """

    values: Annotated[list[Float], Field(min_length=1)] | None = None
    min: Float | None = None
    max: Float | None = None
    step: Float | None = Field(None, gt=0)

    @model_validator(mode="before")
    @classmethod
    def _list_is_values(cls, v: Any) -> Any:
        return {"values": v} if isinstance(v, list) else v  # `x: [0, 0.1]` is short for `x: {values: [0, 0.1]}`

    @model_validator(mode="after")
    def _one_form(self) -> Self:
        lo, hi, step = ranged = (self.min, self.max, self.step)
        if self.values is not None:
            if any(v is not None for v in ranged):
                raise ValueError("give either 'values' or 'min', 'max' and 'step', not both")
        elif lo is None or hi is None or step is None:
            missing = [k for k, v in zip(("min", "max", "step"), ranged) if v is None]
            raise ValueError(f"give 'values', or 'min', 'max' and 'step' (missing: {', '.join(missing)})")
        elif hi < lo:
            raise ValueError(f"max {hi:g} is below min {lo:g}")
        elif (hi - lo) / step > 10_000:
            raise ValueError(f"{(hi - lo) / step:.0f} steps from min to max; at most 10000")
        return self

    def grid(self) -> list[float]:
        """The axis' values, in the unit of the field that holds it."""
        if self.values is not None:
            return [float(v) for v in self.values]
        lo, hi, step = self.min, self.max, self.step
        assert lo is not None and hi is not None and step is not None  # `_one_form`: values, or all three
        count = math.floor((hi - lo) / step + 1e-9) + 1
        # rounded so that 0.1 + 2·0.05 reads 0.2 in placements.csv and task.yaml; + 0.0 turns -0.0 into 0.0
        return [round(lo + k * step, 12) + 0.0 for k in range(count)]


class Setting(Strict):
    """One stiffness setting a placement study compares: the keys given replace those of
    `stiffness`. A `joint` without `joint_bounds` drops the task's joint_bounds (Kj is
    fixed), `joint_bounds` without `joint` drops the task's joint (Eq. 13 chooses Kj).
    """

    name: str | None = None
    mode: Literal["along", "perpendicular"] | None = None
    alpha: Float | None = Field(None, gt=1)
    joint: Annotated[list[Annotated[Float, Field(gt=0)]], Field(min_length=1)] | None = None
    joint_bounds: list[float] | list[list[float]] | None = None

    @field_validator("joint_bounds", mode="before")
    @classmethod
    def _bounds(cls, v: Any) -> Any:
        return Stiffness._bounds(v)


class Placement(Strict):
    """`gcss place`: the task's path moved rigidly over a grid. Each placement rotates the
    path by `rotation_deg` [deg] about the vertical (world z) axis through `pivot` [m, world;
    default: the mean of the path's waypoints], then shifts it by (x, y, z) [m, world].
    """

    x: GridAxis = GridAxis(values=[0.0])
    y: GridAxis = GridAxis(values=[0.0])
    z: GridAxis = GridAxis(values=[0.0])
    rotation_deg: GridAxis = GridAxis(values=[0.0])
    pivot: Vec3 | None = None
    settings: Annotated[list[Setting], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _not_too_many(self) -> Self:
        count = (len(self.x.grid()) * len(self.y.grid()) * len(self.z.grid()) * len(self.rotation_deg.grid())
                 * len(self.settings or [None]))
        if count > 1_000_000:
            raise ValueError(f"the grid has {count} placements; at most 1000000")
        return self
