"""docs/task-file.md documents every key of the task schema (issue 34): a key added to a
section's pydantic model without a line in the reference fails here, naming it."""

from __future__ import annotations

import re
import typing
from pathlib import Path

from pydantic import BaseModel

from gcss_cli.task.schema import Task

DOC = Path(__file__).resolve().parents[1] / "docs" / "task-file.md"


def models_in(annotation) -> list[type[BaseModel]]:
    """The pydantic models an annotation holds (through Annotated, unions, lists and dicts)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for a in typing.get_args(annotation) for m in models_in(a)]


def schema_keys(model: type[BaseModel] = Task, prefix: str = "", seen: set | None = None) -> list[str]:
    """Every key of the schema as a dotted path (`controller.rate_hz`), sections included."""
    seen = set() if seen is None else seen
    out = []
    for name, f in model.model_fields.items():
        path = f"{prefix}{name}"
        out.append(path)
        for sub in models_in(f.annotation):
            if (sub, path) not in seen:
                seen.add((sub, path))
                out += schema_keys(sub, path + ".", seen)
    return sorted(set(out))


def documented_words(section: str | None = None) -> set[str]:
    r"""Every identifier written in a code span or a code block of the reference: of its
    `## \`section\`` part when a section is given (up to the next `## ` heading)."""
    text = DOC.read_text(encoding="utf-8")
    if section is not None:
        start = text.find(f"## `{section}`")
        if start < 0:
            return set()
        end = text.find("\n## ", start + 1)
        text = text[start:] if end < 0 else text[start:end]
    blocks = re.findall(r"^```[^\n]*\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)
    text = re.sub(r"^```[^\n]*\n.*?^```", "", text, flags=re.MULTILINE | re.DOTALL)
    spans = blocks + re.findall(r"`([^`]+)`", text)
    return {w for s in spans for w in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", s)}


def test_every_key_of_the_schema_is_in_the_reference():
    """A section's keys in its own part of the page, the top-level keys anywhere."""
    words = {None: documented_words()}
    missing = []
    for key in schema_keys():
        section = key.split(".", 1)[0] if "." in key else None
        if section not in words:
            words[section] = documented_words(section)
        if key.rsplit(".", 1)[-1] not in words[section]:
            missing.append(key)
    assert missing == [], (f"keys without a mention in their section of {DOC.name} (write each in `backticks` "
                           rf"under `## \`section\``): {missing}")


def test_every_section_has_its_heading():
    text = DOC.read_text(encoding="utf-8")
    sections = [name for name, f in Task.model_fields.items() if models_in(f.annotation)]
    missing = [s for s in sections if f"## `{s}`" not in text]
    assert missing == [], f"sections without a `## \\`name\\`` heading in {DOC.name}: {missing}"


def test_the_walk_finds_nested_keys():
    """The walk reaches keys two models deep and through the trajectory union."""
    keys = schema_keys()
    assert {"simulate.probe.max_settle", "trajectory.sweep_deg", "stiffness.schedule.rate_limit",
            "placement.settings.joint_bounds", "trajectory.orientation.quat_xyzw"} <= set(keys)
