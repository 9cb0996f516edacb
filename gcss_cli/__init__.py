"""gcss: geometric Cartesian stiffness shaping for compliant arms.

The method is Knežević et al., "A Geometric Approach to Task-Specific Cartesian
Stiffness Shaping", J. Intell. Robot. Syst. 2024. Equation numbers in docstrings are
the paper's.
"""

__version__ = "0.1.0"

from gcss_cli.api.pipeline import Run
from gcss_cli.api.pipeline import run as optimize_task
from gcss_cli.errors import GcssError
from gcss_cli.output.files import write_run

__all__ = ["GcssError", "Run", "__version__", "optimize_task", "write_run"]
