"""gcss: geometric Cartesian stiffness shaping for compliant arms.

The method is Knežević et al., "A Geometric Approach to Task-Specific Cartesian
Stiffness Shaping", J. Intell. Robot. Syst. 2024. Equation numbers in docstrings are
the paper's.
"""

import time as _time

IMPORTED_AT = _time.perf_counter()  # the CLI's timings_s.total counts from here: the package's imports too
__version__ = "0.1.0"

from gcss_cli.api.pipeline import Run, load_and_resolve, verify_trajectory
from gcss_cli.api.pipeline import run as optimize_task
from gcss_cli.errors import GcssError, OutputError, PathError, RobotError, TaskError
from gcss_cli.output.files import write_run
from gcss_cli.task.schema import Task, task_from_dict

__all__ = ["GcssError", "OutputError", "PathError", "RobotError", "Run", "Task", "TaskError", "__version__",
           "load_and_resolve", "optimize_task", "task_from_dict", "verify_trajectory", "write_run"]
