"""gcss: geometric Cartesian stiffness shaping for compliant arms.

The method is Knežević et al., "A Geometric Approach to Task-Specific Cartesian
Stiffness Shaping", J. Intell. Robot. Syst. 2024. Equation numbers in docstrings are
the paper's.
"""

__version__ = "0.1.0"

from .errors import GcssError  # noqa: E402
from .outputs import write_run  # noqa: E402
from .pipeline import Run, run as optimize_task  # noqa: E402

__all__ = ["GcssError", "Run", "optimize_task", "write_run", "__version__"]
