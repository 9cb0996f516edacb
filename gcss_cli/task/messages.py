"""How a schema error says what the YAML held, in YAML words."""

from __future__ import annotations

import math
from typing import Any

from pydantic_core import PydanticCustomError


def bad(reason: str, at: str, value: Any) -> PydanticCustomError:
    """A schema error whose message already says what was found; `at` extends the field path."""
    return PydanticCustomError("gcss", "{reason}", {"reason": f"{reason}; found {found(value)}", "at": at})


def found(v: Any) -> str:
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
