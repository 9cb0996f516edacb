"""DIR/recording.rrd: the Rerun recording of a run (rerun-sdk 0.41), built from the
result arrays alone (the content of DIR/result.npz), so `gcss plot`/`gcss view` never
need the task or the robot model beyond the URDF file.

What is in it (entity paths):

* `optimized/<robot>/…` – the robot's visual meshes from the URDF, logged once (frame
  prefix `optimized/`), animated per waypoint through the optimised joint angles; joints
  not in `joint_names` (locked gripper fingers) stay at 0. Collision meshes are left out.
* `baseline/ghost` – the baseline (plain IK) robot as a grey ghost: one capsule per link
  between consecutive joint origins, from the root to the end effector (so the meshes'
  bytes are not stored a second time).
* `world/path` – the target end-effector path (thin line), `world/target` – the current
  waypoint (point), `world/desired` – the desired axis at the current waypoint: a long
  thin blue line through the ellipse centre (the motion direction; in `perpendicular`
  mode the major axis should be at 90° to it), labelled at its tail.
* `optimized/stiffness/ellipse`, `baseline/stiffness/ellipse` – the Cartesian stiffness
  ellipsoid (3-D space) or ellipse (2-D space, a flat ellipsoid in its plane) at the end
  effector, coloured by the axis error; `…/stiffness/major_axis` – a shorter thick white
  line along its major axis through the centre, labelled at the end away from the
  desired line's label.
* `optimized/total_stiffness/…` – with an active stiffness (`stiffness.active`), the
  total (passive + active) ellipse at the same place, as a wireframe over the passive one.
* `info/legend` – a text panel: what the colours and shapes mean, the task's metrics and
  the checks; `info/waypoint` – the numbers of the current waypoint (temporal).
* time series: `series/axis_error_log10/{optimized,baseline,threshold}` (log₁₀ of the
  axis error in degrees: the view that is shown), `series/axis_error/…` [deg] (the same,
  linear), `series/beta/…`, `series/lambda/{max,min}/…` [N/m],
  `series/joints/{optimized,baseline}/<joint>` [rad]; with a stiffness schedule,
  `series/kj/<joint>` [N·m/rad], in a view beside the axis error.

Timelines: `waypoint` (sequence, 0…N−1) and, for timed paths, `time` (duration, s), which
the time panel then starts on, so the series' x axis is in seconds.

The default blueprint shows the two robots in large 3-D views side by side, the camera
framed on the path (see `camera`), the text panels on the right and the series below,
with the side panels collapsed.

Ellipse scale (drawn, not physical): at every waypoint the major half-axis is `L` =
25 % of the path's bounding-box diagonal, clipped to [7 cm, 12 cm] (`ellipse_scale`), and
every other half-axis is L · λᵢ/λmax (λ the stiffness eigenvalues in N/m, so the drawn
shape is the stiffness ellipse normalised to its major axis), never below
`MIN_RATIO` · L so that a needle stays visible around its axis line. A 2-D ellipse (space
xy/xz/yz) is an ellipsoid whose third half-axis, normal to the stiffness plane, is
`FLAT_M`. The magnitudes are in the λmax/λmin series and the waypoint panel.
Colour by axis error: green when within `max_axis_error_deg`, then yellow → red, fully
red at max(10°, 10 · max_axis_error_deg). The desired line is 2 × 1.7 L long, the major
axis line 2 × 1.4 L.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from gcss_cli.output.recording_geometry import (
    BASE_SERIES,
    DESIRED_COLOR,
    DESIRED_HALF,
    FLAT_M,
    GHOST_COLOR,
    JOINT_PALETTE,
    LABEL_GAP,
    LOG_FLOOR_DEG,
    MAJOR_COLOR,
    MAJOR_LEN,
    MIN_RATIO,
    OPT_SERIES,
    PATH_COLOR,
    camera,
    ellipse_scale,
    ellipsoid_geometry,
    error_colors,
    ghost_segments,
    scalar,
)
from gcss_cli.output.recording_panels import blueprint, kj_schedule, legend_text, recording_name, waypoint_texts

__all__ = ["FLAT_M", "LOG_FLOOR_DEG", "MIN_RATIO", "blueprint", "camera", "ellipse_scale", "ellipsoid_geometry",
           "error_colors", "ghost_segments", "kj_schedule", "legend_text", "recording_name", "warm_up",
           "waypoint_texts", "write_recording"]


def _configure_quiet(quiet: bool) -> None:
    """Rerun's Rust side logs warnings (unresolved meshes, …) to stderr unless RUST_LOG says
    otherwise; read when the first recording starts.
    """
    if quiet:
        os.environ["RUST_LOG"] = "error"


def _time_indexes(rr: Any, arrays: dict[str, Any], n: int) -> list[Any]:
    """The timelines of a per-waypoint column: `waypoint`, and `time` [s] for a timed path."""
    idx = [rr.TimeColumn("waypoint", sequence=np.arange(n))]
    if bool(scalar(arrays, "timed", False)):
        idx.append(rr.TimeColumn("time", duration=np.asarray(arrays["t"], dtype=float)))
    return idx


def _log_robot(rec: Any, rr: Any, urdf: str, prefix: str, joint_names: list[str], q: np.ndarray,
               indexes: list[Any]) -> str:
    """Robot visual meshes under `prefix/`, frames `prefix/<link>`, one column of joint transforms per joint."""
    from rerun.urdf import UrdfTree

    tree = UrdfTree.from_file_path(urdf, prefix, frame_prefix=f"{prefix}/",
                                   static_transform_entity_path=f"{prefix}/tf_static")
    # the collision meshes would double the file and are never shown by default
    rr.send_chunks([c for c in tree.stream() if "/collision_geometries" not in c.entity_path], recording=rec)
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


def _log_ghost(rec: Any, rr: Any, starts: np.ndarray, ends: np.ndarray, indexes: list[Any]) -> None:
    from scipy.spatial.transform import Rotation

    n, k, _ = starts.shape
    seg = (ends - starts).reshape(-1, 3)
    length = np.linalg.norm(seg, axis=1)
    unit = seg / np.maximum(length, 1e-12)[:, None]
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, unit)  # rotate +z (the capsule's axis) onto the segment
    s = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(s, unit @ z)
    axis = np.where(s[:, None] > 1e-9, axis / np.maximum(s, 1e-12)[:, None], [1.0, 0.0, 0.0])
    quat = Rotation.from_rotvec(axis * angle[:, None]).as_quat()
    rec.send_columns("baseline/ghost", indexes=indexes,
                     columns=rr.Capsules3D.columns(lengths=length, translations=starts.reshape(-1, 3),
                                                   quaternions=quat).partition(np.full(n, k)))
    rec.log("baseline/ghost", rr.Capsules3D.from_fields(radii=0.035, colors=[GHOST_COLOR], fill_mode="solid"),
            static=True)


SCENE_COLOR = [150, 150, 160, 110]  # obstacles: grey, see-through
PLANE_HALF_SIZE = 1.0  # [m] the mounting plane is drawn as a square this far around its point


def _log_scene(rec: Any, rr: Any, arrays: dict[str, Any]) -> None:
    """The task's obstacles (`scene:`), static, under world/scene/<name>."""
    if "obstacle_names" not in arrays:
        return
    from scipy.spatial.transform import Rotation

    for name, shape, size, pos, rot, mesh in zip(*(np.asarray(arrays[f"obstacle_{k}"]) for k in (
            "names", "shapes", "sizes", "positions", "rotations", "meshes"))):
        quat = Rotation.from_matrix(rot).as_quat()
        path = f"world/scene/{str(name).replace(' ', '_')}"
        if shape == "plane":
            thin = 5e-4
            rec.log(path, rr.Boxes3D(centers=[pos - rot[:, 2] * thin], half_sizes=[[PLANE_HALF_SIZE] * 2 + [thin]],
                                     quaternions=[quat], colors=[SCENE_COLOR], fill_mode="solid"), static=True)
        elif shape == "box":
            rec.log(path, rr.Boxes3D(centers=[pos], half_sizes=[size / 2], quaternions=[quat], colors=[SCENE_COLOR],
                                     fill_mode="solid"), static=True)
        elif shape == "sphere":
            rec.log(path, rr.Ellipsoids3D(centers=[pos], half_sizes=[[size[0]] * 3], colors=[SCENE_COLOR],
                                          fill_mode="solid"), static=True)
        elif shape == "cylinder":
            rec.log(path, rr.Cylinders3D(lengths=[size[1]], radii=[size[0]], centers=[pos], quaternions=[quat],
                                         colors=[SCENE_COLOR], fill_mode="solid"), static=True)
        elif shape == "mesh" and Path(str(mesh)).is_file():
            rec.log(path, rr.Transform3D(translation=pos, mat3x3=rot, scale=size), static=True)
            rec.log(f"{path}/mesh", rr.Asset3D(path=str(mesh)), static=True)


def _scalars(rec: Any, rr: Any, path: str, values: Any, indexes: list[Any]) -> None:
    """One series' values at every waypoint, as one column."""
    rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))


def _series_style(rec: Any, rr: Any, path: str, name: str, color: list[int], width: float = 2.0) -> None:
    """A series' name, colour and line width (static)."""
    rec.log(path, rr.SeriesLines(names=name, colors=[color], widths=width), static=True)


def warm_up() -> None:
    """Import what writing a recording needs (Rerun with its URDF loader, Pinocchio, SciPy's
    rotations: a quarter of a second), so a worker that calls this early writes at full speed.
    """
    import pinocchio  # noqa: F401
    import rerun
    import rerun.blueprint
    import rerun.urdf  # noqa: F401
    from scipy.spatial.transform import Rotation  # noqa: F401

    from gcss_cli.model import robots  # noqa: F401


def _log_ellipses(rec: Any, rr: Any, arrays: dict[str, Any], entity: str, centers: np.ndarray, idx: list[Any],
                  scale: float, threshold: float, keys: tuple[str, str, str | None, str], desired: np.ndarray, label_side: np.ndarray, fill: str = "solid",
                  label: str = "major axis") -> None:
    """One run's ellipses (coloured by axis error) and major axes under `entity`; keys: the
    arrays' (axes, stiffness, major axis or None for the axes' first column, axis error).
    """
    k_axes, k_stiff, k_major, k_err = keys
    half, quat = ellipsoid_geometry(arrays[k_axes], arrays[k_stiff], scale)
    colors = error_colors(arrays[k_err], threshold)
    rec.send_columns(f"{entity}/ellipse", indexes=idx,
                     columns=rr.Ellipsoids3D.columns(centers=centers, half_sizes=half, quaternions=quat,
                                                     colors=colors))
    rec.log(f"{entity}/ellipse", rr.Ellipsoids3D.from_fields(fill_mode=fill), static=True)
    major = np.asarray(arrays[k_axes], dtype=float)[:, :, 0] if k_major is None else np.asarray(arrays[k_major],
                                                                                                dtype=float)
    major = major * np.where(np.sum(major * desired, axis=1)[:, None] * label_side > 0, -1.0, 1.0)
    tip = MAJOR_LEN * scale * major
    rec.send_columns(f"{entity}/major_axis", indexes=idx,
                     columns=rr.LineStrips3D.columns(strips=np.stack([centers - tip, centers + tip], axis=1)))
    rec.log(f"{entity}/major_axis", rr.LineStrips3D.from_fields(radii=0.004, colors=[MAJOR_COLOR]), static=True)
    rec.send_columns(f"{entity}/major_label", indexes=idx,
                     columns=rr.Points3D.columns(positions=centers + (MAJOR_LEN + LABEL_GAP) * scale * major))
    rec.log(f"{entity}/major_label", rr.Points3D.from_fields(
        radii=0.0005, colors=[MAJOR_COLOR], labels=[label], show_labels=True), static=True)


def write_recording(arrays: dict[str, Any], path: Path, checks: list[dict[str, Any]] | None = None,
                    quiet: bool = False) -> Path:
    """Write the Rerun recording of a run to `path` (see the module docstring for content,
    scale and colours). `checks` (`Check.as_dict()`s) go into the legend panel; `quiet`
    silences Rerun's own log messages. Every per-waypoint quantity is logged as one column
    (`send_columns`), so 1000 waypoints take a few chunks per entity, not one per waypoint.
    """
    _configure_quiet(quiet)
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    q = np.asarray(arrays["q"], dtype=float)
    n = len(q)
    joint_names = [str(j) for j in np.asarray(arrays["joint_names"])]
    threshold = float(scalar(arrays, "max_axis_error_deg", 0.0))
    position = np.asarray(arrays["position"], dtype=float)
    scale = ellipse_scale(position)

    rec = rr.RecordingStream("gcss")
    rec.save(path, default_blueprint=blueprint(arrays))
    try:
        rec.send_recording_name(recording_name(arrays))
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        idx = _time_indexes(rr, arrays, n)
        _log_robots(rec, rr, arrays, joint_names, q, idx)
        _log_scene(rec, rr, arrays)
        ee, desired, label_side = _log_path_and_desired(rec, rr, arrays, position, scale, idx)
        _log_all_ellipses(rec, rr, arrays, position, ee, desired, label_side, scale, threshold, idx)
        # text panels
        rec.log("info/legend", rr.TextDocument(legend_text(arrays, checks), media_type="text/markdown"), static=True)
        rec.send_columns("info/waypoint", indexes=idx, columns=rr.TextDocument.columns(text=waypoint_texts(arrays)))
        rec.log("info/waypoint", rr.TextDocument.from_fields(media_type="text/markdown"), static=True)

        _log_series(rec, rr, arrays, joint_names, threshold, n, idx)
    finally:
        rec.flush()
        rec.disconnect()
    return path


def _log_robots(rec: Any, rr: Any, arrays: dict[str, Any], joint_names: list[str], q: np.ndarray,
                idx: list[Any]) -> None:
    """The optimised robot with its meshes (their packages put on ROS_PACKAGE_PATH), the baseline as a ghost."""
    from gcss_cli.model.meshes import find_meshes

    has_baseline = "baseline_q" in arrays
    urdf = scalar(arrays, "urdf")
    if urdf and Path(str(urdf)).is_file():
        lookup = find_meshes(Path(str(urdf)), [str(d) for d in np.asarray(arrays.get("package_dirs", []))])
        known = [d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
        os.environ["ROS_PACKAGE_PATH"] = os.pathsep.join(dict.fromkeys(lookup.package_path + known))
        _log_robot(rec, rr, str(urdf), "optimized", joint_names, q, idx)
        if has_baseline and "end_effector" in arrays:
            starts, ends = ghost_segments(str(urdf), str(scalar(arrays, "end_effector")), joint_names,
                                          np.asarray(arrays["baseline_q"], dtype=float))
            _log_ghost(rec, rr, starts, ends, idx)


def _log_path_and_desired(rec: Any, rr: Any, arrays: dict[str, Any], position: np.ndarray, scale: float,
                          idx: list[Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The path, the current waypoint and the desired axis; returns the ellipses' centres (the
    end effector), the unit desired axes and the side (±1) the desired line is labelled at.
    """
    # path and current waypoint
    rec.log("world/path", rr.LineStrips3D([position], colors=[PATH_COLOR], radii=0.0008), static=True)
    rec.send_columns("world/target", indexes=idx, columns=rr.Points3D.columns(positions=position))
    rec.log("world/target", rr.Points3D.from_fields(colors=[[255, 255, 255]], radii=0.004), static=True)

    # desired axis: a long thin line through the centre, labelled at its tail
    ee = np.asarray(arrays.get("ee_position", position), dtype=float)
    desired = np.asarray(arrays["desired_axis"], dtype=float)
    desired = desired / np.maximum(np.linalg.norm(desired, axis=1, keepdims=True), 1e-12)
    rec.send_columns("world/desired", indexes=idx,
                     columns=rr.Arrows3D.columns(origins=ee - DESIRED_HALF * scale * desired,
                                                 vectors=2 * DESIRED_HALF * scale * desired))
    rec.log("world/desired", rr.Arrows3D.from_fields(colors=[DESIRED_COLOR], radii=0.0012), static=True)
    perpendicular = str(scalar(arrays, "mode", "")) == "perpendicular"
    # labelled beyond its lower end (its tail when level): a hand above the end effector
    # does not hide the label there; the major axis (sign-free) is labelled at its other end
    label_side = np.where(desired[:, 2] < -1e-6, 1.0, -1.0)[:, None]
    rec.send_columns("world/desired_label", indexes=idx, columns=rr.Points3D.columns(
        positions=ee + label_side * (DESIRED_HALF + LABEL_GAP) * scale * desired))
    rec.log("world/desired_label", rr.Points3D.from_fields(
        radii=0.0005, colors=[DESIRED_COLOR], labels=["motion" if perpendicular else "desired"],
        show_labels=True), static=True)

    return ee, desired, label_side


def _log_all_ellipses(rec: Any, rr: Any, arrays: dict[str, Any], position: np.ndarray, ee: np.ndarray,
                      desired: np.ndarray, label_side: np.ndarray, scale: float, threshold: float,
                      idx: list[Any]) -> None:
    """The optimised and baseline ellipses with their major axes, and the total's with an active stiffness."""
    has_baseline = "baseline_q" in arrays
    runs = [("optimized", ee, "ellipse_axes", "ellipse_stiffness", "major_axis", "axis_error_deg")]
    if has_baseline and "baseline_ellipse_axes" in arrays:
        runs.append(("baseline", position, "baseline_ellipse_axes", "baseline_ellipse_stiffness",
                     "baseline_major_axis", "baseline_axis_error_deg"))
    for prefix, centers, k_axes, k_stiff, k_major, k_err in runs:
        _log_ellipses(rec, rr, arrays, f"{prefix}/stiffness", centers, idx, scale, threshold,
                      (k_axes, k_stiff, k_major, k_err), desired, label_side)
    if "active_total_ellipse_axes" in arrays:  # the total (passive + active): a wireframe over the passive
        _log_ellipses(rec, rr, arrays, "optimized/total_stiffness", ee, idx, scale, threshold,
                      ("active_total_ellipse_axes", "active_total_ellipse_stiffness", None,
                       "active_total_axis_error_deg"), desired, label_side, fill="MajorWireframe",
                      label="major axis (total)")


def _log_series(rec: Any, rr: Any, arrays: dict[str, Any], joint_names: list[str], threshold: float, n: int,
                idx: list[Any]) -> None:
    """The time series: axis error (linear and log₁₀), β, λmax/λmin, the Kj schedule and the joints."""
    for name, key, color, label in [("optimized", "axis_error_deg", OPT_SERIES, "optimised"),
                                    ("baseline", "baseline_axis_error_deg", BASE_SERIES, "baseline IK")]:
        if key in arrays:
            err = np.asarray(arrays[key], dtype=float)
            _series_style(rec, rr, f"series/axis_error/{name}", label, color)
            _scalars(rec, rr, f"series/axis_error/{name}", err, idx)
            _series_style(rec, rr, f"series/axis_error_log10/{name}", label, color,
                          2.5 if name == "optimized" else 1.5)
            _scalars(rec, rr, f"series/axis_error_log10/{name}", np.log10(np.maximum(err, LOG_FLOOR_DEG)), idx)
    _series_style(rec, rr, "series/axis_error/threshold", "threshold", [220, 60, 60], 1.0)
    _scalars(rec, rr, "series/axis_error/threshold", np.full(n, threshold), idx)
    if threshold > 0:
        _series_style(rec, rr, "series/axis_error_log10/threshold", f"threshold {threshold:g}°", [220, 60, 60], 1.0)
        _scalars(rec, rr, "series/axis_error_log10/threshold", np.full(n, np.log10(threshold)), idx)
    for name, key, color, label in [("optimized", "beta", OPT_SERIES, "optimised"),
                                    ("baseline", "baseline_beta", BASE_SERIES, "baseline IK")]:
        if key in arrays:
            _series_style(rec, rr, f"series/beta/{name}", label, color)
            _scalars(rec, rr, f"series/beta/{name}", arrays[key], idx)
    for which, shade in (("max", 0), ("min", 1)):
        for name, key, color, label in [
                ("optimized", f"lambda_{which}", [[40, 160, 60], [120, 210, 120]][shade], "optimised"),
                ("baseline", f"baseline_lambda_{which}", [[110, 110, 110], [180, 180, 180]][shade], "baseline")]:
            if key in arrays:
                _series_style(rec, rr, f"series/lambda/{which}/{name}", f"λ{which} {label}", color)
                _scalars(rec, rr, f"series/lambda/{which}/{name}", arrays[key], idx)
    kj = kj_schedule(arrays)
    for k, jn in enumerate(joint_names if kj is not None else []):
        assert kj is not None
        _series_style(rec, rr, f"series/kj/{jn}", f"Kj {jn}", list(JOINT_PALETTE[k % len(JOINT_PALETTE)]))
        _scalars(rec, rr, f"series/kj/{jn}", kj[:, k], idx)
    for run_name, key in (("optimized", "q"), ("baseline", "baseline_q")):
        if key not in arrays:
            continue
        qq = np.asarray(arrays[key], dtype=float)
        for k, jn in enumerate(joint_names):
            p = f"series/joints/{run_name}/{jn}"
            hue = np.array(JOINT_PALETTE[k % len(JOINT_PALETTE)], dtype=float)
            if run_name == "baseline":  # the same hue, pale
                hue = 0.45 * hue + 0.55 * 255
            _series_style(rec, rr, p, f"{jn} ({run_name})", hue.astype(int).tolist(),
                          2.0 if run_name == "optimized" else 1.2)
            _scalars(rec, rr, p, qq[:, k], idx)
