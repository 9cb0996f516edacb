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

import numpy as np

MIN_RATIO = 0.08  # thinnest drawn half-axis, as a fraction of the drawn major half-axis
FLAT_M = 0.002  # thickness (half) of a drawn 2-D ellipse [m]
DESIRED_HALF = 1.7  # desired line: ± this × L through the centre
MAJOR_LEN = 1.4  # major-axis line: ± this × L through the centre
LABEL_GAP = 0.45  # labels sit this × L beyond the line's end (a label is centred on its anchor)
RED_AT_DEG = 10.0  # axis error drawn fully red (or 10 × threshold when larger)
LOG_FLOOR_DEG = 1e-6  # axis errors below this are drawn at it on the log scale [deg]

GREEN = np.array([40, 190, 70])
YELLOW = np.array([240, 200, 30])
RED = np.array([220, 40, 40])
DESIRED_COLOR = [40, 110, 255]
MAJOR_COLOR = [240, 240, 240]  # light: the viewer's background is dark
PATH_COLOR = [150, 150, 150]
GHOST_COLOR = [150, 150, 160, 110]
OPT_SERIES = [40, 160, 60]
BASE_SERIES = [140, 140, 140]
JOINT_PALETTE = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75],
                 [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]]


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


def ellipse_scale(position: np.ndarray) -> float:
    """Drawn major half-axis L [m]: 25 % of the path's bounding-box diagonal, in [7 cm, 12 cm]."""
    p = np.asarray(position, dtype=float)
    diagonal = float(np.linalg.norm(np.ptp(p, axis=0))) if len(p) > 1 else 0.0
    return float(np.clip(0.25 * diagonal, 0.07, 0.12))


def ellipsoid_geometry(axes: np.ndarray, stiffness: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Ellipse axes (N,3,m) world unit columns (major first) and eigenvalues (N,m) [N/m]
    → half sizes (N,3) [m] (major = `scale`) and quaternions (N,4) xyzw of the drawn ellipsoids."""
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
    half = np.full((n, 3), FLAT_M)
    half[:, :m] = scale * np.maximum(ratio, MIN_RATIO)
    return half, quat


def camera(position: np.ndarray, space: str, distance_scale: float = 1.0) -> dict[str, np.ndarray]:
    """Default eye of the 3-D views: looking at the path's bounding-box centre from the side
    away from the robot's base, across the path; for a 2-D stiffness plane from 30° off the
    plane at least, and from below, where the hand does not hide the ellipse: 55° below
    for xy, 30° for the others. Distance: 1.6 × the path's diagonal + 0.35 m, in [0.95, 3] m. Returns position, look_target
    and eye_up [m] for `EyeControls3D`."""
    p = np.asarray(position, dtype=float)
    lo, hi = p.min(axis=0), p.max(axis=0)
    target = 0.5 * (lo + hi)
    diagonal = float(np.linalg.norm(hi - lo))
    outward = np.array([target[0], target[1], 0.0])
    outward = outward / np.linalg.norm(outward) if np.linalg.norm(outward) > 1e-6 else np.array([1.0, 0.0, 0.0])
    along = (hi - lo) * [1.0, 1.0, 0.0]
    if np.linalg.norm(along) > 1e-6 and len(p) > 1:  # principal horizontal direction of the path
        c = p[:, :2] - p[:, :2].mean(axis=0)
        _, v = np.linalg.eigh(c.T @ c)
        a = np.array([*v[:, -1], 0.0])
        across = np.array([-a[1], a[0], 0.0])
        across = across if across @ outward >= 0 else -across
        horizontal = across + 0.35 * a  # a three-quarter view, not end-on nor flat-on
    else:
        horizontal = outward
    normal = {"xz": np.array([0.0, 1.0, 0.0]), "yz": np.array([1.0, 0.0, 0.0])}.get(space)
    if normal is not None:  # a vertical stiffness plane: look at it from 30° off the plane at least
        normal = normal if normal @ horizontal >= 0 else -normal
        horizontal = horizontal / np.linalg.norm(horizontal)
        if abs(horizontal @ normal) < 0.5:
            horizontal = horizontal + normal
    horizontal = horizontal / np.linalg.norm(horizontal)
    elevation = np.deg2rad(-55.0 if space == "xy" else -30.0)
    direction = np.cos(elevation) * horizontal + np.array([0.0, 0.0, np.sin(elevation)])
    distance = float(np.clip(1.6 * diagonal + 0.35, 0.95, 3.0)) * distance_scale
    return {"position": target + distance * direction, "look_target": target, "eye_up": np.array([0.0, 0.0, 1.0])}


def _configure_quiet(quiet: bool) -> None:
    """Rerun's Rust side logs warnings (unresolved meshes, …) to stderr unless RUST_LOG says
    otherwise; read when the first recording starts."""
    if quiet:
        os.environ["RUST_LOG"] = "error"


def _time_indexes(rr, arrays, n):
    idx = [rr.TimeColumn("waypoint", sequence=np.arange(n))]
    if bool(_scalar(arrays, "timed", False)):
        idx.append(rr.TimeColumn("time", duration=np.asarray(arrays["t"], dtype=float)))
    return idx


def _log_robot(rec, rr, urdf: str, prefix: str, joint_names, q, indexes) -> str:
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


def ghost_segments(urdf: str, end_effector: str, joint_names, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N,K+1,3) [m] from the URDF root through the joint origins of the chain
    to the end-effector frame, at each row of `q` (other joints at 0), with the K segments of
    non-zero length kept: returns (starts (N,K,3), ends (N,K,3))."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(urdf)
    data = model.createData()
    fid = model.getFrameId(end_effector)
    if fid >= len(model.frames):
        raise ValueError(f"frame {end_effector} not in {urdf}")
    chain, j = [], model.frames[fid].parentJoint
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    chain.reverse()
    slots = []
    for k, name in enumerate(joint_names):
        if model.existJointName(str(name)):
            jm = model.joints[model.getJointId(str(name))]
            slots.append((k, jm.idx_q, jm.nq))
    base = pin.neutral(model)
    pts = np.zeros((len(q), len(chain) + 2, 3))
    for i, row in enumerate(np.asarray(q, dtype=float)):
        qp = base.copy()
        for k, iq, nq in slots:
            if nq == 1:
                qp[iq] = row[k]
            else:  # continuous joint: (cos, sin)
                qp[iq], qp[iq + 1] = np.cos(row[k]), np.sin(row[k])
        pin.framesForwardKinematics(model, data, qp)
        for c, jid in enumerate(chain):
            pts[i, c + 1] = data.oMi[jid].translation
        pts[i, -1] = data.oMf[fid].translation
    seg = np.diff(pts, axis=1)
    keep = np.linalg.norm(seg, axis=2).max(axis=0) > 1e-4  # coincident joint origins (Panda's 1–2, 5–6…)
    return pts[:, :-1][:, keep], pts[:, 1:][:, keep]


def _log_ghost(rec, rr, starts, ends, indexes) -> None:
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


def _log_scene(rec, rr, arrays) -> None:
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


def _scalars(rec, rr, path, values, indexes):
    rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))


def _series_style(rec, rr, path, name, color, width=2.0):
    rec.log(path, rr.SeriesLines(names=name, colors=[color], widths=width), static=True)


def kj_schedule(arrays) -> np.ndarray | None:
    """(N,n) Kj per waypoint [N·m/rad] when it changes along the path (a schedule), else None."""
    if "kj_path" not in arrays:
        return None
    kj = np.asarray(arrays["kj_path"], dtype=float)
    return kj if kj.ndim == 2 and len(kj) and float(np.ptp(kj, axis=0).max()) > 0 else None


def recording_name(arrays) -> str:
    """The task's `name` (or its file stem), so several open recordings can be told apart."""
    name = str(_scalar(arrays, "name", "") or "")
    return name or f"gcss {_scalar(arrays, 'robot', '')} {_scalar(arrays, 'mode', '')}".strip()


def blueprint(arrays, eye: dict | None = None):
    """Default layout: the two robots in large 3-D views side by side, framed on the path,
    the legend and the current waypoint's numbers on the right, time series below."""
    import rerun.blueprint as rrb

    threshold = float(_scalar(arrays, "max_axis_error_deg", 0.0))
    if eye is None:
        eye = camera(np.asarray(arrays["position"]), str(_scalar(arrays, "space", "xy")))

    def view3d(name, hide):
        return rrb.Spatial3DView(
            name=name, origin="/", contents=["+ /**", f"- /{hide}/**"],
            eye_controls=rrb.EyeControls3D(position=eye["position"], look_target=eye["look_target"],
                                           eye_up=eye["eye_up"]))

    def series(name, origin, keys, legend=True, floor=None):
        """A plot whose y range leaves room above the data for its legend (one row a series)."""
        vals = [np.asarray(arrays[k], dtype=float) for k in keys if k in arrays]
        axis = None
        if vals:
            v = np.concatenate([x.ravel() for x in vals])
            v = np.log10(np.maximum(v, floor)) if floor else v
            v = v[np.isfinite(v)]
            if v.size:
                lo, hi = float(v.min()), float(v.max())
                span = max(hi - lo, 0.05 * max(abs(hi), 1.0))
                top = hi + (0.17 * len(vals) + 0.05) * span if legend else hi + 0.05 * span
                axis = rrb.ScalarAxis(range=(lo - 0.05 * span, top))
        return rrb.TimeSeriesView(name=name, origin=origin, axis_y=axis,
                                  plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.LeftTop, visible=legend))

    top = rrb.Horizontal(
        view3d("optimised", "baseline"), view3d("baseline IK (grey ghost)", "optimized"),
        rrb.Vertical(rrb.TextDocumentView(name="legend", origin="/info/legend"),
                     rrb.TextDocumentView(name="current waypoint", origin="/info/waypoint"), row_shares=[7, 3]),
        column_shares=[4, 4, 2])
    schedule = [series("Kj schedule [N·m/rad]", "/series/kj", ["kj_path"])] if kj_schedule(arrays) is not None else []
    bottom = rrb.Horizontal(
        series(f"axis error: log₁₀(deg); −1 = 0.1°, threshold {threshold:g}°", "/series/axis_error_log10",
               ["axis_error_deg", "baseline_axis_error_deg", "max_axis_error_deg"], floor=LOG_FLOOR_DEG),
        *schedule,
        series("β (Eq. 11)", "/series/beta", ["beta", "baseline_beta"]),
        series("λmax, λmin [N/m]", "/series/lambda",
               ["lambda_max", "baseline_lambda_max", "lambda_min", "baseline_lambda_min"]),
        series("joint angles [rad]: bright optimised, pale baseline", "/series/joints", ["q", "baseline_q"],
               legend=False),
    )
    timed = bool(_scalar(arrays, "timed", False))
    return rrb.Blueprint(rrb.Vertical(top, bottom, row_shares=[3, 1.3]),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline="time" if timed else "waypoint"))


def _stats(arrays, key: str, threshold: float) -> str:
    e = np.asarray(arrays[key], dtype=float)
    return f"{np.nanmean(e):.3g}° | {np.nanmax(e):.3g}° | {int(np.sum(e <= threshold))}/{len(e)}"


def legend_text(arrays, checks=None) -> str:
    """Markdown of the legend panel: colours and shapes, the metrics of both runs, the checks."""
    threshold = float(_scalar(arrays, "max_axis_error_deg", 0.0))
    red_at = max(RED_AT_DEG, 10.0 * threshold)
    perpendicular = str(_scalar(arrays, "mode", "")) == "perpendicular"
    scale = ellipse_scale(arrays["position"])
    lines = [
        f"## {recording_name(arrays)}",
        (f"{_scalar(arrays, 'robot', '')}, mode {_scalar(arrays, 'mode', '')}, space {_scalar(arrays, 'space', '')}, "
         f"α = {float(_scalar(arrays, 'alpha', float('nan'))):g}, {len(np.asarray(arrays['q']))} waypoints"),
        "",
        f"**Ellipse colour** = axis error: green ≤ threshold {threshold:g}°, yellow just above, red at ≥ {red_at:g}°.",
        "**Blue thin line**: " + ("the motion direction (major axis wanted across it)." if perpendicular
                                  else "the desired axis."),
        "**White line**: the ellipse's major axis.",
        (f"**Ellipse size** is normalised: major half-axis {scale * 100:.3g} cm, the others ∝ λᵢ/λmax "
         f"(at least {MIN_RATIO:g} × it); magnitudes in the λ plot."),
        "**Grey ghost**: the baseline IK robot.",
        "",
        "| axis error | mean | max | ≤ threshold |", "|---|---|---|---|",
    ]
    if "baseline_axis_error_deg" in arrays:
        lines.append(f"| baseline IK | {_stats(arrays, 'baseline_axis_error_deg', threshold)} |")
    lines.append(f"| optimised | {_stats(arrays, 'axis_error_deg', threshold)} |")
    if checks:
        lines += ["", "| check | value | limit | |", "|---|---|---|---|"]
        for c in checks:
            lines.append(f"| {c.get('name')} | {float(c.get('value', float('nan'))):.3g} | "
                         f"{float(c.get('limit', float('nan'))):.3g} | {'pass' if c.get('passed') else '**FAIL**'} |")
    return "\n".join(lines)


def waypoint_texts(arrays) -> list[str]:
    """Markdown of the current-waypoint panel, one per waypoint."""
    n = len(np.asarray(arrays["q"]))
    timed = bool(_scalar(arrays, "timed", False))
    t = np.asarray(arrays["t"], dtype=float) if "t" in arrays else np.zeros(n)
    cols = [("axis error [°]", "axis_error_deg", "baseline_axis_error_deg", "{:.3g}"),
            ("β", "beta", "baseline_beta", "{:.3g}"),
            ("λmax [N/m]", "lambda_max", "baseline_lambda_max", "{:.4g}"),
            ("λmin [N/m]", "lambda_min", "baseline_lambda_min", "{:.4g}")]
    have = [(label, np.asarray(arrays[a], dtype=float),
             np.asarray(arrays[b], dtype=float) if b in arrays else None, fmt)
            for label, a, b, fmt in cols if a in arrays]
    out = []
    for i in range(n):
        head = f"**waypoint {i} / {n - 1}**" + (f", t = {t[i]:.3f} s" if timed else "")
        rows = [head, "", "| | optimised | baseline |", "|---|---|---|"]
        for label, a, b, fmt in have:
            rows.append(f"| {label} | {fmt.format(a[i])} | {fmt.format(b[i]) if b is not None else ''} |")
        out.append("\n".join(rows))
    return out


def warm_up() -> None:
    """Import what writing a recording needs (Rerun with its URDF loader, Pinocchio, SciPy's
    rotations: a quarter of a second), so a worker that calls this early writes at full speed."""
    import pinocchio  # noqa: F401
    import rerun
    import rerun.blueprint
    import rerun.urdf  # noqa: F401
    from scipy.spatial.transform import Rotation  # noqa: F401

    from gcss_cli.model import robots  # noqa: F401



def _log_ellipses(rec, rr, arrays, entity: str, centers: np.ndarray, idx, scale: float, threshold: float,
                  keys: tuple, desired: np.ndarray, label_side: np.ndarray, fill: str = "solid",
                  label: str = "major axis") -> None:
    """One run's ellipses (coloured by axis error) and major axes under `entity`; keys: the
    arrays' (axes, stiffness, major axis or None for the axes' first column, axis error)."""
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


def write_recording(arrays: dict, path: Path, checks: list[dict] | None = None, quiet: bool = False) -> Path:
    """Write the Rerun recording of a run to `path` (see the module docstring for content,
    scale and colours). `checks` (`Check.as_dict()`s) go into the legend panel; `quiet`
    silences Rerun's own log messages. Every per-waypoint quantity is logged as one column
    (`send_columns`), so 1000 waypoints take a few chunks per entity, not one per waypoint."""
    _configure_quiet(quiet)
    import rerun as rr

    from gcss_cli.model.robots import find_meshes

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    q = np.asarray(arrays["q"], dtype=float)
    n = len(q)
    joint_names = [str(j) for j in np.asarray(arrays["joint_names"])]
    threshold = float(_scalar(arrays, "max_axis_error_deg", 0.0))
    has_baseline = "baseline_q" in arrays
    position = np.asarray(arrays["position"], dtype=float)
    scale = ellipse_scale(position)

    rec = rr.RecordingStream("gcss")
    rec.save(path, default_blueprint=blueprint(arrays))
    try:
        rec.send_recording_name(recording_name(arrays))
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        idx = _time_indexes(rr, arrays, n)

        # robots: the optimised one with its meshes, the baseline as a ghost
        urdf = _scalar(arrays, "urdf")
        if urdf and Path(str(urdf)).is_file():
            lookup = find_meshes(Path(str(urdf)), [str(d) for d in np.asarray(arrays.get("package_dirs", []))])
            known = [d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
            os.environ["ROS_PACKAGE_PATH"] = os.pathsep.join(dict.fromkeys(lookup.package_path + known))
            _log_robot(rec, rr, str(urdf), "optimized", joint_names, q, idx)
            if has_baseline and "end_effector" in arrays:
                starts, ends = ghost_segments(str(urdf), str(_scalar(arrays, "end_effector")), joint_names,
                                              np.asarray(arrays["baseline_q"], dtype=float))
                _log_ghost(rec, rr, starts, ends, idx)

        _log_scene(rec, rr, arrays)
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
        perpendicular = str(_scalar(arrays, "mode", "")) == "perpendicular"
        # labelled beyond its lower end (its tail when level): a hand above the end effector
        # does not hide the label there; the major axis (sign-free) is labelled at its other end
        label_side = np.where(desired[:, 2] < -1e-6, 1.0, -1.0)[:, None]
        rec.send_columns("world/desired_label", indexes=idx, columns=rr.Points3D.columns(
            positions=ee + label_side * (DESIRED_HALF + LABEL_GAP) * scale * desired))
        rec.log("world/desired_label", rr.Points3D.from_fields(
            radii=0.0005, colors=[DESIRED_COLOR], labels=["motion" if perpendicular else "desired"],
            show_labels=True), static=True)

        # ellipses and major axes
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

        # text panels
        rec.log("info/legend", rr.TextDocument(legend_text(arrays, checks), media_type="text/markdown"), static=True)
        rec.send_columns("info/waypoint", indexes=idx, columns=rr.TextDocument.columns(text=waypoint_texts(arrays)))
        rec.log("info/waypoint", rr.TextDocument.from_fields(media_type="text/markdown"), static=True)

        # time series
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
            _series_style(rec, rr, f"series/kj/{jn}", f"Kj {jn}", list(JOINT_PALETTE[k % len(JOINT_PALETTE)]))
            _scalars(rec, rr, f"series/kj/{jn}", kj[:, k], idx)
        for run_name, key in (("optimized", "q"), ("baseline", "baseline_q")):
            if key not in arrays:
                continue
            qq = np.asarray(arrays[key], dtype=float)
            for k, jn in enumerate(joint_names):
                p = f"series/joints/{run_name}/{jn}"
                color = np.array(JOINT_PALETTE[k % len(JOINT_PALETTE)], dtype=float)
                if run_name == "baseline":  # the same hue, pale
                    color = 0.45 * color + 0.55 * 255
                _series_style(rec, rr, p, f"{jn} ({run_name})", color.astype(int).tolist(),
                              2.0 if run_name == "optimized" else 1.2)
                _scalars(rec, rr, p, qq[:, k], idx)
    finally:
        rec.flush()
        rec.disconnect()
    return path
