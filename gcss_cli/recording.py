"""DIR/recording.rrd: the Rerun recording of a run (rerun-sdk 0.41), built from the
result arrays alone (the content of DIR/result.npz), so `gcss plot`/`gcss view` never
need the task or the robot model beyond the URDF file.

What is in it (entity paths):

* `optimized/<robot>/…`, `baseline/<robot>/…` – the robot meshes from the URDF, twice
  (frame prefixes `optimized/`, `baseline/`), animated per waypoint through the
  optimised and the baseline (plain IK) joint angles; joints not in `joint_names`
  (locked gripper fingers) stay at 0. The default blueprint shows them in two 3-D views
  side by side; each view hides the other robot.
* `world/path` – the target end-effector path (line strip), `world/target` – the
  current waypoint (point).
* `optimized/stiffness/ellipse`, `baseline/stiffness/ellipse` – the Cartesian stiffness
  ellipsoid (3-D space) or ellipse (2-D space, drawn as a flat ellipsoid in its plane)
  at the end effector; `…/stiffness/major_axis` and `world/desired` – arrows of the
  major axis and of the desired direction (the motion direction; in `perpendicular`
  mode the major axis should be at 90° to it).
* time series: `series/axis_error/{optimized,baseline,threshold}` [deg],
  `series/beta/{optimized,baseline}`, `series/lambda/{max,min}/{optimized,baseline}`
  [N/m], `series/joints/{optimized,baseline}/<joint>` [rad].

Timelines: `waypoint` (sequence, 0…N−1) and, for timed paths, `time` (duration, s).

Ellipse scale (drawn, not physical): at every waypoint the major half-axis is
`ELLIPSE_MAJOR_M` = 5 cm and every other half-axis is 5 cm · λᵢ/λmax (λ the stiffness
eigenvalues in N/m, so the drawn shape is the stiffness ellipse x = Σ λᵢ uᵢ normalised to
its major axis; a ratio λmax/λmin = 10 shows as 5 cm × 5 mm), never below 1 mm. A 2-D
ellipse (space xy/xz/yz) is an ellipsoid whose third half-axis, normal to the
stiffness plane, is 1 mm. The magnitudes are in the λmax/λmin time series.
Colour by axis error: green when within `max_axis_error_deg`, then yellow → red,
fully red at max(10°, 10 · max_axis_error_deg). Arrows are 7 cm long.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

ELLIPSE_MAJOR_M = 0.05  # drawn major half-axis [m]
ELLIPSE_MIN_M = 0.001  # smallest drawn half-axis; also the thickness of a 2-D ellipse [m]
ARROW_M = 0.07  # drawn length of the axis arrows [m]
RED_AT_DEG = 10.0  # axis error drawn fully red (or 10 × threshold when larger)

GREEN = np.array([40, 190, 70])
YELLOW = np.array([240, 200, 30])
RED = np.array([220, 40, 40])
DESIRED_COLOR = [60, 140, 255]
PATH_COLOR = [200, 200, 200]


def _scalar(arrays, key, default=None):
    if key not in arrays:
        return default
    v = np.asarray(arrays[key])
    return v.item() if v.ndim == 0 else v


def error_colors(err_deg: np.ndarray, threshold_deg: float) -> np.ndarray:
    """(N,) axis errors → (N,3) uint8 colours: green ≤ threshold, yellow → red above."""
    err = np.asarray(err_deg, dtype=float)
    red_at = max(RED_AT_DEG, 10.0 * threshold_deg)
    f = np.clip((err - threshold_deg) / max(red_at - threshold_deg, 1e-12), 0.0, 1.0)[:, None]
    col = YELLOW * (1 - f) + RED * f
    col = np.where((err <= threshold_deg)[:, None], GREEN, col)
    col = np.where(np.isfinite(err)[:, None], col, RED)
    return col.astype(np.uint8)


def ellipsoid_geometry(axes: np.ndarray, stiffness: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ellipse axes (N,3,m) world unit columns (major first) and eigenvalues (N,m) [N/m]
    → half sizes (N,3) [m] and quaternions (N,4) xyzw of the drawn ellipsoids."""
    from scipy.spatial.transform import Rotation

    axes = np.asarray(axes, dtype=float)
    lam = np.abs(np.asarray(stiffness, dtype=float))
    n, _, m = axes.shape
    rot = np.zeros((n, 3, 3))
    rot[:, :, :m] = axes
    if m == 1:  # degenerate: any orthonormal completion
        for i in range(n):
            a = axes[i, :, 0]
            h = np.eye(3)[np.argmin(np.abs(a))]
            b = np.cross(a, h)
            rot[i, :, 1] = b / np.linalg.norm(b)
    if m <= 2:
        rot[:, :, 2] = np.cross(rot[:, :, 0], rot[:, :, 1])
    else:  # keep it a proper rotation
        flip = np.linalg.det(rot) < 0
        rot[flip, :, 2] *= -1
    # re-orthonormalise (axes are eigenvectors: orthonormal up to rounding)
    u, _, vt = np.linalg.svd(rot)
    rot = u @ vt
    quat = Rotation.from_matrix(rot).as_quat()  # xyzw
    lmax = lam.max(axis=1, keepdims=True)
    ratio = np.divide(lam, lmax, out=np.zeros_like(lam), where=lmax > 0)
    half = np.full((n, 3), ELLIPSE_MIN_M)
    half[:, :m] = np.maximum(ELLIPSE_MAJOR_M * ratio, ELLIPSE_MIN_M)
    return half, quat


def _ensure_ros_package_path(urdf: str) -> None:
    """Meshes are `package://example-robot-data/…`; Rerun resolves them via ROS_PACKAGE_PATH."""
    dirs = [d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    candidates = []
    try:
        import sysconfig

        candidates.append(Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share")
    except (KeyError, OSError):
        pass
    p = Path(urdf).resolve()
    for parent in p.parents:  # a URDF inside <…>/share/<package>/… : add that share folder
        if parent.name == "share":
            candidates.append(parent)
            break
    for c in candidates:
        if c.is_dir() and str(c) not in dirs:
            dirs.append(str(c))
    if dirs:
        os.environ["ROS_PACKAGE_PATH"] = os.pathsep.join(dirs)


def _time_indexes(rr, arrays, n):
    idx = [rr.TimeColumn("waypoint", sequence=np.arange(n))]
    if bool(_scalar(arrays, "timed", False)):
        idx.append(rr.TimeColumn("time", duration=np.asarray(arrays["t"], dtype=float)))
    return idx


def _log_robot(rec, rr, urdf: str, prefix: str, joint_names, q, indexes) -> str:
    """Robot meshes under `prefix/`, frames `prefix/<link>`, one column of joint transforms per joint."""
    from rerun.urdf import UrdfTree

    tree = UrdfTree.from_file_path(urdf, prefix, frame_prefix=f"{prefix}/",
                                   static_transform_entity_path=f"{prefix}/tf_static")
    tree.log_urdf_to_recording(rec)
    root = tree.root_link().name
    # the URDF root sits at the world origin (the Pinocchio model has no base offset)
    rec.log(f"{prefix}/tf_world", rr.Transform3D(translation=[0.0, 0.0, 0.0], parent_frame="tf#/",
                                                  child_frame=f"{prefix}/{root}"), static=True)
    for k, name in enumerate(joint_names):
        joint = tree.get_joint_by_name(str(name))
        if joint is None or joint.joint_type == "fixed":
            continue
        rec.send_columns(f"{prefix}/joint_transforms/{name}", indexes=indexes,
                         columns=joint.compute_transform_columns(np.asarray(q[:, k], dtype=float).tolist(),
                                                                 clamp=False))
    return root


def _scalars(rec, rr, path, values, indexes):
    rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))


def _series_style(rec, rr, path, name, color, width=2.0):
    rec.log(path, rr.SeriesLines(names=name, colors=[color], widths=width), static=True)


def blueprint(arrays):
    """Default layout: optimised and baseline robot side by side, time series below."""
    import rerun.blueprint as rrb

    threshold = float(_scalar(arrays, "max_axis_error_deg", 0.0))
    spatial = rrb.Horizontal(
        rrb.Spatial3DView(name="optimised", origin="/", contents=["+ /**", "- /baseline/**"]),
        rrb.Spatial3DView(name="baseline IK", origin="/", contents=["+ /**", "- /optimized/**"]),
    )
    series = rrb.Horizontal(
        rrb.TimeSeriesView(name=f"axis error [deg] (threshold {threshold:g}°)", origin="/series/axis_error"),
        rrb.TimeSeriesView(name="β (Eq. 11)", origin="/series/beta"),
        rrb.TimeSeriesView(name="λmax, λmin [N/m]", origin="/series/lambda"),
        rrb.TimeSeriesView(name="joint angles [rad] (thin: baseline)", origin="/series/joints"),
    )
    return rrb.Blueprint(rrb.Vertical(spatial, series, row_shares=[3, 2]), collapse_panels=False)


def write_recording(arrays: dict, path: Path) -> Path:
    """Write the Rerun recording of a run to `path` (see the module docstring for content,
    ellipse scale and colours). Every per-waypoint quantity is logged as one column
    (`send_columns`), so 1000 waypoints take a few chunks per entity, not one per waypoint."""
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    q = np.asarray(arrays["q"], dtype=float)
    n = len(q)
    joint_names = [str(j) for j in np.asarray(arrays["joint_names"])]
    threshold = float(_scalar(arrays, "max_axis_error_deg", 0.0))
    has_baseline = "baseline_q" in arrays

    rec = rr.RecordingStream("gcss")
    rec.save(path, default_blueprint=blueprint(arrays))
    try:
        rec.send_recording_name(f"gcss {_scalar(arrays, 'robot', '')} {_scalar(arrays, 'mode', '')}".strip())
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        idx = _time_indexes(rr, arrays, n)

        # robots
        urdf = _scalar(arrays, "urdf")
        if urdf and Path(str(urdf)).is_file():
            _ensure_ros_package_path(str(urdf))
            _log_robot(rec, rr, str(urdf), "optimized", joint_names, q, idx)
            if has_baseline:
                _log_robot(rec, rr, str(urdf), "baseline", joint_names, np.asarray(arrays["baseline_q"]), idx)

        # path and current waypoint
        position = np.asarray(arrays["position"], dtype=float)
        rec.log("world/path", rr.LineStrips3D([position], colors=[PATH_COLOR], radii=0.002), static=True)
        rec.send_columns("world/target", indexes=idx, columns=rr.Points3D.columns(positions=position))
        rec.log("world/target", rr.Points3D.from_fields(colors=[[255, 255, 255]], radii=0.006), static=True)

        # ellipses and arrows
        ee = np.asarray(arrays.get("ee_position", position), dtype=float)
        desired = np.asarray(arrays["desired_axis"], dtype=float)
        desired = desired / np.maximum(np.linalg.norm(desired, axis=1, keepdims=True), 1e-12)
        rec.send_columns("world/desired", indexes=idx,
                         columns=rr.Arrows3D.columns(origins=ee, vectors=ARROW_M * desired))
        label = "motion (major axis wanted ⟂)" if str(_scalar(arrays, "mode", "")) == "perpendicular" else "desired"
        rec.log("world/desired", rr.Arrows3D.from_fields(colors=[DESIRED_COLOR], radii=0.002, labels=[label]),
                static=True)
        runs = [("optimized", ee, "ellipse_axes", "ellipse_stiffness", "major_axis", "axis_error_deg")]
        if has_baseline and "baseline_ellipse_axes" in arrays:
            runs.append(("baseline", position, "baseline_ellipse_axes", "baseline_ellipse_stiffness",
                         "baseline_major_axis", "baseline_axis_error_deg"))
        for prefix, centers, k_axes, k_stiff, k_major, k_err in runs:
            half, quat = ellipsoid_geometry(arrays[k_axes], arrays[k_stiff])
            colors = error_colors(arrays[k_err], threshold)
            rec.send_columns(f"{prefix}/stiffness/ellipse", indexes=idx,
                             columns=rr.Ellipsoids3D.columns(centers=centers, half_sizes=half, quaternions=quat,
                                                             colors=colors))
            rec.log(f"{prefix}/stiffness/ellipse", rr.Ellipsoids3D.from_fields(fill_mode="solid"), static=True)
            major = np.asarray(arrays[k_major], dtype=float)
            major = major * np.where(np.sum(major * desired, axis=1) < 0, -1.0, 1.0)[:, None]  # sign-free axis
            rec.send_columns(f"{prefix}/stiffness/major_axis", indexes=idx,
                             columns=rr.Arrows3D.columns(origins=centers, vectors=ARROW_M * major, colors=colors))
            rec.log(f"{prefix}/stiffness/major_axis", rr.Arrows3D.from_fields(radii=0.002, labels=["major axis"]),
                    static=True)

        # time series
        err_series = [("optimized", "axis_error_deg", [40, 160, 60]),
                      ("baseline", "baseline_axis_error_deg", [150, 150, 150])]
        for name, key, color in err_series:
            if key in arrays:
                _series_style(rec, rr, f"series/axis_error/{name}", f"{name}", color)
                _scalars(rec, rr, f"series/axis_error/{name}", arrays[key], idx)
        _series_style(rec, rr, "series/axis_error/threshold", "threshold", [220, 60, 60], 1.0)
        _scalars(rec, rr, "series/axis_error/threshold", np.full(n, threshold), idx)
        for name, key, color in [("optimized", "beta", [40, 160, 60]), ("baseline", "baseline_beta", [150, 150, 150])]:
            if key in arrays:
                _series_style(rec, rr, f"series/beta/{name}", name, color)
                _scalars(rec, rr, f"series/beta/{name}", arrays[key], idx)
        for which, shade in (("max", 0), ("min", 1)):
            for name, key, color in [("optimized", f"lambda_{which}", [[40, 160, 60], [120, 210, 120]][shade]),
                                     ("baseline", f"baseline_lambda_{which}", [[110, 110, 110], [180, 180, 180]][shade])]:
                if key in arrays:
                    _series_style(rec, rr, f"series/lambda/{which}/{name}", f"λ{which} {name}", color)
                    _scalars(rec, rr, f"series/lambda/{which}/{name}", arrays[key], idx)
        palette = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75],
                   [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]]
        for run_name, key in (("optimized", "q"), ("baseline", "baseline_q")):
            if key not in arrays:
                continue
            qq = np.asarray(arrays[key], dtype=float)
            for k, jn in enumerate(joint_names):
                p = f"series/joints/{run_name}/{jn}"
                _series_style(rec, rr, p, f"{jn} ({run_name})", palette[k % len(palette)],
                              2.0 if run_name == "optimized" else 1.0)
                _scalars(rec, rr, p, qq[:, k], idx)
    finally:
        rec.flush()
        rec.disconnect()
    return path
