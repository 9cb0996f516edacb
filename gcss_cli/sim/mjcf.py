"""The arm in MuJoCo: the URDF rewritten for MuJoCo, the bolt at the end effector, the
optional rigid slot, and the check that MuJoCo's end effector is Pinocchio's.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from gcss_cli.errors import GcssError, OutputError
from gcss_cli.sim.inputs import SimInputs, path_frames

if TYPE_CHECKING:
    from gcss_cli.model.robots import Arm


class SimulatorMissing(GcssError):
    """mujoco is not installed."""


def require_mujoco() -> ModuleType:
    """The `mujoco` module; `SimulatorMissing` (exit 2, with the install command) without it."""
    try:
        import mujoco
    except ImportError as e:
        raise SimulatorMissing(f"the simulator needs MuJoCo, which is not installed ({e}); "
                               "install it with: pip install gcss[sim]") from None
    return mujoco  # type: ignore[no-any-return]  # mujoco's stubs give no module type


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
    """The compiled MuJoCo model and data, with the indices gcss reads and writes."""

    model: Any  # mujoco.MjModel
    data: Any  # mujoco.MjData
    dof: np.ndarray  # MuJoCo dof index of each gcss joint
    qadr: np.ndarray  # MuJoCo qpos index of each gcss joint
    site: int  # end-effector site
    bolt: int  # bolt geom
    slot_geoms: list[int] = field(default_factory=list)
    slot_info: dict[str, Any] | None = None


def _ee_body_and_offset(arm: Arm, body_names: set[str]) -> tuple[str, Any]:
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
    """MuJoCo's end-effector position [m, world] at joint angles q [rad], velocities zero."""
    import mujoco

    d = sm.data
    d.qpos[:] = 0.0
    d.qpos[sm.qadr] = q
    d.qvel[:] = 0.0
    mujoco.mj_kinematics(sm.model, d)
    return np.array(d.site_xpos[sm.site])


def reset(sm: SimModel, q: np.ndarray) -> None:
    """MuJoCo's data reset, at rest at joint angles q [rad]."""
    import mujoco

    d = sm.data
    mujoco.mj_resetData(sm.model, d)
    d.qpos[sm.qadr] = q
    mujoco.mj_forward(sm.model, d)
