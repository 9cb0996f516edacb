"""Sample the task's end-effector path into N waypoints (stage 1, resolve)."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from gcss_cli.errors import PathError, Problem
from gcss_cli.task.trajectory import CirclePath, CsvPath, LinePath, Orientation, PolylinePath, Trajectory

# Consecutive waypoints closer than this [m] have no tangent.
MIN_STEP_M = 1e-9
# A CSV path's bad cells listed in one error, at most (the rest are counted).
CSV_PROBLEMS_SHOWN = 20


@dataclass
class SampledPath:
    """Waypoints of the path: targets, tangents and times, and where the path has corners."""

    t: np.ndarray  # (N,) [s] when timed, else path parameter in [0, 1]
    position: np.ndarray  # (N,3) [m] world
    rotation: np.ndarray  # (N,3,3) world_R_target
    tangent: np.ndarray  # (N,3) unit tangent, world
    timed: bool
    # (K,) fractional waypoint indices of the path's corners (`corners`): the arm stops there
    corners: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n(self) -> int:
        """The number of waypoints."""
        return len(self.t)

    @property
    def quat_xyzw(self) -> np.ndarray:
        """(N,4) the orientation at each waypoint as quaternions (x, y, z, w)."""
        return np.asarray(Rotation.from_matrix(self.rotation).as_quat())


@dataclass(frozen=True)
class PathKeys:
    """What a message names to give a path more (or fewer) waypoints or more time, in keys its
    type takes: a CSV path has neither `trajectory.samples` nor `trajectory.duration`.
    """

    samples: str  # the setting that sets the number of waypoints
    duration: str  # the setting that sets the path's duration [s]
    more_samples: str
    fewer_samples: str
    more_time: str


def path_keys(spec: Trajectory | None) -> PathKeys:
    """`PathKeys` of a trajectory section (`task.schema.Trajectory`); None: a sampled path's
    (line, polyline, circle).
    """
    if isinstance(spec, CsvPath):
        return PathKeys(samples="the CSV file's lines (trajectory.file)",
                        duration="duration of the CSV file's t column (trajectory.file)",
                        more_samples="more lines in the CSV file (trajectory.file)",
                        fewer_samples="fewer lines in the CSV file (trajectory.file)",
                        more_time="later times in the CSV file's t column (trajectory.file)")
    return PathKeys(samples="trajectory.samples", duration="trajectory.duration",
                    more_samples="more trajectory.samples", fewer_samples="fewer trajectory.samples",
                    more_time="a longer trajectory.duration")


def orientation_matrix(o: Orientation) -> np.ndarray:
    """The rotation matrix (world) of an `orientation:` mapping (rpy_deg: x-y-z Euler angles [deg])."""
    if o.rpy_deg is not None:
        return np.asarray(Rotation.from_euler("xyz", o.rpy_deg, degrees=True).as_matrix())
    return np.asarray(Rotation.from_quat(o.quat_xyzw).as_matrix())


def tangents(position: np.ndarray) -> np.ndarray:
    """Unit tangents: central differences inside, one-sided at the ends."""
    if len(position) < 2:
        raise PathError("a path needs at least 2 waypoints", field="trajectory")
    step = np.linalg.norm(np.diff(position, axis=0), axis=1)
    bad = np.flatnonzero(step < MIN_STEP_M)
    if bad.size:
        shown = ", ".join(f"{i}→{i + 1}" for i in bad[:8]) + (" …" if bad.size > 8 else "")
        raise PathError(
            f"waypoints repeat (no tangent) at {shown}: consecutive points must differ by ≥ {MIN_STEP_M} m",
            field="trajectory",
        )
    d = np.empty_like(position)
    d[1:-1] = position[2:] - position[:-2]
    d[0] = position[1] - position[0]
    d[-1] = position[-1] - position[-2]
    norm = np.linalg.norm(d, axis=1)
    # a path that turns back on itself: central difference vanishes → use the forward step
    back = norm < MIN_STEP_M
    d[back] = (np.roll(position, -1, axis=0) - position)[back]
    return np.asarray(d / np.linalg.norm(d, axis=1, keepdims=True))


def _circle_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nrm = normal / np.linalg.norm(normal)
    ref = np.array([1.0, 0.0, 0.0]) if abs(nrm[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - (ref @ nrm) * nrm
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(nrm, e1)


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """t, positions and optional quaternions of a waypoint CSV; `PathError` naming the line and
    column. Lines count from 1 as in an editor (the header is line 1); waypoints from 0.
    """
    field = "trajectory.file"
    if not path.exists():
        raise PathError(f"CSV file not found: {path}", field=field)
    if path.is_dir():
        raise PathError(f"{path} is a folder, expected a CSV file", field=field)
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise PathError(f"cannot read {path}: {e}", field=field) from e
    if not rows:
        raise PathError(f"{path} is empty; expected a header t,x,y,z[,qx,qy,qz,qw]", field=field)
    header = [h.strip() for h in rows[0]]
    need = ["t", "x", "y", "z"]
    missing = [c for c in need if c not in header]
    if missing:
        raise PathError(f"{path}: header lacks column(s) {', '.join(missing)}; found {','.join(header)}; "
                        "expected t,x,y,z[,qx,qy,qz,qw]", field=field)
    dup = sorted({h for h in header if h and header.count(h) > 1})
    if dup:
        raise PathError(f"{path}: header repeats column(s) {', '.join(dup)}", field=field)
    quat_cols = ["qx", "qy", "qz", "qw"]
    some_q = [c for c in quat_cols if c in header]
    if some_q and len(some_q) != 4:
        raise PathError(f"{path}: header has {', '.join(some_q)} but not "
                        f"{', '.join(c for c in quat_cols if c not in header)}; give all of qx,qy,qz,qw or none",
                        field=field)
    has_q = bool(some_q)
    cols = need + (quat_cols if has_q else [])
    index = [header.index(c) for c in cols]
    data: list[list[float]] = []
    lines: list[int] = []
    bad: list[str] = []
    for r, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        vals = []
        for c, i in zip(cols, index):
            cell = row[i].strip() if i < len(row) else ""
            try:
                v = float(cell)
            except ValueError:
                what = "missing" if i >= len(row) else ("empty" if not cell else f"not a number ({cell!r})")
                bad.append(f"{path}: line {r} (waypoint {len(data)}), column '{c}': {what}")
                v = 0.0
            if not np.isfinite(v):
                bad.append(f"{path}: line {r} (waypoint {len(data)}), column '{c}': must be finite ({cell!r})")
            vals.append(v)
        data.append(vals)
        lines.append(r)
    if bad:  # every bad cell at once, in the file's order
        listed = bad[:CSV_PROBLEMS_SHOWN] + ([f"{path}: and {len(bad) - CSV_PROBLEMS_SHOWN} more bad cells"]
                                            if len(bad) > CSV_PROBLEMS_SHOWN else [])
        raise PathError([Problem(text, field=field) for text in listed])
    if len(data) < 2:
        raise PathError(f"{path}: needs at least 2 waypoint lines, found {len(data)}", field=field)
    a = np.array(data)
    t = a[:, 0]
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0])
        raise PathError(f"{path}: line {lines[k + 1]} (waypoint {k + 1}), column 't': times must increase "
                        f"({t[k + 1]:g} after {t[k]:g} on line {lines[k]})", field=field)
    step = np.linalg.norm(np.diff(a[:, 1:4], axis=0), axis=1)
    rep = np.flatnonzero(step < MIN_STEP_M)
    if rep.size:
        shown = ", ".join(f"{lines[k + 1]} (waypoint {k + 1})" for k in rep[:8]) + (" …" if rep.size > 8 else "")
        raise PathError(f"{path}: line(s) {shown} repeat the previous line's x,y,z (no tangent there); "
                        f"consecutive points must differ by ≥ {MIN_STEP_M} m", field=field)
    quat = a[:, 4:8] if has_q else None
    if quat is not None and np.any(np.linalg.norm(quat, axis=1) < 1e-9):
        k = int(np.flatnonzero(np.linalg.norm(quat, axis=1) < 1e-9)[0])
        raise PathError(f"{path}: line {lines[k]} (waypoint {k}), columns 'qx,qy,qz,qw': zero quaternion",
                        field=field)
    return t, a[:, 1:4], quat


def _arc_positions(spec: LinePath | PolylinePath | CirclePath, u: np.ndarray | None, n: int,
                   start_position: np.ndarray) -> np.ndarray:
    """Positions (M, 3) [m] of a line, polyline or circle of n waypoints at fractional waypoint
    indices u (M,) ∈ [0, n − 1] (None: at the waypoints), by the path's own definition (evenly by
    arc length; a full circle without its repeated end point).
    """
    # at the waypoints, the grid is numpy's linspace, as the waypoints have always been sampled
    s = np.linspace(0.0, 1.0, n) if u is None else np.asarray(u, float) / (n - 1)
    if isinstance(spec, LinePath):
        p0 = np.array(spec.start, float) if spec.start is not None else start_position
        p1 = np.array(spec.end, float) if spec.end is not None else p0 + np.array(spec.offset, float)
        if np.linalg.norm(p1 - p0) < MIN_STEP_M * n:
            raise PathError("line has zero length: start and end coincide", field="trajectory.end")
        return np.asarray(p0 + s[:, None] * (p1 - p0))
    if isinstance(spec, PolylinePath):
        pts, cum = _polyline(spec)
        arc = s * cum[-1]
        return np.stack([np.interp(arc, cum, pts[:, k]) for k in range(3)], axis=1)
    e1, e2 = _circle_basis(np.array(spec.normal, float))
    ang = np.deg2rad(spec.start_angle_deg + s * spec.sweep_deg)
    if abs(spec.sweep_deg) >= 360.0:
        # a full circle would repeat its first point at the end
        turn = np.linspace(0, 2 * np.pi, n, endpoint=False) if u is None else 2 * np.pi * np.asarray(u, float) / n
        ang = np.deg2rad(spec.start_angle_deg) + np.sign(spec.sweep_deg) * turn
    return np.asarray(np.array(spec.center, float)
                      + spec.radius * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2))


def _polyline(spec: PolylinePath) -> tuple[np.ndarray, np.ndarray]:
    """A polyline's points (K, 3) [m] and the arc length at each (K,) [m]."""
    pts = np.array(spec.points, float)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    zero = np.flatnonzero(seg < MIN_STEP_M)
    if zero.size:
        raise PathError(f"points {zero[0]} and {zero[0] + 1} coincide", field=f"trajectory.points[{zero[0] + 1}]")
    return pts, np.concatenate([[0.0], np.cumsum(seg)])


def corners(spec: Trajectory, n: int) -> np.ndarray:
    """The fractional waypoint indices (K,) ∈ (0, n − 1) of a path's corners: a polyline's
    inner points, where its direction jumps (none for other paths). Only at rest can a held
    pose follow such a corner: the velocity along the path changes its direction there.
    """
    if not isinstance(spec, PolylinePath):
        return np.zeros(0)
    _, cum = _polyline(spec)
    return np.asarray(cum[1:-1] / cum[-1] * (n - 1))


def pose_at(spec: Trajectory, path: SampledPath, u: np.ndarray,
            start_position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The path's target pose at fractional waypoint indices u (M,): position (M, 3) [m] and
    rotation (M, 3, 3) [world], on the path itself (not on the chord between waypoints).

    A line, polyline or circle is evaluated by its definition (the rotation is its one
    orientation); a CSV path between its rows by a cubic spline in time through the rows'
    positions and a C² rotation spline (scipy's `RotationSpline`) through their rotations,
    the smoothest curve through what the file gives.

    Args:
        spec: the trajectory section.
        path: the path sampled into its waypoints (`sample_path`).
        u: (M,) fractional waypoint indices ∈ [0, N − 1].
        start_position: FK of q0 [m] (a line without `start`).

    Returns:
        The position (M, 3) [m] and rotation (M, 3, 3) at each u.
    """
    u = np.clip(np.asarray(u, float), 0.0, path.n - 1.0)
    if isinstance(spec, CsvPath):
        from scipy.interpolate import CubicSpline
        from scipy.spatial.transform import RotationSpline

        t = np.interp(u, np.arange(path.n, dtype=float), path.t)
        pos = CubicSpline(path.t, path.position, bc_type="not-a-knot")(t)
        rots = RotationSpline(path.t, Rotation.from_matrix(path.rotation))(t).as_matrix()
        return np.asarray(pos), np.asarray(rots)
    return _arc_positions(spec, u, path.n, start_position), np.repeat(path.rotation[:1], len(u), axis=0)


def sample_path(spec: Trajectory, start_position: np.ndarray, start_rotation: np.ndarray, base_dir: Path) -> SampledPath:
    """Waypoints of a trajectory spec. `start_*` (FK of q0) fill omitted start/orientation."""
    rot = orientation_matrix(spec.orientation) if spec.orientation is not None else start_rotation
    if isinstance(spec, CsvPath):
        t, pos, quat = _read_csv((base_dir / spec.file) if not Path(spec.file).is_absolute() else Path(spec.file))
        rots = Rotation.from_quat(quat).as_matrix() if quat is not None else np.repeat(rot[None], len(t), axis=0)
        return SampledPath(t=t - t[0], position=pos, rotation=rots, tangent=tangents(pos), timed=True)
    n = spec.samples
    pos = _arc_positions(spec, None, n, start_position)
    s = np.linspace(0.0, 1.0, n)
    t = s * spec.duration if spec.duration is not None else s
    rots = np.repeat(rot[None], n, axis=0)
    return SampledPath(t=t, position=pos, rotation=rots, tangent=tangents(pos), timed=spec.duration is not None,
                       corners=corners(spec, n))
