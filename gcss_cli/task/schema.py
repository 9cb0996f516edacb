"""The task file: a pydantic schema validated once at the edge (reference: docs/task-file.md).

`load_task(path)` reads YAML, validates it, and turns every problem into a
`TaskError` naming the file, the field path as written in YAML and the reason.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, ClassVar

from pydantic import BaseModel, ValidationError, field_validator

from gcss_cli.errors import Problem, TaskError, did_you_mean
from gcss_cli.task.messages import bad
from gcss_cli.task.messages import found as _found
from gcss_cli.task.placement import GridAxis, Placement, Setting
from gcss_cli.task.scene import Scene
from gcss_cli.task.sections import (
    POSE_COMPONENTS,
    Active,
    Constraints,
    Controller,
    Robot,
    Schedule,
    Solver,
    Stiffness,
    Verify,
)
from gcss_cli.task.simulate import Simulate
from gcss_cli.task.trajectory import CirclePath, CsvPath, LinePath, Orientation, PolylinePath, Trajectory
from gcss_cli.task.types import Strict, Vec3

__all__ = ["POSE_COMPONENTS", "Active", "CirclePath", "Constraints", "Controller", "CsvPath", "GridAxis", "LinePath",
           "Orientation", "Placement", "PolylinePath", "Robot", "Schedule", "Setting", "Simulate", "Solver",
           "Stiffness", "Strict", "Task", "Trajectory", "Vec3", "Verify", "load_task", "problems_from_validation",
           "read_yaml", "task_from_dict"]


class Task(Strict):
    """A task file: the robot, the path, the stiffness goal and the optional stages (docs/task-file.md)."""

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
    def _plain_name(cls, v: Any) -> Any:
        # the default output folder is out/<name>: a name must not climb out of it
        if v is not None and (not v.strip() or v.strip() in (".", "..") or "/" in v or "\\" in v):
            raise bad("must be a plain, non-empty name without '/' (it names the output folder out/<name>)", "", v)
        return v

    @field_validator("output")
    @classmethod
    def _nonempty_output(cls, v: Any) -> Any:
        if v is not None and not v.strip():
            raise bad("must be a folder path, not empty", "", v)
        return v


_BOUND_WORDS = {"greater_than": (">", "gt"), "greater_than_equal": ("≥", "ge"), "less_than": ("<", "lt"),
                "less_than_equal": ("≤", "le")}


def _message(e: dict[str, Any]) -> str:
    """One pydantic error → 'what is allowed; found what'."""
    t, ctx, msg = e["type"], e.get("ctx") or {}, str(e["msg"])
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


def _field_path(loc: tuple[Any, ...], raw: dict[str, Any] | None) -> str:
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


def _allowed_keys(loc: tuple[Any, ...]) -> list[str]:
    """Keys allowed in the section that `loc` points into (for 'did you mean')."""
    model: type[BaseModel] | None = Task
    for part in loc[:-1]:
        if model is None:
            return []
        if part in ("line", "polyline", "circle", "csv"):
            paths: dict[str, type[BaseModel]] = {"line": LinePath, "polyline": PolylinePath, "circle": CirclePath,
                                                 "csv": CsvPath}
            model = paths[part]
            continue
        f = model.model_fields.get(part) if isinstance(part, str) else None
        if f is None:
            return []
        ann = f.annotation
        model = next((a for a in getattr(ann, "__args__", (ann,)) if isinstance(a, type) and issubclass(a, BaseModel)), None)
    return list(model.model_fields) if model is not None else []


def problems_from_validation(err: ValidationError, raw: dict[str, Any], file: str) -> list[Problem]:
    """Every pydantic error as a `Problem` naming the field as written in YAML, once each."""
    problems: list[Problem] = []
    for e in err.errors(include_url=False):
        loc = tuple(e["loc"])
        field = _field_path(loc, raw) + str((e.get("ctx") or {}).get("at", ""))
        msg = _message(dict(e))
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


def _yaml_loader() -> Any:
    """A SafeLoader that records duplicate mapping keys (PyYAML keeps the last one silently)."""
    import yaml

    class Loader(yaml.SafeLoader):  # type: ignore[misc]  # PyYAML has no types here
        duplicates: ClassVar[list[str]] = []

    Loader.duplicates = []

    def construct_mapping(loader: Any, node: Any, deep: bool = False) -> Any:
        loader.flatten_mapping(node)
        seen: dict[Any, Any] = {}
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


def read_yaml(text: str) -> Any:
    """YAML text as the task loader reads it (`1e-8` a number); `yaml.YAMLError` when it is
    not YAML. Duplicate keys are not reported here (`load_task` does).
    """
    import yaml

    return yaml.load(text, Loader=_yaml_loader())


def load_task(path: str | Path) -> tuple[Task, dict[str, Any]]:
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


def task_from_dict(raw: dict[str, Any], file: str = "") -> Task:
    """Validate a task given as a mapping (as read from YAML). Raises `TaskError` listing
    every problem; `file` names the source in the messages.
    """
    if not isinstance(raw, dict):
        raise TaskError(f"the task is {_found(raw)}; expected a mapping", file=file)
    try:
        return Task.model_validate(raw)
    except ValidationError as e:
        err = TaskError(problems_from_validation(e, raw, file))
        err.raw = raw
        raise err from e
