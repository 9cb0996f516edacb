"""What the recording draws, apart from Rerun: the colours, the drawn scale and shape of the
ellipses, the camera framed on the path and the baseline ghost's segments (the rules are in
`output.recording`'s docstring).
"""

from __future__ import annotations

from typing import Any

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


def scalar(arrays: dict[str, Any], key: str, default: Any = None) -> Any:
    """A 0-d array of `arrays` as its Python value (other arrays as they are), `default` when absent."""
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
    → half sizes (N,3) [m] (major = `scale`) and quaternions (N,4) xyzw of the drawn ellipsoids.
    """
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
    and eye_up [m] for `EyeControls3D`.
    """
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


def ghost_segments(urdf: str, end_effector: str, joint_names: list[str], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N,K+1,3) [m] from the URDF root through the joint origins of the chain
    to the end-effector frame, at each row of `q` (other joints at 0), with the K segments of
    non-zero length kept: returns (starts (N,K,3), ends (N,K,3)).
    """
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
