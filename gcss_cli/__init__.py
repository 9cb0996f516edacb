"""gcss: geometric Cartesian stiffness shaping for compliant arms.

The method is Knežević et al., "A Geometric Approach to Task-Specific Cartesian
Stiffness Shaping", J. Intell. Robot. Syst. 2024. Equation numbers in docstrings are
the paper's.
"""

from __future__ import annotations

import time as _time

IMPORTED_AT = _time.perf_counter()  # the CLI's timings_s.total counts from here: the package's imports too
__version__ = "0.1.0"

# Everything is imported on first use (PEP 562): `gcss --help` and `import gcss_cli` need not
# load Pinocchio, scipy and the pipeline (half a second), and the `gcss` entry point imports
# nothing it cannot interrupt cleanly (not even `typing`) before its Ctrl-C handler runs.
TYPE_CHECKING = False  # typing.TYPE_CHECKING's value at run time; type checkers take it as true

_LAZY = {"GcssError": "gcss_cli.errors", "OutputError": "gcss_cli.errors", "PathError": "gcss_cli.errors",
         "RobotError": "gcss_cli.errors", "TaskError": "gcss_cli.errors",
         "Run": "gcss_cli.api.pipeline", "load_and_resolve": "gcss_cli.api.pipeline",
         "verify_trajectory": "gcss_cli.api.pipeline", "optimize_task": ("gcss_cli.api.pipeline", "run"),
         "write_run": "gcss_cli.output.files", "Task": "gcss_cli.task.schema",
         "task_from_dict": "gcss_cli.task.schema"}

if TYPE_CHECKING:
    from typing import Any

    from gcss_cli.api.pipeline import Run, load_and_resolve, verify_trajectory
    from gcss_cli.api.pipeline import run as optimize_task
    from gcss_cli.errors import GcssError, OutputError, PathError, RobotError, TaskError
    from gcss_cli.output.files import write_run
    from gcss_cli.task.schema import Task, task_from_dict


def __getattr__(name: str) -> Any:
    import importlib

    where = _LAZY.get(name)
    if where is None:
        raise AttributeError(f"module 'gcss_cli' has no attribute {name!r}")
    module, attr = where if isinstance(where, tuple) else (where, name)
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


__all__ = ["GcssError", "OutputError", "PathError", "RobotError", "Run", "Task", "TaskError", "__version__",
           "load_and_resolve", "optimize_task", "task_from_dict", "verify_trajectory", "write_run"]
