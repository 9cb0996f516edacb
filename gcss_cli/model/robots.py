"""Load an arm as a Pinocchio model with its gripper locked.

Joint values in gcss are *angles* (one per actuated joint, rad or m), also for
continuous joints whose Pinocchio configuration is (cos, sin); `Arm.to_pin(q)` maps.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TypedDict

import numpy as np
import pinocchio as pin

from gcss_cli.errors import Problem, RobotError, did_you_mean


class ArmDefaults(TypedDict, total=False):
    """gcss's defaults for an example-robot-data arm (`KNOWN_ARMS`).

    Attributes:
        end_effector: the end-effector frame.
        locked_joints: the gripper joints held fixed.
        q0: a non-singular start configuration, actuated joints only [rad].
    """

    end_effector: str
    locked_joints: list[str]
    q0: list[float]


# Defaults per example-robot-data arm: end-effector frame, locked gripper joints and a
# non-singular start configuration q0 (rad, actuated joints only).
KNOWN_ARMS: dict[str, ArmDefaults] = {
    "panda": {
        "end_effector": "panda_hand_tcp",
        "locked_joints": ["panda_finger_joint1", "panda_finger_joint2"],
        "q0": [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],  # SRDF "default"
    },
    "ur5": {"end_effector": "tool0", "locked_joints": [], "q0": [0.0, -1.2, 1.6, -1.97, -1.57, 0.0]},
    "ur10": {"end_effector": "tool0", "locked_joints": [], "q0": [0.0, -1.2, 1.6, -1.97, -1.57, 0.0]},
    "xarm7": {"end_effector": "link_eef", "locked_joints": [], "q0": [0.0, -0.3, 0.0, 0.9, 0.0, 1.2, 0.0]},
    "talos_arm": {
        "end_effector": "gripper_left_base_link",
        "locked_joints": ["gripper_left_joint"],
        "q0": [0.4, 0.3, -0.5, -1.2, 0.0, 0.0],
    },
    "z1": {"end_effector": "gripperStator", "locked_joints": ["jointGripper"], "q0": [0.0, 1.2, -1.0, -0.2, 0.0, 0.0]},
    "kinova": {"end_effector": "j2s6s200_end_effector", "locked_joints": [], "q0": [0.0, 3.6, 1.5, 0.5, 2.5, 0.0]},
}


def _no_joints() -> tuple[np.ndarray, np.ndarray]:
    """Empty (angle index, pin q index) arrays: no joint of that kind."""
    return np.zeros(0, dtype=int), np.zeros(0, dtype=int)


@dataclass
class Arm:
    """A fixed-base arm reduced to its `n` actuated 1-DoF joints."""

    model: pin.Model
    data: pin.Data
    name: str
    urdf_path: Path
    frame_id: int
    frame_name: str
    joint_names: list[str]
    lower: np.ndarray  # rad; -inf for continuous joints
    upper: np.ndarray
    velocity_limit: np.ndarray  # rad/s
    q0: np.ndarray
    locked_joints: list[str] = field(default_factory=list)  # joints of the URDF held fixed
    # the full URDF model's configuration the locked joints are held at (None: neutral)
    reference: np.ndarray | None = None
    srdf_path: Path | None = None  # example-robot-data's SRDF of the arm, when it ships one
    # plain joints: (angle index, pin q index); continuous joints: (angle index, pin q index of the cos)
    _plain: tuple[np.ndarray, np.ndarray] = field(repr=False, default_factory=_no_joints)
    _circle: tuple[np.ndarray, np.ndarray] = field(repr=False, default_factory=_no_joints)
    # the URDF's joint limits where `lower`, `upper` are narrowed (`within`); None: they are the URDF's
    hard_limits: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def urdf_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """The URDF's joint limits (n,) each [rad], whatever `within` narrowed."""
        return self.hard_limits if self.hard_limits is not None else (self.lower, self.upper)

    def within(self, margin: np.ndarray) -> Arm:
        """A copy whose joint limits are narrowed by margin (n,) [rad] on each side, at most to
        the middle of their range; `urdf_limits` keeps the URDF's.
        """
        lo, hi = self.urdf_limits
        room = np.where(np.isfinite(hi - lo), 0.5 * (hi - lo), np.inf)
        m = np.minimum(np.asarray(margin, float), 0.999 * room)
        return replace(self, lower=lo + m, upper=hi - m, hard_limits=(lo, hi))

    @property
    def n(self) -> int:
        """Number of actuated joints."""
        return len(self.joint_names)

    @property
    def sampling_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite joint limits to sample within (n,) each [rad]: a continuous joint's ±∞ as ±π."""
        return (np.where(np.isfinite(self.lower), self.lower, -np.pi),
                np.where(np.isfinite(self.upper), self.upper, np.pi))

    def to_pin(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (n,) → Pinocchio configuration (nq,)."""
        out = np.empty(self.model.nq)
        ia, iq = self._plain
        out[iq] = q[ia]
        ca, cq = self._circle
        out[cq] = np.cos(q[ca])
        out[cq + 1] = np.sin(q[ca])
        return out

    def from_pin(self, qp: np.ndarray) -> np.ndarray:
        """Pinocchio configuration (nq,) → joint angles (n,)."""
        out = np.empty(self.n)
        ia, iq = self._plain
        out[ia] = qp[iq]
        ca, cq = self._circle
        out[ca] = np.arctan2(qp[cq + 1], qp[cq])
        return out


def _erd_names() -> list[str]:
    import example_robot_data as erd

    return sorted(erd.ROBOTS) if hasattr(erd, "ROBOTS") else sorted(KNOWN_ARMS)


def _load_full_model(name: str | None,
                     urdf: Path | None) -> tuple[pin.Model, Path, str, np.ndarray | None, Path | None]:
    if urdf is not None:
        if not urdf.exists():
            raise RobotError(f"URDF file not found: {urdf}", field="robot.urdf")
        try:
            model = pin.buildModelFromUrdf(str(urdf))
        except Exception as e:  # Pinocchio raises plain RuntimeError/ValueError
            raise RobotError(f"cannot parse URDF {urdf}: {e}", field="robot.urdf") from e
        return model, urdf, model.name or urdf.stem, None, None
    from os.path import join

    import example_robot_data as erd
    from example_robot_data.robots_loader import ROBOTS, getModelPath

    names = _erd_names()
    if name is None:
        raise RobotError("give robot.name (an example-robot-data arm) or robot.urdf", field="robot.name")
    if name not in names:
        raise RobotError(
            f"unknown robot '{name}'{did_you_mean(name, names)}; the arms of example-robot-data: "
            f"{', '.join(a.name for a in arms())} (`gcss robots` lists their joints), or give robot.urdf",
            field="robot.name",
        )
    loader = ROBOTS[name]
    if not loader.urdf_filename or loader.free_flyer:
        raise RobotError(
            f"'{name}' is not a fixed-base URDF arm in example-robot-data; give its URDF with robot.urdf",
            field="robot.name",
        )
    # Only the kinematic model: building it from the URDF skips the meshes erd.load reads.
    rel = join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    root = loader.model_path or getModelPath(rel)
    urdf_path = Path(join(root, rel)).resolve()
    try:
        model = pin.buildModelFromUrdf(str(urdf_path))
    except Exception as e:
        raise RobotError(f"example-robot-data cannot load '{name}': {e}", field="robot.name") from e
    ref = None
    srdf_path = None
    if loader.srdf_filename:
        srdf = join(root, loader.path, loader.srdf_subpath, loader.srdf_filename)
        srdf_path = Path(srdf) if Path(srdf).is_file() else None
        try:
            pin.loadReferenceConfigurations(model, srdf, False)
            configs = {e.key(): np.array(e.data(), dtype=float) for e in model.referenceConfigurations}
            ref = configs.get(loader.ref_posture, next(iter(configs.values()), None))
        except Exception:  # noqa: BLE001 - any broken SRDF only costs the default posture
            ref = None
    del erd
    return model, urdf_path, name, ref, srdf_path


def _frame_id(model: pin.Model, name: str) -> int:
    """Frame index by name; a link name shared with its fixed joint picks the link."""
    ids = [i for i, f in enumerate(model.frames) if f.name == name]
    bodies = [i for i in ids if model.frames[i].type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)]
    return (bodies or ids)[0]


# Arms loaded in this process by robot spec, once `cache_arms()` turned the cache on (a
# placement study's worker solves many tasks for one robot); None: every call loads afresh.
_arm_cache: dict[tuple[object, ...], Arm] | None = None


@dataclass(frozen=True)
class ArmInfo:
    """One arm of example-robot-data as gcss loads it by name (`arms`)."""

    name: str
    joint_names: tuple[str, ...]
    end_effector: str
    velocity_limit: tuple[float, ...]  # rad/s, the URDF's


# a robot is listed as an arm when all its actuated joints lie on one chain to the end
# effector and they are at least this many (a full pose needs six)
ARM_MIN_JOINTS = 6


@functools.cache
def arms() -> tuple[ArmInfo, ...]:
    """The fixed-base example-robot-data robots that load as a serial arm of at least
    ARM_MIN_JOINTS joints with gcss's defaults (hands, humanoids, mobile bases left out),
    by name.
    """
    from example_robot_data.robots_loader import ROBOTS

    out = []
    for name in sorted(ROBOTS):
        loader = ROBOTS[name]
        if not loader.urdf_filename or loader.free_flyer:
            continue
        try:
            arm = _build_arm(name, None, None, None)
        except Exception:  # noqa: BLE001, S112 - a robot that does not load is not an arm gcss can use
            continue
        chain = arm.model.supports[arm.model.frames[arm.frame_id].parentJoint]
        if arm.n >= ARM_MIN_JOINTS and len(chain) - 1 == arm.n:
            out.append(ArmInfo(name, tuple(arm.joint_names), arm.frame_name,
                               tuple(float(v) for v in arm.velocity_limit)))
    return tuple(out)


def cache_arms() -> None:
    """Keep each arm `load_arm` loads in this process from now on, keyed by its robot spec
    (name, URDF path and modification time, end effector, locked joints). The Pinocchio
    model and data are shared between the arms it returns, so one process must not use
    two of them at once (one thread per process).
    """
    global _arm_cache
    if _arm_cache is None:
        _arm_cache = {}


def load_arm(
    name: str | None = None,
    urdf: Path | None = None,
    end_effector: str | None = None,
    locked_joints: list[str] | None = None,
    q0: list[float] | None = None,
    problems: list[Problem] | None = None,
) -> Arm:
    """Load, lock the gripper joints and check the end-effector frame and q0.

    Args:
        name: an example-robot-data robot (used when `urdf` is None).
        urdf: a URDF file.
        end_effector: the end-effector frame; None: the arm's default (`KNOWN_ARMS`), else
            the model's last frame.
        locked_joints: joints held fixed; None: the arm's default (its gripper).
        q0: the start configuration [rad]; None: the arm's default.
        problems: with a list, a bad q0 is appended to it (and the default q0 kept) instead
            of raised, so the caller can report it together with its own findings.

    Returns:
        The arm (a copy of the cached one when `cache_arms` is on).

    Raises:
        RobotError: naming the field when the robot, a joint or the frame is unknown, the arm
            is not a fixed-base chain of 1-DoF joints, or q0 is bad (without `problems`).
    """
    key: tuple[object, ...] | None = None
    if _arm_cache is not None:
        stamp = urdf.stat().st_mtime_ns if urdf is not None and urdf.is_file() else None
        key = (name, str(urdf), stamp, end_effector, None if locked_joints is None else tuple(locked_joints))
    cached = _arm_cache.get(key) if _arm_cache is not None and key is not None else None
    if cached is not None:
        arm = replace(cached)
    else:
        arm = _build_arm(name, urdf, end_effector, locked_joints)
        if _arm_cache is not None and key is not None:
            _arm_cache[key] = replace(arm)
    arm.q0 = arm.q0.copy()
    if q0 is not None:
        found = q0_problems(arm, q0)
        if found:
            if problems is None:
                raise RobotError(found)
            problems.extend(found)
        else:
            arm.q0 = np.asarray(q0, dtype=float)
    return arm


def _build_arm(name: str | None, urdf: Path | None, end_effector: str | None,
               locked_joints: list[str] | None) -> Arm:
    """The arm with its default q0 (see `load_arm`)."""
    model, urdf_path, label, ref, srdf_path = _load_full_model(name, urdf)
    defaults = KNOWN_ARMS.get(name or "", {})
    joint_names_all = [model.names[i] for i in range(1, model.njoints)]
    if model.njoints > 1 and model.joints[1].shortname() == "JointModelFreeFlyer":
        raise RobotError(
            f"'{label}' has a floating base; gcss needs a fixed-base arm (build it from its URDF with robot.urdf)",
            field="robot.name",
        )
    locked = locked_joints if locked_joints is not None else defaults.get("locked_joints", [])
    for j in locked:
        if j not in joint_names_all:
            raise RobotError(
                f"unknown joint '{j}'{did_you_mean(j, joint_names_all)}; joints: {', '.join(joint_names_all)}",
                field="robot.locked_joints",
            )
    model_nq = model.nq
    q_ref = ref if ref is not None and len(ref) == model.nq else pin.neutral(model)
    if locked:
        model = pin.buildReducedModel(model, [model.getJointId(j) for j in locked], q_ref)
    joint_names = [model.names[i] for i in range(1, model.njoints)]
    plain_a: list[int] = []
    plain_q: list[int] = []
    circ_a: list[int] = []
    circ_q: list[int] = []
    for k, jid in enumerate(range(1, model.njoints)):
        j = model.joints[jid]
        if j.nv != 1 or j.nq not in (1, 2):
            raise RobotError(
                f"joint '{joint_names[k]}' ({j.shortname()}) is not a 1-DoF joint; lock it with robot.locked_joints",
                field="robot.locked_joints",
            )
        if j.idx_v != k:
            raise RobotError("joint velocity indices are not in chain order", field="robot")
        (plain_a if j.nq == 1 else circ_a).append(k)
        (plain_q if j.nq == 1 else circ_q).append(j.idx_q)
    n = len(joint_names)
    if n < 2:
        raise RobotError(f"'{label}' has {n} actuated joint(s); need at least 2", field="robot")
    frame = end_effector or defaults.get("end_effector") or model.frames[len(model.frames) - 1].name
    frames = list(dict.fromkeys(f.name for f in model.frames))
    if frame not in frames:
        raise RobotError(
            f"unknown frame '{frame}'{did_you_mean(frame, frames)}; frames of '{label}': {', '.join(frames[1:])}",
            field="robot.end_effector",
        )
    lower = np.full(n, -np.inf)
    upper = np.full(n, np.inf)
    for k, (a, iq) in enumerate(zip(plain_a, plain_q)):
        lower[a], upper[a] = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
    bad = ~(np.isfinite(lower) & np.isfinite(upper)) | (lower >= upper) | (np.abs(lower) > 1e6)
    lower[bad], upper[bad] = -np.inf, np.inf
    vel = np.asarray(model.velocityLimit, dtype=float).copy()
    vel[~np.isfinite(vel) | (vel <= 0)] = np.inf
    arm = Arm(
        model=model,
        data=model.createData(),
        name=label,
        urdf_path=urdf_path,
        frame_id=_frame_id(model, frame),
        frame_name=frame,
        joint_names=joint_names,
        lower=lower,
        upper=upper,
        velocity_limit=vel,
        q0=np.zeros(n),
        locked_joints=list(locked),
        reference=None if ref is None or len(ref) != model_nq else np.asarray(ref, dtype=float),
        srdf_path=srdf_path,
        _plain=(np.array(plain_a, dtype=int), np.array(plain_q, dtype=int)),
        _circle=(np.array(circ_a, dtype=int), np.array(circ_q, dtype=int)),
    )
    default: Sequence[float] | np.ndarray | None = defaults.get("q0")
    if default is None or len(default) != n:
        qn = ref if ref is not None and len(ref) == model.nq else pin.neutral(model)
        default = arm.from_pin(qn) if len(qn) == model.nq else np.zeros(n)
    arm.q0 = np.clip(np.asarray(default, dtype=float), lower, upper)
    return arm


# q0 values outside their limits by more than this factor, which lie within them read as degrees, get "degrees?":
# a joint angle in degrees is 57× its value in radians, while a typo in radians (−10 for −1.0) is a few times
# the limit, and is named joint by joint
DEGREES_FAR = 5.0


def q0_problems(arm: Arm, q0: Sequence[float] | np.ndarray) -> list[Problem]:
    """A start configuration's length, finiteness and joint limits, checked against the arm.

    Args:
        arm: the arm.
        q0: the start configuration [rad].

    Returns:
        One `Problem` per bad value, naming `robot.q0[k]`; one for all when read as degrees
        every value would lie within the limits; [] when q0 is good.
    """
    q0 = np.asarray(q0, dtype=float)
    if q0.shape != (arm.n,):
        return [Problem(f"has {q0.size} values; '{arm.name}' has {arm.n} actuated joints "
                        f"({', '.join(arm.joint_names)})", field="robot.q0")]
    out = []
    outside = []
    for k in range(arm.n):
        if not np.isfinite(q0[k]):
            out.append(Problem(f"{arm.joint_names[k]}: must be finite, found {q0[k]}", field=f"robot.q0[{k}]"))
        elif not _within(arm, q0)[k]:
            outside.append(k)
            out.append(Problem(f"{arm.joint_names[k]}={q0[k]:.4g} rad is outside the joint limits "
                               f"[{arm.lower[k]:.4g}, {arm.upper[k]:.4g}]", field=f"robot.q0[{k}]"))
    far = all(abs(q0[k]) > DEGREES_FAR * max(abs(arm.lower[k]), abs(arm.upper[k])) for k in outside)
    if outside and far and len(out) == len(outside) and _within(arm, np.deg2rad(q0)).all():
        # read as degrees, every value lies within the limits: one problem, not one per joint
        shown = ", ".join(arm.joint_names[k] for k in outside)
        return [Problem(f"degrees? {len(outside)} of {arm.n} values are outside the joint limits [rad] "
                        f"({shown}); q0 × π/180 = [{', '.join(f'{v:.4g}' for v in np.deg2rad(q0))}] lies within "
                        "them: q0 is in radians", field="robot.q0")]
    return out


def _within(arm: Arm, q: np.ndarray) -> np.ndarray:
    """(n,) whether each joint of q [rad] lies within the arm's limits (1e-9 slack for round-off)."""
    return (arm.lower - 1e-9 <= q) & (q <= arm.upper + 1e-9)
