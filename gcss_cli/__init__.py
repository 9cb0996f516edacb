"""gcss: geometric Cartesian stiffness shaping for compliant arms.

The method is Knežević et al., "A Geometric Approach to Task-Specific Cartesian
Stiffness Shaping", J. Intell. Robot. Syst. 2024. Equation numbers in docstrings are
the paper's.
"""

__version__ = "0.1.0"
