"""The `scene:` section of a task: what the arm must stay clear of (reference:
docs/task-file.md, "scene").
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, model_validator
from pydantic_core import PydanticCustomError


def _not_bool(v: object) -> object:
    if isinstance(v, bool):
        raise PydanticCustomError("bool_not_number", "expected a number, found a boolean")
    return v


Float = Annotated[float, BeforeValidator(_not_bool)]
Positive = Annotated[float, BeforeValidator(_not_bool), Field(gt=0)]
Vec3 = Annotated[list[Float], Field(min_length=3, max_length=3)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class MountingPlane(_Strict):
    """The surface the arm stands on: a plane through `point` with unit `normal` towards
    the arm [m, world]; the solid below it is an obstacle.
    """

    point: Vec3 = [0.0, 0.0, 0.0]
    normal: Vec3 = [0.0, 0.0, 1.0]

    @model_validator(mode="after")
    def _normal(self) -> MountingPlane:
        if sum(v * v for v in self.normal) < 1e-12:
            raise ValueError("'normal' must not be the zero vector")
        return self


class CylinderSize(_Strict):
    """A cylinder's radius and length [m]."""

    radius: Positive = Field(description="m")
    length: Positive = Field(description="m, along the cylinder's local z")


class SphereSize(_Strict):
    """A sphere's radius [m]."""

    radius: Positive = Field(description="m")


class MeshFile(_Strict):
    """A mesh file, scaled per axis; its convex hull is the obstacle."""

    file: str = Field(description="STL, OBJ, DAE … relative to the task file; its convex hull is used")
    scale: Annotated[list[Positive], Field(min_length=3, max_length=3)] = [1.0, 1.0, 1.0]


class Obstacle(_Strict):
    """One fixed shape: exactly one of box, cylinder, sphere or mesh, placed at `position`
    [m, world] turned by `rpy_deg` [deg] (roll, pitch, yaw about the world's x, y, z).
    """

    name: str | None = None
    box: Annotated[list[Positive], Field(min_length=3, max_length=3)] | None = Field(
        None, description="full edge lengths x, y, z [m]")
    cylinder: CylinderSize | None = None
    sphere: SphereSize | None = None
    mesh: MeshFile | None = None
    position: Vec3 = [0.0, 0.0, 0.0]
    rpy_deg: Vec3 = [0.0, 0.0, 0.0]

    @model_validator(mode="after")
    def _one_shape(self) -> Obstacle:
        given = [k for k in ("box", "cylinder", "sphere", "mesh") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of 'box', 'cylinder', 'sphere' or 'mesh'"
                             + (f"; found {', '.join(given)}" if given else ""))
        return self

    @property
    def shape(self) -> str:
        """Box | cylinder | sphere | mesh."""
        return next(k for k in ("box", "cylinder", "sphere", "mesh") if getattr(self, k) is not None)


class Scene(_Strict):
    """What null-space motion must stay clear of, and by how much."""

    mounting_plane: MountingPlane | bool = Field(
        True, description="true: the plane z = 0 the base stands on; false: none; or a point and normal")
    obstacles: list[Obstacle] = []
    margin: Float = Field(0.01, ge=0, description="least distance every checked pair keeps [m]")
    self_collision: bool = Field(True, description="the arm's own link pairs, those its SRDF does not disable")
    srdf: str | None = Field(None, description="an SRDF whose disable_collisions pairs are not checked "
                                               "(relative to the task file); default the arm's own, where "
                                               "example-robot-data ships one")
    activation: Float = Field(0.05, gt=0, description="m: a pair enters the solvers' constraints within this "
                                                      "distance of the margin")

    @model_validator(mode="after")
    def _unique_names(self) -> Scene:
        names = [o.name for o in self.obstacles if o.name is not None]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"obstacle names must be unique; repeated: {', '.join(twice)}")
        return self
