"""`gcss simulate DIR`: the paper's experiments in MuJoCo (optional extra `sim`).

Model. The arm's URDF (result.npz `urdf`) is rewritten into MuJoCo: <visual> and
<collision> elements are dropped (no meshes are loaded; the robot's links do not
collide with anything), joints not in `joint_names` (e.g. the Panda fingers) become
fixed at 0, fixed links are kept as bodies (`fusestatic="false"`) so the end-effector
frame exists, and every joint gets `armature` (reflected rotor inertia, default
0.1 kg·m² as MuJoCo Menagerie's Panda). The only contact geometry is a small sphere
("bolt") at the end-effector frame and, in the contact scenario, a rigid slot of two
boxes. The end-effector position of the MuJoCo model is checked against Pinocchio.

Controller (every scenario): joint impedance
    τ = Kj (q_ref(t) − q) − D q̇ + qfrc_bias(q, q̇),   D_i = 2 ζ sqrt(Kj_i M_ii(q))
with qfrc_bias the exact gravity + Coriolis terms of the MuJoCo model (computed in
mj_step1, applied in mj_step2, Euler integrator). q_ref(t) interpolates the joint
waypoints linearly in time; untimed results get `simulate.duration`, else
max(1 s, 1 s per 100 waypoints). After the trajectory the reference is held for
`hold` s. When the interaction force (contact + applied) exceeds `force_limit`, the
robot "stops" like a collision reflex: its reference is frozen where it is.

Scenarios: gcss (optimised q, task Kj), baseline (baseline IK q, task Kj), compliant and
stiff (optimised q, uniform Kj at the lower/upper stiffness bound).

Probe: at each waypoint hold q_ref, push the end effector with F = f·(along + lateral),
settle, and compare the deflection with C·F, C = J_v Kj⁻¹ J_vᵀ (Pinocchio).

Active stiffness (a task with `stiffness.active`): the gcss and baseline scenarios add a
Cartesian spring τ += J_vᵀ K_a (p_ref − p) towards the path's position, K_a the active
stiffness their trajectory needs (result.npz `active_k_world`, `baseline_active_k_world`,
interpolated like the reference) with a Cartesian damper D_c = 2ζ Σᵢ sqrt(kᵢ mᵢ) uᵢuᵢᵀ
over its eigenpairs (mᵢ the arm's effective mass along uᵢ); the probe adds it too and
expects the total stiffness's deflection, C = J_v (Kj + J_vᵀ K_a J_v)⁻¹ J_vᵀ.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcss_cli import host
from gcss_cli.errors import GcssError, OutputError
from gcss_cli.output.files import load_result
from gcss_cli.task.simulate import Simulate

DEFAULT_UNIFORM = (20.0, 1200.0)  # N·m/rad: the paper's compliant and stiff modes
RECORD_DT = 0.01  # s between stored samples


class SimulatorMissing(GcssError):
    """mujoco is not installed."""


def require_mujoco():
    try:
        import mujoco
    except ImportError as e:
        raise SimulatorMissing(f"the simulator needs MuJoCo, which is not installed ({e}); "
                               "install it with: pip install gcss[sim]") from None
    return mujoco


# ----------------------------------------------------------------------------- inputs


@dataclass
class SimInputs:
    folder: Path
    arrays: dict
    task: object  # gcss_cli.task.schema.Task
    sim: Simulate
    arm: object  # gcss_cli.model.robots.Arm


def load_inputs(folder: Path) -> SimInputs:
    """Read DIR/result.npz and DIR/task.yaml; `OutputError` when DIR is not a gcss output folder."""
    from gcss_cli.model.robots import load_arm
    from gcss_cli.task.schema import load_task

    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError("not a folder; give the output folder of `gcss optimize`", file=folder)
    missing = [f for f in ("result.npz", "task.yaml") if not (folder / f).exists()]
    if missing:
        raise OutputError(f"not a gcss output folder: {', '.join(missing)} missing (run `gcss optimize` first)",
                          file=folder)
    arrays = load_result(folder, ("t", "q", "kj", "joint_names", "position", "tangent", "baseline_q", "urdf",
                                  "timed", "end_effector"))
    task, _ = load_task(folder / "task.yaml")
    r = task.robot
    urdf = Path(r.urdf) if r.urdf else None
    names = [str(j) for j in arrays["joint_names"]]
    try:
        arm = load_arm(name=r.name, urdf=urdf, end_effector=r.end_effector, locked_joints=r.locked_joints, q0=r.q0)
    except GcssError:
        arm = None
    if (arm is None or list(arm.joint_names) != names) and r.locked_joints == []:
        # task.yaml may list `locked_joints: []` for "the robot's default": lock what result.npz lacks
        arm = load_arm(name=r.name, urdf=urdf, end_effector=r.end_effector, locked_joints=None, q0=r.q0)
    if arm is None or list(arm.joint_names) != names:
        raise OutputError("joint names of result.npz do not match the robot of task.yaml", file=folder)
    return SimInputs(folder, arrays, task, task.simulate or Simulate(), arm)


def scheduled_kj(arrays) -> np.ndarray:
    """(N,n) joint stiffness at every waypoint [N·m/rad]: result.npz's `kj_path` (a
    stiffness schedule, or the constant Kj on every row), else `kj` on every row."""
    q = np.asarray(arrays["q"], float)
    if "kj_path" in arrays and np.shape(arrays["kj_path"]) == q.shape:
        return np.asarray(arrays["kj_path"], float)
    return np.tile(np.asarray(arrays["kj"], float), (len(q), 1))


def uniform_bounds(inp: SimInputs) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint (compliant, stiff) Kj: simulate.uniform_stiffness, else stiffness.joint_bounds, else 20/1200."""
    n = inp.arm.n
    if inp.sim.uniform_stiffness is not None:
        lo, hi = inp.sim.uniform_stiffness
        return np.full(n, lo), np.full(n, hi)
    if inp.task.stiffness.joint_bounds is not None:
        pairs = np.array(inp.task.stiffness.bound_pairs(n), float)
        return pairs[:, 0].copy(), pairs[:, 1].copy()
    chosen_within = inp.arrays.get("kj_bounds")  # task.yaml keeps the chosen Kj, result.npz its bounds
    if chosen_within is not None and chosen_within.shape == (n, 2) and np.all(np.isfinite(chosen_within)):
        return chosen_within[:, 0].copy(), chosen_within[:, 1].copy()
    return np.full(n, DEFAULT_UNIFORM[0]), np.full(n, DEFAULT_UNIFORM[1])


def path_frames(tangent: np.ndarray) -> np.ndarray:
    """(…,3) tangents → (…,3,3) rows along, lateral, normal (see simulate_schema)."""
    t = tangent / np.linalg.norm(tangent, axis=-1, keepdims=True)
    lat = np.cross(np.array([0.0, 0.0, 1.0]), t)
    small = np.linalg.norm(lat, axis=-1) < 1e-6
    if np.any(small):
        lat[small] = np.cross(np.array([0.0, 1.0, 0.0]), t[small])  # vertical tangent: lateral = world x (or −x)
    lat /= np.linalg.norm(lat, axis=-1, keepdims=True)
    nor = np.cross(t, lat)
    return np.stack([t, lat, nor], axis=-2)


def trajectory_times(arrays: dict, sim: Simulate) -> np.ndarray:
    t = np.asarray(arrays["t"], float)
    n = len(t)
    if bool(arrays["timed"]):
        return t - t[0]
    dur = sim.duration if sim.duration is not None else max(1.0, n / 100.0)
    return np.linspace(0.0, dur, n)


# ----------------------------------------------------------------------------- model


def _mujoco_urdf_text(urdf: Path, joint_names: list[str], armature: float) -> str:
    root = ET.fromstring(urdf.read_text(encoding="utf-8"))
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    for j in root.findall("joint"):
        if j.get("type") != "fixed" and j.get("name") not in joint_names:
            j.set("type", "fixed")  # locked (e.g. the gripper fingers) at 0
            for tag in ("limit", "dynamics", "axis", "mimic", "safety_controller", "calibration"):
                for e in j.findall(tag):
                    j.remove(e)
    for e in root.findall("mujoco"):
        root.remove(e)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", fusestatic="false", discardvisual="true", balanceinertia="true",
                  angle="radian")
    return ET.tostring(root, encoding="unicode")


@dataclass
class SimModel:
    model: object
    data: object
    dof: np.ndarray  # MuJoCo dof index of each gcss joint
    qadr: np.ndarray  # MuJoCo qpos index of each gcss joint
    site: int  # end-effector site
    bolt: int  # bolt geom
    slot_geoms: list[int] = field(default_factory=list)
    slot_info: dict | None = None


def _ee_body_and_offset(arm, body_names: set[str]):
    """MuJoCo body carrying the end-effector frame, and the frame's pose in that body."""
    import pinocchio as pin

    f = arm.model.frames[arm.frame_id]
    if f.name in body_names:
        return f.name, pin.SE3.Identity()
    for g in arm.model.frames:
        if g.parentJoint == f.parentJoint and g.name in body_names and g.type == pin.FrameType.BODY:
            return g.name, g.placement.inverse() * f.placement
    raise OutputError(f"end-effector frame '{f.name}' has no body in the MuJoCo model", field="robot.end_effector")


def build_model(inp: SimInputs) -> SimModel:
    """The arm in MuJoCo, with the bolt at the end effector and the optional slot."""
    mujoco = require_mujoco()
    a, sim, arm = inp.arrays, inp.sim, inp.arm
    urdf = Path(str(a["urdf"]))
    if not urdf.exists():
        raise OutputError(f"the robot's URDF is gone: {urdf}", file=inp.folder / "result.npz", field="urdf")
    names = [str(j) for j in a["joint_names"]]
    text = _mujoco_urdf_text(urdf, names, sim.armature)
    try:
        spec = mujoco.MjSpec.from_string(text)
    except Exception as e:
        raise OutputError(f"MuJoCo cannot read the URDF {urdf}: {e}", field="urdf") from e
    spec.option.timestep = sim.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    for j in spec.joints:
        j.armature = sim.armature
    body_names = {b.name for b in spec.bodies}
    bname, off = _ee_body_and_offset(arm, body_names)
    body = spec.body(bname)
    quat_wxyz = np.roll(np.asarray(__import__("pinocchio").Quaternion(off.rotation).coeffs()), 1)
    body.add_site(name="gcss_ee", pos=np.asarray(off.translation), quat=quat_wxyz)
    slot = sim.slot
    radius = slot.bolt_radius if slot is not None else 0.004
    mu = slot.friction if slot is not None else 0.3
    solref = [max(0.005, 2 * sim.timestep), 1.0]  # near-rigid aluminium
    body.add_geom(name="gcss_bolt", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[radius, 0, 0],
                  pos=np.asarray(off.translation), contype=1, conaffinity=1, condim=3, friction=[mu, 0.005, 0.0001],
                  solref=solref, mass=1e-4)
    slot_info = None
    if slot is not None:
        pos = np.asarray(a["position"], float)
        fr = path_frames(np.asarray(a["tangent"], float)[0])
        along, lat, nor = fr
        seglen = np.linalg.norm(np.diff(pos, axis=0), axis=1).sum()
        length = slot.length if slot.length is not None else 2.0 / 3.0 * seglen
        th = np.deg2rad(slot.angle_deg)
        s_dir = np.cos(th) * along + np.sin(th) * lat
        l_dir = -np.sin(th) * along + np.cos(th) * lat
        back = 0.02  # m: the slot begins a little behind the path start (rotation about the path start)
        center = pos[0] + s_dir * (length - back) / 2.0
        rot = np.stack([s_dir, l_dir, nor], axis=1)  # box axes as columns
        import pinocchio as pin

        q_box = np.roll(np.asarray(pin.Quaternion(rot).coeffs()), 1)
        half_gap = radius + slot.clearance + slot.wall_thickness / 2.0
        for k, sign in enumerate((1.0, -1.0)):
            spec.worldbody.add_geom(name=f"gcss_slot_{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                                    size=[(length + back) / 2.0, slot.wall_thickness / 2.0, slot.wall_height / 2.0],
                                    pos=center + sign * half_gap * l_dir, quat=q_box, contype=1, conaffinity=1,
                                    condim=3, friction=[mu, 0.005, 0.0001], solref=solref)
        slot_info = {"start": pos[0].tolist(), "direction": s_dir.tolist(), "lateral": l_dir.tolist(),
                     "length_m": float(length), "angle_deg": slot.angle_deg, "half_gap_m": float(half_gap),
                     "free_width_m": float(2 * slot.clearance + 2 * radius)}
    try:
        m = spec.compile()
    except Exception as e:
        raise OutputError(f"MuJoCo cannot compile the model of {urdf}: {e}", field="urdf") from e
    d = mujoco.MjData(m)
    try:
        jids = [m.joint(nm).id for nm in names]
    except KeyError as e:
        raise OutputError(f"joint {e} not in the MuJoCo model", field="joint_names") from None
    sm = SimModel(m, d, np.array([m.jnt_dofadr[j] for j in jids]), np.array([m.jnt_qposadr[j] for j in jids]),
                  m.site("gcss_ee").id, m.geom("gcss_bolt").id,
                  [m.geom(f"gcss_slot_{k}").id for k in range(2)] if slot is not None else [], slot_info)
    # the MuJoCo model must be the Pinocchio one
    from gcss_cli.model.kinematics import kinematics

    q = np.asarray(a["q"], float)[0]
    p_mj = ee_position(sm, q)
    p_pin = kinematics(arm, q).position
    if np.linalg.norm(p_mj - p_pin) > 1e-5:
        raise OutputError(f"MuJoCo and Pinocchio disagree on the end-effector position by "
                          f"{np.linalg.norm(p_mj - p_pin):.2e} m (model import problem)", field="urdf")
    return sm


def ee_position(sm: SimModel, q: np.ndarray) -> np.ndarray:
    import mujoco

    d = sm.data
    d.qpos[:] = 0.0
    d.qpos[sm.qadr] = q
    d.qvel[:] = 0.0
    mujoco.mj_kinematics(sm.model, d)
    return d.site_xpos[sm.site].copy()


# ----------------------------------------------------------------------------- stepping


class _Controller:
    """Joint impedance with exact gravity/Coriolis compensation and an EE force."""

    def __init__(self, sm: SimModel, kj: np.ndarray, zeta: float):
        import mujoco

        self.mj = mujoco
        self.sm, self.kj, self.zeta = sm, np.asarray(kj, float), zeta
        self.jacp = np.zeros((3, sm.model.nv))
        m, d = sm.model, sm.data
        # diagonal of the mass matrix: last entry of each row of MuJoCo's sparse lower triangle
        self.madr = (m.M_rowadr + m.M_rownnz - 1)[sm.dof] if hasattr(m, "M_rowadr") else m.dof_Madr[sm.dof]
        # views of MuJoCo's buffers, taken once: the step runs tens of thousands of times a
        # scenario, and each attribute lookup on the bindings costs as much as the arithmetic
        self._mass = getattr(d, "M" if hasattr(m, "M_rowadr") else "qM")
        self._qpos, self._qvel, self._bias, self._applied = d.qpos, d.qvel, d.qfrc_bias, d.qfrc_applied
        # an active Cartesian stiffness on the end-effector position (world, [N/m]), or None
        self.k_active: np.ndarray | None = None

    def step(self, q_ref: np.ndarray, f_ext: np.ndarray | None, p_ref: np.ndarray | None = None) -> None:
        """One step towards q_ref [rad]; with `k_active`, also the Cartesian spring and damper
        J_vᵀ (K_a (p_ref − p) − D_c ṗ) towards p_ref [m, world] (`_cartesian_damping`)."""
        mj, sm = self.mj, self.sm
        m, d = sm.model, sm.data
        mj.mj_step1(m, d)
        q = self._qpos[sm.qadr]
        qd = self._qvel[sm.dof]
        damp = 2.0 * self.zeta * np.sqrt(self.kj * self._mass[self.madr])
        tau = self._applied  # written in place: MuJoCo reads it in mj_step2
        tau[:] = self._bias
        tau[sm.dof] += self.kj * (q_ref - q) - damp * qd
        if self.k_active is not None and p_ref is not None:
            mj.mj_jacSite(m, d, self.jacp, None, sm.site)
            force = self.k_active @ (p_ref - d.site_xpos[sm.site]) - self._cartesian_damping() @ (self.jacp @ d.qvel)
            tau += self.jacp.T @ force
        if f_ext is not None:
            mj.mj_jacSite(m, d, self.jacp, None, sm.site)
            tau += self.jacp.T @ f_ext
        mj.mj_step2(m, d)

    def _cartesian_damping(self) -> np.ndarray:
        """D_c = 2ζ Σᵢ sqrt(kᵢ mᵢ) uᵢuᵢᵀ [N·s/m] over the eigenpairs (kᵢ, uᵢ) of the active
        stiffness, mᵢ = 1/(uᵢᵀ J M⁻¹ Jᵀ uᵢ) the arm's effective mass along uᵢ (after mj_step1)."""
        m, d = self.sm.model, self.sm.data
        jm = np.empty_like(self.jacp)
        self.mj.mj_solveM(m, d, jm, self.jacp)  # rows of J M⁻¹
        lam_inv = jm @ self.jacp.T
        k, u = np.linalg.eigh(self.k_active)
        mass = 1.0 / np.maximum(np.einsum("ji,jk,ki->i", u, lam_inv, u), 1e-12)
        return (u * (2.0 * self.zeta * np.sqrt(np.maximum(k, 0.0) * mass))) @ u.T

    def contact_force(self) -> np.ndarray:
        """World force of the slot on the bolt [N]."""
        mj, sm = self.mj, self.sm
        m, d = sm.model, sm.data
        f = np.zeros(3)
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            if sm.bolt not in (c.geom1, c.geom2):
                continue
            mj.mj_contactForce(m, d, i, f6)
            fw = c.frame.reshape(3, 3).T @ f6[:3]  # force of geom1 on geom2, world
            f += fw if c.geom2 == sm.bolt else -fw
        return f


def _reset(sm: SimModel, q: np.ndarray) -> None:
    import mujoco

    d = sm.data
    mujoco.mj_resetData(sm.model, d)
    d.qpos[sm.qadr] = q
    mujoco.mj_forward(sm.model, d)


@dataclass
class ScenarioResult:
    name: str
    kj: np.ndarray
    time: np.ndarray
    ee: np.ndarray
    reference: np.ndarray
    force: np.ndarray  # interaction force: contact + applied [N, world]
    contact_force: np.ndarray
    error_path: np.ndarray  # (T,3) along, lateral, normal [m]
    stopped_at: float | None
    summary: dict
    force_filtered: np.ndarray | None = None  # what the force limit is checked on [N, world]


@dataclass
class Played:
    """A controller-rate trajectory to play (controller.Samples' arrays): t (M,) [s], q (M,n)
    [rad], the fractional waypoint index (M,) and the phase (M,) (0: approach from q0)."""

    t: np.ndarray
    q: np.ndarray
    waypoint: np.ndarray
    phase: np.ndarray


def run_scenario(sm: SimModel, inp: SimInputs, name: str, q_wp: np.ndarray, kj: np.ndarray,
                 played: Played | None = None, k_active: np.ndarray | None = None) -> ScenarioResult:
    """One scenario: the joint-impedance controller tracks `played` (the controller-rate
    trajectory) or, without one, the waypoints q_wp linearly in time, with joint stiffness
    kj [N·m/rad]: constant (n,) or a schedule (N,n), one row per waypoint, interpolated
    between waypoints like the reference; with `k_active` (N,3,3) [N/m, world], an active
    Cartesian stiffness towards the path's position, interpolated the same way."""
    sim, a = inp.sim, inp.arrays
    kj = np.asarray(kj, float)
    kj_wp = kj if kj.ndim == 2 else None
    ka_wp = None if k_active is None else np.asarray(k_active, float).reshape(len(k_active), 9)
    pos = np.asarray(a["position"], float)
    tan = np.asarray(a["tangent"], float)
    if played is not None:
        # reference = the played samples; the path target at each sample's waypoint index
        t_wp, q_wp = played.t, played.q
        idx = np.arange(len(pos), dtype=float)
        pos = np.stack([np.interp(played.waypoint, idx, pos[:, j]) for j in range(3)], axis=1)
        tan = np.stack([np.interp(played.waypoint, idx, tan[:, j]) for j in range(3)], axis=1)
        approach_end = float(played.t[played.phase == 0].max()) if (played.phase == 0).any() else -1.0
        if kj_wp is not None:  # the schedule at the played samples' (fractional) waypoint
            kj_wp = np.stack([np.interp(played.waypoint, idx, kj_wp[:, j]) for j in range(kj_wp.shape[1])], axis=1)
        if ka_wp is not None:
            ka_wp = np.stack([np.interp(played.waypoint, idx, ka_wp[:, j]) for j in range(9)], axis=1)
    else:
        t_wp = trajectory_times(a, sim)
        approach_end = -1.0
    t_end = t_wp[-1]
    total = t_end + sim.hold
    dt = sim.timestep
    steps = round(total / dt)
    every = max(1, round(RECORD_DT / dt))
    ctl = _Controller(sm, kj if kj_wp is None else kj_wp[0], sim.damping_ratio)
    _reset(sm, q_wp[0])
    d = sm.data
    # everything that depends only on time, precomputed (the reference freezes on a stop)
    t_all = np.arange(steps + 1) * dt

    def at(tc: np.ndarray):
        tc = np.atleast_1d(tc)
        qr = np.stack([np.interp(tc, t_wp, q_wp[:, j]) for j in range(q_wp.shape[1])], axis=1)
        rf = np.stack([np.interp(tc, t_wp, pos[:, j]) for j in range(3)], axis=1)
        tg = np.stack([np.interp(tc, t_wp, tan[:, j]) for j in range(3)], axis=1)
        return qr, rf, path_frames(tg)

    q_ref_all, ref_all, frame_all = at(np.minimum(t_all, t_end))
    kj_all = None if kj_wp is None else np.stack(
        [np.interp(np.minimum(t_all, t_end), t_wp, kj_wp[:, j]) for j in range(kj_wp.shape[1])], axis=1)
    ka_all = None if ka_wp is None else np.stack(
        [np.interp(np.minimum(t_all, t_end), t_wp, ka_wp[:, j]) for j in range(9)], axis=1).reshape(-1, 3, 3)
    f_app_all = np.zeros((steps + 1, 3))
    for dist in sim.disturbances:
        on = (t_all >= dist.start) & ((t_all < dist.end) if dist.end is not None else True)
        fv = np.asarray(dist.force, float)
        f_app_all[on] += np.einsum("tij,i->tj", frame_all[on], fv) if dist.frame == "path" else fv
    rec_t, rec_p, rec_r, rec_f, rec_c, rec_e, rec_ff = [], [], [], [], [], [], []
    stopped_at = None
    frozen = None
    f_contact = np.zeros(3)
    peak = peak_raw = 0.0
    alpha = 1.0 if sim.force_filter <= 0 else min(1.0, dt / sim.force_filter)
    f_filt = np.zeros(3)
    has_slot = bool(sm.slot_geoms)
    has_force = bool(np.any(f_app_all))
    for k in range(steps + 1):
        t = t_all[k]
        if frozen is None:
            q_ref, ref, frame = q_ref_all[k], ref_all[k], frame_all[k]
        else:
            q_ref, ref, frame = frozen
        f_app = f_app_all[k]
        if has_slot:
            f_contact = ctl.contact_force()
        f_raw = f_contact + f_app
        f_filt = f_raw.copy() if k == 0 or alpha >= 1.0 else f_filt + alpha * (f_raw - f_filt)
        peak_raw = max(peak_raw, float(np.linalg.norm(f_raw)))
        fmag = float(np.linalg.norm(f_filt))
        peak = max(peak, fmag)
        if k % every == 0 or k == steps:
            p = d.site_xpos[sm.site].copy()
            rec_t.append(t)
            rec_p.append(p)
            rec_r.append(ref)
            rec_f.append(f_contact + f_app)
            rec_c.append(f_contact.copy())
            rec_e.append(frame @ (p - ref))
            rec_ff.append(f_filt.copy())
        if k == steps:
            break
        if sim.force_limit is not None and stopped_at is None and fmag > sim.force_limit:
            stopped_at = float(t)  # collision reflex: the reference freezes here
            qr, rf, fr = at(min(t, t_end))
            frozen = (qr[0], rf[0], fr[0])
            q_ref = frozen[0]
        if kj_all is not None and frozen is None:
            ctl.kj = kj_all[k]
        if ka_all is not None and frozen is None:
            ctl.k_active = ka_all[k]
        ctl.step(q_ref, f_app if has_force else None, ref)
        if k % 100 == 0 and not np.all(np.isfinite(d.qpos)):
            raise OutputError(f"scenario {name}: the simulation diverged at t={t:.3f} s (try a smaller simulate.timestep)",
                              field="simulate.timestep")
    time_a = np.array(rec_t)
    ee = np.array(rec_p)
    err = np.array(rec_e)
    force = np.array(rec_f)
    final = ee[-1]
    end_dist = float(np.linalg.norm(final - pos[-1]))
    moving = (time_a <= t_end + 1e-12) & (time_a > approach_end)  # on the path (not the approach from q0)
    across = np.linalg.norm(err[:, 1:], axis=1)
    summary = {
        "kj": [float(v) for v in (kj if kj.ndim == 1 else kj.mean(axis=0))],
        **({"kj_scheduled": True, "kj_min": kj.min(axis=0).tolist(), "kj_max": kj.max(axis=0).tolist()}
           if kj.ndim == 2 else {}),
        "max_along_error_m": float(np.abs(err[moving, 0]).max()),
        "rms_along_error_m": float(np.sqrt(np.mean(err[moving, 0] ** 2))),
        "max_across_error_m": float(across[moving].max()),
        "rms_across_error_m": float(np.sqrt(np.mean(across[moving] ** 2))),
        "max_lateral_error_m": float(np.abs(err[moving, 1]).max()),
        "peak_force_N": float(peak),
        "peak_force_raw_N": float(peak_raw),
        "force_filter_s": sim.force_filter,
        "mean_contact_force_N": float(np.linalg.norm(np.array(rec_c)[moving], axis=1).mean()),
        "force_limit_N": sim.force_limit,
        "force_limit_exceeded": stopped_at is not None,
        "stopped_at_s": stopped_at,
        "final_distance_to_end_m": end_dist,
        "reached_end": bool(end_dist <= sim.end_tolerance and stopped_at is None),
        "approach_s": max(approach_end, 0.0),
    }
    return ScenarioResult(name, kj, time_a, ee, np.array(rec_r), force, np.array(rec_c), err,
                          stopped_at, summary, np.array(rec_ff))


# ----------------------------------------------------------------------------- probe


@dataclass
class ProbeResult:
    force: np.ndarray  # (N,3)
    deflection_sim: np.ndarray  # (N,3)
    deflection_linear: np.ndarray  # (N,3)
    probed: np.ndarray  # (N,) bool
    rel_error: np.ndarray  # (N,) NaN where not probed
    settle_time: np.ndarray
    summary: dict


def linear_deflection(arm, q: np.ndarray, kj: np.ndarray, f: np.ndarray,
                      k_active: np.ndarray | None = None) -> np.ndarray:
    """C·F [m] with C = J_v Kj⁻¹ J_vᵀ (world-aligned linear Jacobian); with an active Cartesian
    stiffness K_a (3×3, world) [N/m], the total's: C = J_v (Kj + J_vᵀ K_a J_v)⁻¹ J_vᵀ."""
    from gcss_cli.model.kinematics import kinematics

    jv = kinematics(arm, q).jv
    if k_active is None:
        return jv @ ((jv.T @ f) / kj)
    return jv @ np.linalg.solve(np.diag(kj) + jv.T @ k_active @ jv, jv.T @ f)


def active_world(arrays, key: str = "active_k_world") -> np.ndarray | None:
    """(N,3,3) active Cartesian stiffness per waypoint [N/m, world] from result.npz
    (`active_k_world` for the optimised q, `baseline_active_k_world` for the baseline), or None."""
    k = arrays.get(key)
    return None if k is None else np.asarray(k, float)


def probe(sm: SimModel, inp: SimInputs) -> ProbeResult:
    a, pr, sim = inp.arrays, inp.sim.probe, inp.sim
    q_wp = np.asarray(a["q"], float)
    kj = scheduled_kj(a)
    n_wp = len(q_wp)
    frames = path_frames(np.asarray(a["tangent"], float))
    forces = pr.force * (frames[:, 0] + frames[:, 1])
    k_act = active_world(a)
    lin = np.array([linear_deflection(inp.arm, q_wp[i], kj[i], forces[i], None if k_act is None else k_act[i])
                    for i in range(n_wp)])
    which = np.arange(n_wp) if pr.waypoints is None or pr.waypoints >= n_wp else \
        np.unique(np.round(np.linspace(0, n_wp - 1, pr.waypoints)).astype(int))
    dsim = np.full((n_wp, 3), np.nan)
    settle = np.full(n_wp, np.nan)
    ctl = _Controller(sm, kj[0], sim.damping_ratio)
    max_steps = round(pr.max_settle / sim.timestep)
    check = 50  # steps between settle checks
    import mujoco

    flags = sm.model.opt.disableflags
    sm.model.opt.disableflags = flags | mujoco.mjtDisableBit.mjDSBL_CONTACT  # free space: no slot
    # the URDF's joint friction (MuJoCo frictionloss) holds a deflection short of C·F, which has
    # none; its damping only slows settling: both set aside for the probe, kept in the scenarios
    friction = sm.model.dof_frictionloss[sm.dof].copy()
    damping = sm.model.dof_damping[sm.dof].copy()
    sm.model.dof_frictionloss[sm.dof] = 0.0
    sm.model.dof_damping[sm.dof] = 0.0
    try:
        _probe_loop(sm, which, q_wp, forces, lin, ctl, max_steps, check, dsim, settle, sim, kj, k_act)
    finally:
        sm.model.opt.disableflags = flags
        sm.model.dof_frictionloss[sm.dof] = friction
        sm.model.dof_damping[sm.dof] = damping
    result = _probe_result(pr, forces, dsim, lin, settle, n_wp)
    result.summary["urdf_joint_friction_set_aside_Nm"] = friction.tolist()
    if k_act is not None:
        result.summary["prediction"] = "total stiffness: C = J_v (Kj + J_vᵀ K_a J_v)⁻¹ J_vᵀ (stiffness.active)"
    result.summary["urdf_joint_damping_set_aside_Nms_per_rad"] = damping.tolist()
    return result


def _probe_loop(sm, which, q_wp, forces, lin, ctl, max_steps, check, dsim, settle, sim, kj, k_act=None):
    d = sm.data
    for i in which:
        ctl.kj = kj[i]
        ctl.k_active = None if k_act is None else k_act[i]
        p0 = ee_position(sm, q_wp[i])
        _reset(sm, q_wp[i])
        prev = p0.copy()
        k = 0
        while k < max_steps:
            for _ in range(check):
                ctl.step(q_wp[i], forces[i], p0)
            k += check
            p = d.site_xpos[sm.site]
            scale = max(np.linalg.norm(lin[i]), 1e-9)
            # settled: the end effector moved less than 1e-4 of the deflection in `check` steps
            if np.abs(d.qvel).max() < 1e-4 and np.linalg.norm(p - prev) < 1e-4 * scale:
                break
            prev = p.copy()
        dsim[i] = d.site_xpos[sm.site] - p0
        settle[i] = k * sim.timestep


def _probe_result(pr, forces, dsim, lin, settle, n_wp) -> ProbeResult:
    rel = np.linalg.norm(dsim - lin, axis=1) / np.maximum(np.linalg.norm(lin, axis=1), 1e-12)
    probed = np.isfinite(rel)
    worst = int(np.nanargmax(rel))
    summary = {
        "force_per_axis_N": pr.force,
        "waypoints_probed": int(probed.sum()),
        "waypoints": n_wp,
        "max_relative_error": float(np.nanmax(rel)),
        "mean_relative_error": float(np.nanmean(rel)),
        "worst_waypoint": worst,
        "tolerance": pr.tolerance,
        "passed": bool(np.nanmax(rel) <= pr.tolerance),
        "max_settle_s": float(np.nanmax(settle)),
        "unsettled_waypoints": int(np.sum(settle[probed] >= pr.max_settle - 1e-9)),
        "unsettled_waypoint_indices": [int(i) for i in np.flatnonzero(probed & (settle >= pr.max_settle - 1e-9))],
        "mean_deflection_sim_m": float(np.nanmean(np.linalg.norm(dsim, axis=1))),
    }
    return ProbeResult(forces, dsim, lin, probed, rel, settle, summary)


# ----------------------------------------------------------------------------- run + write


@dataclass
class Simulation:
    scenarios: list[ScenarioResult]
    probe: ProbeResult | None
    report: dict


def simulate(inp: SimInputs, progress=None) -> Simulation:
    t0 = time.perf_counter()
    sm = build_model(inp)
    a = inp.arrays
    kj = np.asarray(a["kj"], float)
    lo, hi = uniform_bounds(inp)
    q_opt, q_base = np.asarray(a["q"], float), np.asarray(a["baseline_q"], float)
    kj_gcss = scheduled_kj(a)  # the schedule where the task has one, else kj on every row
    kj_gcss = kj_gcss if np.ptp(kj_gcss, axis=0).max() > 0 else kj
    setups = {"gcss": (q_opt, kj_gcss), "baseline": (q_base, kj), "compliant": (q_opt, lo), "stiff": (q_opt, hi)}
    # with stiffness.active, gcss and the baseline each play the active part their own q needs
    active = {"gcss": active_world(a), "baseline": active_world(a, "baseline_active_k_world")}
    played = played_trajectories(inp)
    results = []
    for name in inp.sim.scenarios:
        if progress:
            progress(f"scenario {name}")
        results.append(run_scenario(sm, inp, name, *setups[name],
                                    played=None if played is None else played[name == "baseline"],
                                    k_active=active.get(name)))
    t1 = time.perf_counter()
    pr = None
    if inp.sim.probe.enabled:
        if progress:
            progress("static probe")
        pr = probe(sm, inp)
    t2 = time.perf_counter()
    t_wp = trajectory_times(a, inp.sim) if played is None else played[0].t
    report = {
        "settings": inp.sim.model_dump(mode="json"),
        "reference": ("the controller-rate trajectory from the first waypoint (controller.csv without the "
                      "approach from q0; the baseline's by the same rules)"
                      if played is not None else "the waypoints, linear in time"),
        "trajectory_duration_s": float(t_wp[-1]),
        "trajectory_timed": bool(a["timed"]),
        "controller": "tau = Kj (q_ref - q) - D qdot + qfrc_bias; D_i = 2 zeta sqrt(Kj_i M_ii)" + (
            "; gcss and baseline add J_v^T (K_a (p_ref - p) - D_c J_v qdot), K_a their active stiffness, "
            "D_c = 2 zeta sum_i sqrt(k_i m_i) u_i u_i^T over its eigenpairs, m_i the effective mass along u_i"
            if active["gcss"] is not None else ""),
        "path_axes": "along = tangent, lateral = normalise(z x along), normal = along x lateral",
        "slot": sm.slot_info,
        "scenarios": {r.name: r.summary for r in results},
        "probe": pr.summary if pr else None,
        "timings_s": {"scenarios": t1 - t0, "probe": t2 - t1},
    }
    return Simulation(results, pr, report)


def verdicts(scenarios: dict) -> list[str]:
    """One line per comparison of gcss with another scenario: the along-path error (what the
    stiffness along the motion is for), the peak force the limit sees, and whether each
    reached the end; 'better' only when gcss is no worse on all three."""
    g = scenarios.get("gcss")
    if g is None:
        return []
    lines = []
    for name, o in scenarios.items():
        if name == "gcss":
            continue
        along = (g["max_along_error_m"], o["max_along_error_m"])
        force = (g["peak_force_N"], o["peak_force_N"])
        end = (g["reached_end"], o["reached_end"])
        no_worse = along[0] <= along[1] and force[0] <= force[1] and end[0] >= end[1]
        no_better = along[0] >= along[1] and force[0] >= force[1] and end[0] <= end[1]
        word = ("[green]gcss better[/]" if no_worse and not no_better else
                "[red]gcss worse[/]" if no_better and not no_worse else "alike" if no_worse else "mixed")
        lines.append(f"verdict gcss vs {name}: {word} — along-path error max {1e3 * along[0]:.2f} vs "
                     f"{1e3 * along[1]:.2f} mm, peak force {force[0]:.2f} vs {force[1]:.2f} N, end reached "
                     f"{'yes' if end[0] else 'no'} vs {'yes' if end[1] else 'no'}")
    return lines


def played_trajectories(inp: SimInputs) -> tuple[Played, Played] | None:
    """(optimised, baseline) controller-rate trajectories when the run has a controller stage:
    the optimised one as in result.npz (= controller.csv), the baseline IK's planned by the same
    settings and limits; None without a controller stage."""
    a, c = inp.arrays, inp.task.controller
    if c is None or "controller_t" not in a:
        return None
    from gcss_cli.control.controller import ControllerSettings, plan

    opt = Played(np.asarray(a["controller_t"], float), np.asarray(a["controller_q"], float),
                 np.asarray(a["controller_waypoint"], float), np.asarray(a["controller_phase"], int))
    settings = ControllerSettings(rate_hz=c.rate_hz, velocity_limit=np.asarray(a["controller_velocity_limit"], float),
                                  acceleration_limit=np.asarray(a["controller_acceleration_limit"], float),
                                  jerk_limit=np.asarray(a["controller_jerk_limit"], float),
                                  approach=False, rest_to_rest=c.rest_to_rest)
    b = plan(np.asarray(a["t"], float), np.asarray(a["baseline_q"], float), bool(a["timed"]), inp.arm.q0, settings)
    return _path_only(opt), Played(b.t, b.q, b.waypoint, b.phase)


def _path_only(p: Played) -> Played:
    """The played trajectory from its first path sample on, times from 0 there: the approach
    from q0 is not simulated (it would cross the slot's walls to reach the path's start); the
    arm starts at rest at the first waypoint, as the approach leaves it."""
    on = np.flatnonzero(p.phase != 0)
    k = int(on[0]) if on.size else 0
    return Played(p.t[k:] - p.t[k], p.q[k:], p.waypoint[k:], p.phase[k:])


def _atomic(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        host.follow_umask(Path(tmp), folder=False)  # mkstemp's 0600 would make the file private once renamed
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def simulation_arrays(s: Simulation) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {"scenarios": np.array([r.name for r in s.scenarios])}
    for r in s.scenarios:
        p = r.name
        out.update({f"{p}_time": r.time, f"{p}_ee_position": r.ee, f"{p}_reference": r.reference,
                    f"{p}_force": r.force, f"{p}_contact_force": r.contact_force, f"{p}_error_path": r.error_path,
                    f"{p}_kj": r.kj})
        if r.force_filtered is not None:
            out[f"{p}_force_filtered"] = r.force_filtered
    if s.probe is not None:
        out.update({"probe_force": s.probe.force, "probe_deflection_sim": s.probe.deflection_sim,
                    "probe_deflection_linear": s.probe.deflection_linear, "probe_probed": s.probe.probed,
                    "probe_relative_error": s.probe.rel_error, "probe_settle_time": s.probe.settle_time})
    return out


def write_outputs(s: Simulation, folder: Path, plots: bool = True, recording: bool = True) -> list[Path]:
    folder = Path(folder)
    written = []
    arrays = simulation_arrays(s)
    _atomic(folder / "simulation.npz", lambda p: np.savez(p, **arrays))
    written.append(folder / "simulation.npz")
    if plots:
        written += write_plots(s, folder / "plots")
    if recording:
        written.append(write_recording(s, folder / "simulation.rrd"))
    _atomic(folder / "simulation.json",
            lambda p: p.write_text(json.dumps(s.report, indent=2) + "\n", encoding="utf-8"))
    written.append(folder / "simulation.json")
    return written


def write_plots(s: Simulation, plot_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for r in s.scenarios:
        ax[0].plot(r.time, 1e3 * r.error_path[:, 0], label=r.name)
        ax[1].plot(r.time, 1e3 * r.error_path[:, 1], label=r.name)
        line, = ax[2].plot(r.time, np.linalg.norm(r.force_filtered if r.force_filtered is not None else r.force,
                                                  axis=1), label=r.name)
        ax[2].plot(r.time, np.linalg.norm(r.force, axis=1), color=line.get_color(), lw=0.5, alpha=0.35)
    lim = s.report["settings"].get("force_limit")
    if lim:
        ax[2].axhline(lim, color="k", ls="--", lw=0.8, label="force limit (on the low-passed force)")
    ax[0].set_ylabel("along-path error [mm]")
    ax[1].set_ylabel("lateral error [mm]")
    filt = s.report["settings"].get("force_filter", 0)
    ax[2].set_ylabel(f"|interaction force| [N]\n{1e3 * filt:g} ms low-pass (thin: raw)" if filt else
                     "|interaction force| [N]")
    ax[2].set_xlabel("time [s]")
    ax[0].legend(fontsize=8)
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    _atomic(plot_dir / "simulation_tracking.png", lambda p: fig.savefig(p, format="png", dpi=110))
    plt.close(fig)
    out.append(plot_dir / "simulation_tracking.png")

    fig, ax = plt.subplots(figsize=(6, 6))
    r0 = s.scenarios[0]
    ax.plot(r0.reference[:, 0], r0.reference[:, 1], "k--", lw=1, label="reference")
    for r in s.scenarios:
        ax.plot(r.ee[:, 0], r.ee[:, 1], label=r.name)
    slot = s.report.get("slot")
    if slot:
        st, dr, la = (np.array(slot[k]) for k in ("start", "direction", "lateral"))
        for sign in (1, -1):
            a0 = st - 0.02 * dr + sign * (slot["free_width_m"] / 2) * la
            a1 = st + slot["length_m"] * dr + sign * (slot["free_width_m"] / 2) * la
            ax.plot([a0[0], a1[0]], [a0[1], a1[1]], color="0.4", lw=3, alpha=0.6)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    ax.set_title("end-effector path (top view)")
    fig.tight_layout()
    _atomic(plot_dir / "simulation_path.png", lambda p: fig.savefig(p, format="png", dpi=110))
    plt.close(fig)
    out.append(plot_dir / "simulation_path.png")

    if s.probe is not None:
        pr = s.probe
        k = np.arange(len(pr.force))
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        ax[0].plot(k, 1e3 * np.linalg.norm(pr.deflection_linear, axis=1), label="linear C·F")
        ax[0].plot(k[pr.probed], 1e3 * np.linalg.norm(pr.deflection_sim[pr.probed], axis=1), "o", ms=3,
                   label="MuJoCo")
        ax[0].set_ylabel("|deflection| [mm]")
        ax[0].legend(fontsize=8)
        ax[1].plot(k[pr.probed], 100 * pr.rel_error[pr.probed], "o-", ms=3)
        ax[1].axhline(100 * pr.summary["tolerance"], color="r", ls="--", lw=0.8)
        ax[1].set_ylabel("|d_sim − C·F| / |C·F| [%]")
        ax[1].set_xlabel("waypoint")
        fig.tight_layout()
        _atomic(plot_dir / "simulation_probe.png", lambda p: fig.savefig(p, format="png", dpi=110))
        plt.close(fig)
        out.append(plot_dir / "simulation_probe.png")
    return out


def write_recording(s: Simulation, path: Path) -> Path:
    """A separate Rerun file (appending to recording.rrd is not supported by rerun's writer):
    timeline `sim_time`; open both files in one viewer to see them together."""
    import rerun as rr

    def write(tmp: Path):
        rec = rr.RecordingStream("gcss")
        rec.save(str(tmp))
        try:
            for r in s.scenarios:
                idx = [rr.TimeColumn("sim_time", duration=r.time)]
                rec.send_columns(f"sim/{r.name}/force_N", indexes=idx,
                                 columns=rr.Scalars.columns(scalars=np.linalg.norm(r.force, axis=1)))
                for c, nm in enumerate(("along", "lateral")):
                    rec.send_columns(f"sim/{r.name}/error_mm/{nm}", indexes=idx,
                                     columns=rr.Scalars.columns(scalars=1e3 * r.error_path[:, c]))
                rec.log(f"sim/{r.name}/ee_path", rr.LineStrips3D([r.ee]), static=True)
                step = max(1, len(r.time) // 200)
                for i in range(0, len(r.time), step):
                    rec.set_time("sim_time", duration=float(r.time[i]))
                    rec.log(f"sim/{r.name}/ee", rr.Points3D([r.ee[i]], radii=0.004))
            s0 = s.scenarios[0]
            rec.log("sim/reference", rr.LineStrips3D([s0.reference]), static=True)
        finally:
            rec.disconnect()

    _atomic(path, write)
    return path
