"""The scalar types of the task schema: a value of another kind than the key takes is an error.

pydantic's lax mode would read `alpha: "10"` as 10 and `true` as 1, and `approach: "no"`
as False; a typo of that kind must not pass for a number or a flag. Containers stay lax
(a tuple or a NumPy array where a list belongs, as the Python API is given them), and so
do numbers of NumPy types.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field
from pydantic import Strict as StrictMode
from pydantic_core import PydanticCustomError


def _a_number(v: Any) -> Any:
    """Refuse booleans and text where a number belongs."""
    if isinstance(v, bool):
        raise PydanticCustomError("bool_not_number", "expected a number, found a boolean")
    if isinstance(v, (str, bytes)):
        raise PydanticCustomError("str_not_number", "expected a number, found text")
    return v


def _a_whole_number(v: Any) -> Any:
    """Refuse booleans and text where a whole number belongs."""
    if isinstance(v, (bool, str, bytes)):
        raise PydanticCustomError("not_whole_number", "expected a whole number")
    return v


Float = Annotated[float, BeforeValidator(_a_number)]
Int = Annotated[int, BeforeValidator(_a_whole_number)]
Bool = Annotated[bool, StrictMode()]  # only true or false
Vec3 = Annotated[list[Float], Field(min_length=3, max_length=3)]


class Strict(BaseModel):
    """Base for every section: unknown keys are errors, NaN/inf refused; the scalar types
    (`task.types`) refuse a value of another kind (`alpha: "10"`).
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
