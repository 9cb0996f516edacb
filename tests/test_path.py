"""The task's path between its waypoints: corners where a polyline turns, and the pose at any
fractional waypoint index, on the path itself."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import TypeAdapter

from gcss_cli.task.path import pose_at, sample_path
from gcss_cli.task.trajectory import Trajectory

START = np.array([0.4, 0.0, 0.3])


def _path(spec: dict, tmp_path):
    trajectory = TypeAdapter(Trajectory).validate_python(spec)
    return trajectory, sample_path(trajectory, START, np.eye(3), tmp_path)


def test_a_polylines_corners_are_its_inner_points_by_arc_length(tmp_path):
    """Segments of 0.3 m and 0.1 m sampled into 9 waypoints: the corner is 3/4 of the way,
    at waypoint index 6 exactly; with 10 waypoints at 6.75, between waypoints 6 and 7, where
    the pose is the corner point itself (not the chord)."""
    pts = [[0.3, 0.0, 0.3], [0.6, 0.0, 0.3], [0.6, 0.1, 0.3]]
    spec, path = _path({"type": "polyline", "points": pts, "samples": 9, "duration": 2.0}, tmp_path)
    assert np.allclose(path.corners, [6.0])
    spec, path = _path({"type": "polyline", "points": pts, "samples": 10, "duration": 2.0}, tmp_path)
    assert np.allclose(path.corners, [6.75])
    pos, _ = pose_at(spec, path, np.array([6.75, 6.0, 7.0]), START)
    assert np.allclose(pos[0], pts[1], atol=1e-12)
    assert np.allclose(pos[1:], path.position[[6, 7]], atol=1e-12)
    chord = 0.25 * path.position[6] + 0.75 * path.position[7]
    assert np.linalg.norm(chord - pos[0]) > 0.01  # the chord cuts the corner


@pytest.mark.parametrize("spec", [
    {"type": "line", "end": [0.6, 0.2, 0.3], "samples": 7},
    {"type": "circle", "center": [0.4, 0.0, 0.3], "radius": 0.1, "samples": 12},
    {"type": "circle", "center": [0.4, 0.0, 0.3], "radius": 0.1, "sweep_deg": 90, "samples": 5},
], ids=["line", "full-circle", "arc"])
def test_the_pose_at_whole_indices_is_the_waypoints_and_between_them_on_the_path(spec, tmp_path):
    """At whole indices the waypoints (to round-off); halfway between two waypoints of a circle the
    point is on the circle at the mean angle (radius 0.1 m), not on the chord; lines and
    circles have no corners."""
    spec, path = _path(spec, tmp_path)
    assert path.corners.size == 0
    pos, rot = pose_at(spec, path, np.arange(path.n, dtype=float), START)
    assert np.allclose(pos, path.position, rtol=0, atol=1e-15) and np.allclose(rot, path.rotation)
    mid, _ = pose_at(spec, path, np.array([1.5]), START)
    if spec.type == "circle":
        assert np.linalg.norm(mid[0] - [0.4, 0.0, 0.3]) == pytest.approx(0.1, abs=1e-12)
        bisector = path.position[1] + path.position[2] - 2 * np.array([0.4, 0.0, 0.3])
        assert np.allclose(mid[0] - [0.4, 0.0, 0.3], 0.1 * bisector / np.linalg.norm(bisector), atol=1e-12)
    else:
        assert np.allclose(mid[0], 0.5 * (path.position[1] + path.position[2]), atol=1e-12)


def test_a_csv_path_between_rows_is_the_cubic_spline_through_them(tmp_path):
    """Rows of a cubic in time (y = t³ over 6 rows): the not-a-knot spline through them is the
    cubic itself, so between rows the pose is the cubic's (the chord would be off by up to
    ~h³); the rotation through rows of a constant turn rate is that turn at mid-time."""
    from scipy.spatial.transform import Rotation

    t = np.linspace(0.0, 1.0, 6)
    quat = Rotation.from_rotvec(np.outer(t, [0.0, 0.0, 0.5])).as_quat()
    rows = "".join(f"{ti},0.4,{ti**3},0.3,{q[0]},{q[1]},{q[2]},{q[3]}\n" for ti, q in zip(t, quat))
    (tmp_path / "p.csv").write_text("t,x,y,z,qx,qy,qz,qw\n" + rows)
    spec, path = _path({"type": "csv", "file": "p.csv"}, tmp_path)
    pos, rot = pose_at(spec, path, np.array([2.5]), START)
    assert pos[0, 1] == pytest.approx(0.5**3, abs=1e-12)
    angle = Rotation.from_matrix(rot[0]).as_rotvec()
    assert np.allclose(angle, [0.0, 0.0, 0.25], atol=1e-3)
