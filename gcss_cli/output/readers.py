"""Readers of the output folder's files (docs/outputs.md), each `OutputError` naming the file,
line and column of a defect; and the layout of stiffness.csv that its writer shares.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcss_cli.errors import OutputError

STIFFNESS_HEADER = ["t", "axis_error_deg", "theta_deg", "beta", "lambda_max", "lambda_min", "major_x", "major_y",
                    "major_z", "desired_x", "desired_y", "desired_z"]
KJ_COLUMN = "kj_"  # then one column per joint, kj_<joint name> [N·m/rad]: the joint stiffness at the waypoint


def stiffness_header(joint_names: Sequence[str]) -> list[str]:
    """stiffness.csv's header: STIFFNESS_HEADER, then Kj of every joint (kj_<joint name>)."""
    return STIFFNESS_HEADER + [KJ_COLUMN + name for name in joint_names]


def read_joints_csv(path: Path, joint_names: list[str], n_waypoints: int) -> tuple[np.ndarray, np.ndarray]:
    """joints.csv → (t (N,), q (N,n)); `OutputError` naming the line (from 1, the header is
    line 1), its waypoint (from 0) and the column on any defect.
    """
    if not path.exists():
        raise OutputError("file not found", file=path)
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError) as e:
        raise OutputError(f"cannot read: {e}", file=path) from e
    if not rows or not any(c.strip() for c in rows[0]):
        raise OutputError("empty file; expected a header t,<joint names>", file=path)
    header = [h.strip() for h in rows[0]]
    expected = ["t", *joint_names]
    if header != expected:
        raise OutputError(f"header is {','.join(header)}; expected {','.join(expected)}", file=path, field="header")
    data = []
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(expected):
            raise OutputError(f"line {r} (waypoint {r - 2}) has {len(row)} columns, expected {len(expected)} "
                              "(truncated?)", file=path)
        try:
            vals = [float(c) for c in row]
        except ValueError:
            raise OutputError(f"line {r} (waypoint {r - 2}): not a number", file=path) from None
        bad = [expected[k] for k, v in enumerate(vals) if not np.isfinite(v)]
        if bad:
            raise OutputError(f"line {r} (waypoint {r - 2}), column '{bad[0]}': not finite", file=path)
        data.append(vals)
    if len(data) != n_waypoints:
        raise OutputError(f"has {len(data)} waypoint lines; the task has {n_waypoints} waypoints (truncated?)",
                          file=path)
    a = np.array(data)
    return a[:, 0], a[:, 1:]


def read_stiffness_csv(path: Path) -> np.ndarray | None:
    """stiffness.csv as an array, or None when absent; `OutputError` naming the line when malformed."""
    if not path.exists():
        return None
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise OutputError(f"cannot read: {e}", file=path) from e
    if not rows or not any(c.strip() for c in rows[0]):
        raise OutputError(f"empty file; expected the header {','.join(STIFFNESS_HEADER)}", file=path)
    header = [h.strip() for h in rows[0]]
    if header[:len(STIFFNESS_HEADER)] != STIFFNESS_HEADER or not all(h.startswith(KJ_COLUMN)
                                                                     for h in header[len(STIFFNESS_HEADER):]):
        raise OutputError(f"header is {','.join(header)}; expected {','.join(STIFFNESS_HEADER)},"
                          f"{KJ_COLUMN}<joint>,...", file=path, field="header")
    data = []
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise OutputError(f"line {r} (waypoint {r - 2}) has {len(row)} columns, expected "
                              f"{len(header)} (truncated?)", file=path)
        try:
            data.append([float(c) for c in row])
        except ValueError:
            raise OutputError(f"line {r} (waypoint {r - 2}): not a number", file=path) from None
    return np.array(data, dtype=float).reshape(-1, len(header))


def read_result_npz(path: Path) -> dict[str, np.ndarray] | None:
    """result.npz as arrays, or None when absent; `OutputError` when it cannot be read."""
    if not path.exists():
        return None
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        raise OutputError(f"cannot read (truncated or not an .npz file?): {e}", file=path) from e


def load_result(folder: Path, required: tuple[str, ...]) -> dict[str, np.ndarray]:
    """DIR/result.npz for a command that needs it: `OutputError` naming the folder or file
    when the folder or file is missing, unreadable, or lacks one of `required`.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError("output folder not found (run `gcss optimize` first)", file=folder)
    path = folder / "result.npz"
    arrays = read_result_npz(path)
    if arrays is None:
        raise OutputError("file not found (run `gcss optimize` first)", file=path)
    missing = [k for k in required if k not in arrays]
    if missing:
        raise OutputError(f"missing arrays {', '.join(missing)} (written by another gcss version?)", file=path)
    return arrays


def read_report_json(path: Path) -> tuple[dict[str, Any], str]:
    """An existing report.json and '' — or ({}, the reason) when it is absent or unreadable."""
    if not path.exists():
        return {}, ""
    try:
        rep = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        return {}, str(e)
    if not isinstance(rep, dict):
        return {}, "not a JSON object"
    return rep, ""
