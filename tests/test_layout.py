"""The size rules of the code (issue 32): no function over 80 lines and no module over 450,
anywhere in the package."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "gcss_cli"
MAX_FUNCTION_LINES = 80
MAX_MODULE_LINES = 450


def modules() -> list[Path]:
    """Every module of the package."""
    return sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_and_its_functions_are_short(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    assert text.count("\n") <= MAX_MODULE_LINES, f"{path.name}: {text.count(chr(10))} lines"
    long = [(node.name, node.end_lineno - node.lineno + 1) for node in ast.walk(ast.parse(text))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, f"{path.name}: functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_the_split_modules_still_give_what_they_held() -> None:
    """Code that imports from the modules before their split keeps working (they re-export)."""
    from gcss_cli.output import files, recording
    from gcss_cli.sim import simulate
    from gcss_cli.task import schema

    for module in (files, recording, simulate, schema):
        missing = [name for name in module.__all__ if not hasattr(module, name)]
        assert not missing, f"{module.__name__} lacks {missing}"
    assert {"load_result", "check_target", "staged_folder", "report_dict", "write_run"} <= set(files.__all__)
    assert {"load_inputs", "linear_deflection", "simulate", "write_outputs"} <= set(simulate.__all__)
    assert {"Task", "Stiffness", "Placement", "load_task", "task_from_dict", "read_yaml"} <= set(schema.__all__)
