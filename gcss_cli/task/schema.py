"""The task file: a pydantic schema validated once at the edge (reference: docs/task-file.md).

`load_task(path)` reads YAML, validates it, and turns every problem into a
`TaskError` naming the file, the field path as written in YAML and the reason.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic_core import PydanticCustomError

from gcss_cli.errors import Problem, TaskError, did_you_mean
from gcss_cli.task.scene import Scene
from gcss_cli.task.simulate import Simulate
from gcss_cli.task.types import Bool, Float, Int

Vec3 = Annotated[list[Float], Field(min_length=3, max_length=3)]
POSE_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")


class Strict(BaseModel):
    """Base for every section: unknown keys are errors, NaN/inf refused; the scalar types
    (`task.types`) refuse a value of another kind (`alpha: "10"`)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Orientation(Strict):
    """End-effector orientation held along the path (world frame)."""

    rpy_deg: Vec3 | None = None
    quat_xyzw: Annotated[list[Float], Field(min_length=4, max_length=4)] | None = None

    @model_validator(mode="after")
    def _one_of(self):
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
    radius: Float = Field(gt=0)
    normal: Vec3 = [0.0, 0.0, 1.0]
    start_angle_deg: Float = 0.0
    sweep_deg: Float = 360.0

    @field_validator("sweep_deg")
    @classmethod
    def _sweeps(cls, v):
        if v == 0:
            raise ValueError("must not be 0 (a circle path has to move); found 0")
        return v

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


Trajectory = Annotated[LinePath | PolylinePath | CirclePath | CsvPath, Field(discriminator="type")]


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


class Schedule(Strict):
    """Joint stiffness chosen at every waypoint within `joint_bounds` (variable-stiffness
    actuators, joint-impedance control), changing at most `rate_limit` per joint."""

    rate_limit: Annotated[Float, Field(ge=0)] | Annotated[list[Annotated[Float, Field(ge=0)]], Field(min_length=1)] = (
        Field(description="largest change of each joint's stiffness: N·m/rad per second when the path is timed, "
                          "per waypoint when it is not; one value, or one per joint"))


class Active(Strict):
    """The active stiffness a controller adds where the passive shaping falls short
    (docs/method.md, "Active stiffness"): at every waypoint the least positive semi-definite
    Cartesian stiffness that puts the total's major axis on the task's with λmax/λmin ≥
    `min_ratio` (default α) where the passive major axis misses the axis threshold; zero where
    it meets the threshold alone (as the passive result is verified)."""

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
    def _bounds(cls, v: Any):
        """One pair [lower, upper] or one pair per joint; every bound finite, > 0, lower ≤ upper.

        Checked by hand so that the message names the exact entry (`joint_bounds[3][0]`)."""
        if v is None:
            return v
        shape = "expected one pair [lower, upper] or one pair per joint [[lower, upper], ...]"
        if not isinstance(v, list) or not v:
            raise _bad(shape, "", v)
        flat = not any(isinstance(x, list) for x in v)
        pairs = [v] if flat else v
        out = []
        for k, pair in enumerate(pairs):
            at = "" if flat else f"[{k}]"
            if not isinstance(pair, list) or len(pair) != 2:
                raise _bad(shape, at, pair)
            vals = []
            for j, x in enumerate(pair):
                if isinstance(x, bool) or not isinstance(x, (int, float)):
                    raise _bad("expected a number", f"{at}[{j}]", x)
                f = float(x)
                if not math.isfinite(f) or f <= 0:
                    raise _bad("a stiffness bound must be finite and > 0", f"{at}[{j}]", x)
                vals.append(f)
            if vals[0] > vals[1]:
                raise _bad(f"lower bound {vals[0]:g} is above upper bound {vals[1]:g}", at, pair)
            out.append(vals)
        return out[0] if flat else out

    @model_validator(mode="after")
    def _joint_or_bounds(self):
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
            if len(b) != 2:
                raise ValueError("joint_bounds: one pair [lower, upper] or one pair per joint")
            return [(float(b[0]), float(b[1]))] * n
        for pair in b:
            if len(pair) != 2:
                raise ValueError("joint_bounds: each entry must be a pair [lower, upper]")
        return [(float(lo), float(hi)) for lo, hi in b]


class Solver(Strict):
    ftol: Float | None = Field(None, gt=0, description="the waypoint solver's stopping tolerance; default: 1e-8 for "
                                                       "gn-sqp (relative decrease), 1e-10 for slsqp (absolute)")
    ctol: Float = Field(1e-6, gt=0, description="pose constraint tolerance [m, rad]")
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


class Verify(Strict):
    max_axis_error_deg: Float = Field(1.0, ge=0)
    max_position_error_m: Float = Field(1e-4, gt=0)
    max_orientation_error_rad: Float = Field(1e-3, gt=0)
    min_major_ratio: Float | None = Field(None, ge=1, description="3-D ellipsoid along the motion: the least "
                                                                   "λ1/λ2 (largest over second-largest stiffness) "
                                                                   "at every waypoint; default not checked")


class Controller(Strict):
    """The controller-rate trajectory (`controller.csv`); every key optional.

    rate_hz 1000: the Panda's (libfranka) and ros2_control's usual joint-impedance rate.
    acceleration_limit [rad/s²] and jerk_limit [rad/s³] per joint: default the vendor's where
    published (Panda: libfranka kMaxJointAcceleration, kMaxJointJerk); velocity limits are
    the URDF's."""

    rate_hz: Float = Field(1000.0, gt=0, le=100_000, description="Hz, controller sample rate")
    acceleration_limit: Annotated[list[Annotated[Float, Field(gt=0)]], Field(min_length=1)] | None = Field(
        None, description="rad/s² per joint; default the vendor's (Panda: libfranka)")
    jerk_limit: Annotated[list[Annotated[Float, Field(gt=0)]], Field(min_length=1)] | None = Field(
        None, description="rad/s³ per joint; default the vendor's (Panda: libfranka)")
    velocity_scale: Float = Field(1.0, gt=0, le=1, description="fraction of the URDF velocity limits used")
    acceleration_scale: Float = Field(1.0, gt=0, le=1, description="fraction of the acceleration limits used")
    approach: Bool = Field(True, description="start with a rest-to-rest move from robot.q0 to the first waypoint")
    rest_to_rest: Bool = Field(True, description="zero velocity at both ends of the path")


class GridAxis(Strict):
    """Values along one axis of a placement grid: a list (`values`), or `min`, `max` and
    `step` (min, min + step, … up to max, max included when it lies on the grid)."""

    values: Annotated[list[Float], Field(min_length=1)] | None = None
    min: Float | None = None
    max: Float | None = None
    step: Float | None = Field(None, gt=0)

    @model_validator(mode="before")
    @classmethod
    def _list_is_values(cls, v: Any):
        return {"values": v} if isinstance(v, list) else v  # `x: [0, 0.1]` is short for `x: {values: [0, 0.1]}`

    @model_validator(mode="after")
    def _one_form(self):
        ranged = (self.min, self.max, self.step)
        if self.values is not None:
            if any(v is not None for v in ranged):
                raise ValueError("give either 'values' or 'min', 'max' and 'step', not both")
        elif any(v is None for v in ranged):
            missing = [k for k, v in zip(("min", "max", "step"), ranged) if v is None]
            raise ValueError(f"give 'values', or 'min', 'max' and 'step' (missing: {', '.join(missing)})")
        elif self.max < self.min:
            raise ValueError(f"max {self.max:g} is below min {self.min:g}")
        elif (self.max - self.min) / self.step > 10_000:
            raise ValueError(f"{(self.max - self.min) / self.step:.0f} steps from min to max; at most 10000")
        return self

    def grid(self) -> list[float]:
        """The axis' values, in the unit of the field that holds it."""
        if self.values is not None:
            return [float(v) for v in self.values]
        count = math.floor((self.max - self.min) / self.step + 1e-9) + 1
        # rounded so that 0.1 + 2·0.05 reads 0.2 in placements.csv and task.yaml; + 0.0 turns -0.0 into 0.0
        return [round(self.min + k * self.step, 12) + 0.0 for k in range(count)]


class Setting(Strict):
    """One stiffness setting a placement study compares: the keys given replace those of
    `stiffness`. A `joint` without `joint_bounds` drops the task's joint_bounds (Kj is
    fixed), `joint_bounds` without `joint` drops the task's joint (Eq. 13 chooses Kj)."""

    name: str | None = None
    mode: Literal["along", "perpendicular"] | None = None
    alpha: Float | None = Field(None, gt=1)
    joint: Annotated[list[Annotated[Float, Field(gt=0)]], Field(min_length=1)] | None = None
    joint_bounds: list[float] | list[list[float]] | None = None

    @field_validator("joint_bounds", mode="before")
    @classmethod
    def _bounds(cls, v: Any):
        return Stiffness._bounds(v)


class Placement(Strict):
    """`gcss place`: the task's path moved rigidly over a grid. Each placement rotates the
    path by `rotation_deg` [deg] about the vertical (world z) axis through `pivot` [m, world;
    default: the mean of the path's waypoints], then shifts it by (x, y, z) [m, world]."""

    x: GridAxis = GridAxis(values=[0.0])
    y: GridAxis = GridAxis(values=[0.0])
    z: GridAxis = GridAxis(values=[0.0])
    rotation_deg: GridAxis = GridAxis(values=[0.0])
    pivot: Vec3 | None = None
    settings: Annotated[list[Setting], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _not_too_many(self):
        count = (len(self.x.grid()) * len(self.y.grid()) * len(self.z.grid()) * len(self.rotation_deg.grid())
                 * len(self.settings or [None]))
        if count > 1_000_000:
            raise ValueError(f"the grid has {count} placements; at most 1000000")
        return self


class Task(Strict):
    name: str | None = None
    robot: Robot
    trajectory: Trajectory
    constraints: Constraints = Constraints()
    stiffness: Stiffness
    solver: Solver = Solver()
    verify: Verify = Verify()
    output: str | None = None
    simulate: Simulate | None = None
    controller: Controller | None = None
    placement: Placement | None = None
    scene: Scene = Scene()

    @field_validator("name")
    @classmethod
    def _plain_name(cls, v):
        # the default output folder is out/<name>: a name must not climb out of it
        if v is not None and (not v.strip() or v.strip() in (".", "..") or "/" in v or "\\" in v):
            raise _bad("must be a plain, non-empty name without '/' (it names the output folder out/<name>)", "", v)
        return v

    @field_validator("output")
    @classmethod
    def _nonempty_output(cls, v):
        if v is not None and not v.strip():
            raise _bad("must be a folder path, not empty", "", v)
        return v


def _bad(reason: str, at: str, found) -> PydanticCustomError:
    """A schema error whose message already says what was found; `at` extends the field path."""
    return PydanticCustomError("gcss", "{reason}", {"reason": f"{reason}; found {_found(found)}", "at": at})


def _found(v) -> str:
    """What the YAML held, in YAML words."""
    if isinstance(v, bool):
        return f"{str(v).lower()} (a boolean)"
    if v is None:
        return "nothing (null)"
    if isinstance(v, dict):
        return "a mapping {" + ", ".join(map(str, list(v)[:6])) + (", …" if len(v) > 6 else "") + "}"
    if isinstance(v, list):
        text = repr(v)
        return f"a list of {len(v)}: {text if len(text) <= 60 else text[:57] + '…'}"
    if isinstance(v, str):
        return repr(v) if len(v) <= 60 else repr(v[:57] + "…")
    if isinstance(v, float) and math.isnan(v):
        return ".nan"
    if isinstance(v, float) and math.isinf(v):
        return ".inf" if v > 0 else "-.inf"
    return repr(v)


_BOUND_WORDS = {"greater_than": (">", "gt"), "greater_than_equal": ("≥", "ge"), "less_than": ("<", "lt"),
                "less_than_equal": ("≤", "le")}


def _message(e: dict) -> str:
    """One pydantic error → 'what is allowed; found what'."""
    t, ctx, msg = e["type"], e.get("ctx") or {}, e["msg"]
    found = f"; found {_found(e['input'])}" if "input" in e else ""
    if t == "missing":
        return "required key is missing"
    if t == "gcss":
        return str(ctx["reason"])
    if t in ("bool_not_number", "str_not_number", "float_parsing", "float_type"):
        return "expected a number" + found
    if t in ("int_parsing", "int_type", "int_from_float", "not_whole_number"):
        return "expected a whole number" + found
    if t == "bool_type":
        return "expected true or false" + found
    if t == "finite_number":
        return "must be a finite number (not .nan or .inf)" + found
    if t in _BOUND_WORDS:
        op, key = _BOUND_WORDS[t]
        return f"must be {op} {ctx.get(key)}" + found
    if t == "literal_error":
        options = re.findall(r"'([^']*)'", str(ctx.get("expected", "")))
        hint = did_you_mean(e["input"], options) if isinstance(e.get("input"), str) else ""
        return f"must be one of {', '.join(options)}{found}{hint}"
    if t == "too_short":
        return f"needs at least {ctx.get('min_length')} item(s), found {ctx.get('actual_length')}"
    if t == "too_long":
        return f"allows at most {ctx.get('max_length')} item(s), found {ctx.get('actual_length')}"
    if t in ("dict_type", "model_type", "model_attributes_type"):
        return "expected a mapping (key: value)" + found
    if t == "list_type":
        return "expected a list [...]" + found
    if t == "string_type":
        return "expected text" + found
    if t == "value_error":
        return msg.removeprefix("Value error, ")
    if isinstance(e.get("input"), (dict, list)):
        return msg
    return msg + found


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
        part = str(part)
        if part.startswith("function-") or part in ("list[float]", "list[list[float]]", "float", "int"):
            continue
        out += ("." if out else "") + part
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
    return list(model.model_fields) if model is not None else []


def problems_from_validation(err: ValidationError, raw: dict, file: str) -> list[Problem]:
    problems: list[Problem] = []
    for e in err.errors(include_url=False):
        loc = tuple(e["loc"])
        field = _field_path(loc, raw) + str((e.get("ctx") or {}).get("at", ""))
        msg = _message(e)
        if e["type"] == "extra_forbidden":
            key = str(loc[-1])
            allowed = _allowed_keys(loc)
            msg = f"unknown key '{key}'{did_you_mean(key, allowed)}"
            if allowed:
                msg += f"; allowed here: {', '.join(allowed)}"
        elif e["type"] in ("union_tag_invalid", "union_tag_not_found"):
            types = ["line", "polyline", "circle", "csv"]
            found = e.get("input", {}).get("type") if isinstance(e.get("input"), dict) else None
            if e["type"] == "union_tag_not_found":
                msg = f"required key is missing; allowed: {', '.join(types)}"
            elif isinstance(found, str):
                msg = f"unknown trajectory type '{found}'{did_you_mean(found, types)}; allowed: {', '.join(types)}"
            else:
                msg = f"must be one of {', '.join(types)}; found {_found(found)}"
            field = (field + ".type") if field else "type"
        p = Problem(msg, field=field, file=file)
        if not any(q.field == p.field and q.reason == p.reason for q in problems):
            problems.append(p)
    return problems


EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")


def _yaml_loader():
    """A SafeLoader that records duplicate mapping keys (PyYAML keeps the last one silently)."""
    import yaml

    class Loader(yaml.SafeLoader):
        duplicates: ClassVar[list[str]] = []

    Loader.duplicates = []

    def construct_mapping(loader, node, deep=False):
        loader.flatten_mapping(node)
        seen: dict = {}
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:
                continue  # unhashable key: the base constructor reports it
            if first is not None:
                loader.duplicates.append(
                    f"YAML line {key_node.start_mark.line + 1}, column {key_node.start_mark.column + 1}: "
                    f"duplicate key '{key}' (first at line {first.line + 1}); each key may appear once")
            else:
                seen[key] = key_node.start_mark
        return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)

    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, construct_mapping)
    # YAML 1.1 (PyYAML) reads a float only with a dot: `1e-8` would be text, which the strict
    # schema refuses; YAML 1.2 and every other reader take it as a number
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", EXPONENT_FLOAT, list("-+.0123456789"))
    return Loader


def read_yaml(text: str):
    """YAML text as the task loader reads it (`1e-8` a number); `yaml.YAMLError` when it is
    not YAML. Duplicate keys are not reported here (`load_task` does)."""
    import yaml

    return yaml.load(text, Loader=_yaml_loader())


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
    loader = _yaml_loader()
    try:
        raw = yaml.load(text, Loader=loader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        context = getattr(e, "context", None)
        what = getattr(e, "problem", None) or str(e)
        raise TaskError(f"YAML syntax error: {where}{what}{f' ({context})' if context else ''}", file=file) from None
    except RecursionError:
        raise TaskError("YAML nests too deeply", file=file) from None
    if loader.duplicates:
        raise TaskError([Problem(d, file=file) for d in loader.duplicates])
    sections = "robot:, trajectory:, stiffness: (optional: name:, constraints:, solver:, verify:, output:, placement:)"
    if raw is None:
        raise TaskError(f"the file is empty; expected a mapping with the sections {sections}", file=file)
    if not isinstance(raw, dict):
        raise TaskError(f"the top level is {_found(raw)}; expected a mapping with the sections {sections}", file=file)
    bad_keys = [k for k in raw if not isinstance(k, str)]
    if bad_keys:
        raise TaskError(f"section names must be text; found key {_found(bad_keys[0])}", file=file)
    return task_from_dict(raw, file), raw


def task_from_dict(raw: dict, file: str = "") -> Task:
    """Validate a task given as a mapping (as read from YAML). Raises `TaskError` listing
    every problem; `file` names the source in the messages."""
    if not isinstance(raw, dict):
        raise TaskError(f"the task is {_found(raw)}; expected a mapping", file=file)
    try:
        return Task.model_validate(raw)
    except ValidationError as e:
        err = TaskError(problems_from_validation(e, raw, file))
        err.raw = raw
        raise err from e
