"""active_stiffness.csv and the `active_*` keys of result.npz (docs/outputs.md).

The active stiffness is written in the frame a Cartesian impedance controller takes it:
world (base) axes, acting on the end-effector position, [N/m].
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

CSV_TOL = 1e-9  # relative slack of active_stiffness.csv against the recomputation
# the upper triangle of the symmetric 3×3 world matrix, row by row
AXES = ("x", "y", "z")
ENTRIES = tuple((i, j) for i in range(3) for j in range(i, 3))
HEADER = ["t", *(f"k_{AXES[i]}{AXES[j]}" for i, j in ENTRIES), "effort", "baseline_effort"]


def csv_rows(run: Any) -> np.ndarray:
    """Rows of active_stiffness.csv: t [s], the world active stiffness's upper triangle [N/m],
    its largest eigenvalue (the effort) [N/m] and the baseline IK's effort [N/m].
    """
    act = run.active
    k = act.optimized.k_world
    tri = np.stack([k[:, i, j] for i, j in ENTRIES], axis=1)
    return np.hstack([run.resolved.path.t[:, None], tri, act.optimized.effort[:, None],
                      act.baseline.effort[:, None]])


def read_csv_matrices(rows: np.ndarray) -> np.ndarray:
    """(N,3,3) world active stiffness [N/m] from active_stiffness.csv rows (as `csv_rows` writes)."""
    k = np.zeros((len(rows), 3, 3))
    for col, (i, j) in enumerate(ENTRIES, start=1):
        k[:, i, j] = k[:, j, i] = rows[:, col]
    return k


def npz_arrays(run: Any) -> dict[str, np.ndarray]:
    """The `active_*` keys of result.npz when the run has an active stage, else none."""
    act = getattr(run, "active", None)
    if act is None:
        return {}
    o = act.optimized
    return {"active_k_world": o.k_world, "active_k_joint": o.k_joint, "active_effort": o.effort,
            "active_total_axis_error_deg": o.total_axis_error_deg, "active_total_ratio": o.total_ratio,
            "active_total_ellipse_axes": o.total_axes, "active_total_ellipse_stiffness": o.total_stiffness,
            "baseline_active_effort": act.baseline.effort, "baseline_active_k_world": act.baseline.k_world}


def verify_checks(res: Any, settings: Any, q: np.ndarray, kj: np.ndarray, ver: Any,
                  path: Path) -> tuple[list[Any], np.ndarray]:
    """`gcss verify` of an active task: verify's checks with the total's (recomputed from
    q (N,n) [rad] and kj [N·m/rad]), and whether active_stiffness.csv holds the same active
    stiffness (relative to the largest effort, ≤ CSV_TOL); and the recomputed active
    stiffness (N,3,3) [N/m, world].
    """
    from gcss_cli.core.active import along, checks, passive_axis_check, with_active_checks
    from gcss_cli.core.verify import Check

    act = along(res, q, kj, settings)
    out = with_active_checks(ver.checks, checks(res, act, settings, passive_axis_check(ver.checks)))
    rows = None
    if path.exists():
        rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if rows is None or rows.shape != (res.path.n, len(HEADER)):
        return out + [Check("active_stiffness_csv_matches", False, float("nan"), CSV_TOL,
                            f"{path.name} missing or not {res.path.n} rows of {len(HEADER)} columns")], act.k_world
    scale = max(float(act.effort.max()), 1.0)
    diff = float(np.abs(read_csv_matrices(rows) - act.k_world).max()) / scale
    return out + [Check("active_stiffness_csv_matches", diff <= CSV_TOL, diff, CSV_TOL,
                        f"{path.name} vs. recomputed from joints.csv, Kj and the task (relative to the largest "
                        "effort)")], act.k_world
