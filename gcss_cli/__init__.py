"""gcss: geometric Cartesian stiffness shaping for compliant arms.

The method is Knežević et al., "A Geometric Approach to Task-Specific Cartesian
Stiffness Shaping", J. Intell. Robot. Syst. 2024. Equation numbers in docstrings are
the paper's.
"""

__version__ = "0.1.0"

from .errors import GcssError
from .outputs import write_run
from .pipeline import Run
from .pipeline import run as optimize_task

__all__ = ["GcssError", "Run", "__version__", "optimize_task", "write_run"]
