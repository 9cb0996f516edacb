"""The task file: a pydantic schema validated once at the edge (SPEC §3).

`load_task(path)` reads YAML, validates it, and turns every problem into a
`TaskError` naming the file, the field path as written in YAML and the reason.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import Problem, TaskError, did_you_mean

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
POSE_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")


class Strict(BaseModel):
    """Base for every section: unknown keys are errors, NaN/inf refused."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Orientation(Strict):
    """End-effector orientation held along the path (world frame)."""

    rpy_deg: Vec3 | None = None
    quat_xyzw: Annotated[list[float], Field(min_length=4, max_length=4)] | None = None

    @model_validator(mode="after")
    def _one_of(self):
        if (self.rpy_deg is None) == (self.quat_xyzw is None):
            raise ValueError("give exactly one of 'rpy_deg' or 'quat_xyzw'")
        if self.quat_xyzw is not None and math.sqrt(sum(v * v for v in self.quat_xyzw)) < 1e-9:
            raise ValueError("'quat_xyzw' must not be the zero quaternion")
        return self


class _PathBase(Strict):
    orientation: Orientation | None = None
    samples: int = Field(100, ge=2, le=1_000_000, description="waypoints, both ends included")
    duration: float | None = Field(None, gt=0, description="s; when set the path is timed")


class LinePath(_PathBase):
    """Straight line from `start` to `end` (or `start + offset`) [m, world]."""

    type: Literal["line"]
    start: Vec3 | None = None
    end: Vec3 | None = None
    offset: Vec3 | None = None

    @model_validator(mode="after")
    def _end_or_offset(self):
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
    radius: float = Field(gt=0)
    normal: Vec3 = [0.0, 0.0, 1.0]
    start_angle_deg: float = 0.0
    sweep_deg: float = Field(360.0, ne=0)

    @field_validator("normal")
    @classmethod
    def _nonzero(cls, v):
        if math.sqrt(sum(x * x for x in v)) < 1e-9:
            raise ValueError("normal must not be the zero vector")
        return v


class CsvPath(Strict):
    """Waypoints from a CSV file with columns t,x,y,z and optional qx,qy,qz,qw."""

    type: Literal["csv"]
    file: str
    orientation: Orientation | None = None


Trajectory = Annotated[Union[LinePath, PolylinePath, CirclePath, CsvPath], Field(discriminator="type")]


class Robot(Strict):
    """An example-robot-data arm by `name`, or a `urdf` path (relative to the task file)."""

    name: str | None = None
    urdf: str | None = None
    end_effector: str | None = None
    locked_joints: list[str] | None = None
    q0: list[float] | None = Field(None, description="rad, one per actuated joint")

    @model_validator(mode="after")
    def _name_or_urdf(self):
        if (self.name is None) == (self.urdf is None):
            raise ValueError("give exactly one of 'name' or 'urdf'")
        return self


class Constraints(Strict):
    pose: list[Literal["x", "y", "z", "rx", "ry", "rz"]] = list(POSE_COMPONENTS)

    @field_validator("pose")
    @classmethod
    def _unique(cls, v):
        if len(set(v)) != len(v):
            raise ValueError("pose components must not repeat")
        if not v:
            raise ValueError("hold at least one pose component")
        return [c for c in POSE_COMPONENTS if c in v]


class Stiffness(Strict):
    """Eq. 9–11: mode, α and joint stiffness Kj [N·m/rad]."""

    mode: Literal["along", "perpendicular"]
    alpha: float = Field(gt=1, description="maximal axis ratio λmax/λmin (Eq. 11)")
    space: Literal["xy", "xz", "yz", "xyz"] = "xyz"
    joint: list[Annotated[float, Field(gt=0)]] | None = None
    joint_bounds: list[float] | list[list[float]] | None = None

    @model_validator(mode="after")
    def _joint_or_bounds(self):
        if self.joint is None and self.joint_bounds is None:
            raise ValueError("give 'joint' (fixed Kj) or 'joint_bounds' (Kj chosen by the initial-stiffness stage)")
        if self.joint_bounds is not None:
            pairs = self.bound_pairs(1)
            for lo, hi in pairs:
                if not (lo > 0 and hi > 0):
                    raise ValueError("joint_bounds: stiffness bounds must be > 0")
                if lo > hi:
                    raise ValueError(f"joint_bounds: lower {lo} is above upper {hi}")
        return self

    def bound_pairs(self, n: int) -> list[tuple[float, float]]:
        """Per-joint (lower, upper) [N·m/rad]; one pair is repeated for every joint."""
        b = self.joint_bounds
        if b is None:
            return []
        if all(isinstance(v, (int, float)) for v in b):
            if len(b) != 2:
                raise ValueError("joint_bounds: one pair [lower, upper] or one pair per joint")
            return [(float(b[0]), float(b[1]))] * n
        for pair in b:
            if len(pair) != 2:
                raise ValueError("joint_bounds: each entry must be a pair [lower, upper]")
        return [(float(lo), float(hi)) for lo, hi in b]


class Solver(Strict):
    ftol: float = Field(1e-10, gt=0)
    ctol: float = Field(1e-6, gt=0, description="pose constraint tolerance [m, rad]")
    maxiter: int = Field(200, ge=1)
    method: Literal["slsqp", "gn-sqp"] = "slsqp"
    strategy: Literal["greedy", "dp"] = "greedy"
    initial_stiffness_waypoints: int = Field(3, ge=3, description="Eq. 13 uses 3: first, middle, last")
    initial_stiffness_starts: int = Field(4, ge=1)
    jump_threshold_rad: float = Field(0.5, gt=0, description="largest joint step between waypoints when untimed")


class Verify(Strict):
    max_axis_error_deg: float = Field(1.0, ge=0)
    max_position_error_m: float = Field(1e-4, gt=0)
    max_orientation_error_rad: float = Field(1e-3, gt=0)


class Task(Strict):
    name: str | None = None
    robot: Robot
    trajectory: Trajectory
    constraints: Constraints = Constraints()
    stiffness: Stiffness
    solver: Solver = Solver()
    verify: Verify = Verify()
    output: str | None = None
    simulate: dict | None = None


def _field_path(loc: tuple, raw: dict | None) -> str:
    """`("trajectory", "line", "offset", 0)` → `trajectory.offset[0]` (drops union tags)."""
    out = ""
    node = raw
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
            node = node[part] if isinstance(node, list) and part < len(node) else None
            continue
        if isinstance(node, dict) and part not in node and part in ("line", "polyline", "circle", "csv"):
            continue  # discriminated-union tag, not written in YAML
        if part.startswith("function-") or part in ("list[float]", "list[list[float]]", "float", "int"):
            continue
        out += ("." if out else "") + str(part)
        node = node.get(part) if isinstance(node, dict) else None
    return out


def _allowed_keys(loc: tuple) -> list[str]:
    """Keys allowed in the section that `loc` points into (for 'did you mean')."""
    model: type[BaseModel] | None = Task
    for part in loc[:-1]:
        if model is None:
            return []
        if part in ("line", "polyline", "circle", "csv"):
            model = {"line": LinePath, "polyline": PolylinePath, "circle": CirclePath, "csv": CsvPath}[part]
            continue
        f = model.model_fields.get(part) if isinstance(part, str) else None
        if f is None:
            return []
        ann = f.annotation
        model = next((a for a in getattr(ann, "__args__", (ann,)) if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if part == "trajectory":
            model = None
    return list(model.model_fields) if model is not None else []


def problems_from_validation(err: ValidationError, raw: dict, file: str) -> list[Problem]:
    problems = []
    for e in err.errors(include_url=False):
        loc = tuple(e["loc"])
        field = _field_path(loc, raw)
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            key = str(loc[-1])
            msg = f"unknown key '{key}'{did_you_mean(key, _allowed_keys(loc))}"
            allowed = _allowed_keys(loc)
            if allowed:
                msg += f"; allowed here: {', '.join(allowed)}"
        elif e["type"] == "union_tag_invalid" or e["type"] == "union_tag_not_found":
            msg = "trajectory 'type' must be one of: line, polyline, circle, csv"
            found = raw.get("trajectory", {}).get("type") if isinstance(raw.get("trajectory"), dict) else None
            if isinstance(found, str):
                msg = f"unknown trajectory type '{found}'{did_you_mean(found, ['line', 'polyline', 'circle', 'csv'])}; allowed: line, polyline, circle, csv"
        elif "input" in e and e["type"] not in ("missing",) and not isinstance(e["input"], (dict, list)):
            msg = f"{msg} (found {e['input']!r})"
        problems.append(Problem(msg, field=field, file=file))
    return problems


def load_task(path: str | Path) -> tuple[Task, dict]:
    """Read and validate a task file. Returns the task and the raw mapping.

    Raises `TaskError` listing every problem (file, field, reason).
    """
    import yaml

    path = Path(path)
    file = str(path)
    if not path.exists():
        raise TaskError("file not found", file=file)
    if path.is_dir():
        raise TaskError("is a folder, expected a task YAML file", file=file)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise TaskError(f"cannot read: {e}", file=file) from e
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise TaskError(f"YAML syntax error: {where}{getattr(e, 'problem', None) or e}", file=file) from e
    if not isinstance(raw, dict):
        raise TaskError("expected a mapping of sections (robot, trajectory, stiffness, ...)", file=file)
    try:
        task = Task.model_validate(raw)
    except ValidationError as e:
        raise TaskError(problems_from_validation(e, raw, file)) from e
    return task, raw
