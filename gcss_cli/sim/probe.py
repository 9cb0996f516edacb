"""The static probe: the end effector pushed at each waypoint, its settled deflection in MuJoCo
against the linear prediction C·F.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gcss_cli.sim.control import Controller
from gcss_cli.sim.inputs import SimInputs, active_world, path_frames, scheduled_kj
from gcss_cli.sim.mjcf import SimModel, ee_position, reset
from gcss_cli.sim.results import ProbeResult
from gcss_cli.task.simulate import Probe, Simulate

if TYPE_CHECKING:
    from gcss_cli.model.robots import Arm

SETTLE_CHECK_STEPS = 50  # steps between settle checks


def linear_deflection(arm: Arm, q: np.ndarray, kj: np.ndarray, f: np.ndarray,
                      k_active: np.ndarray | None = None) -> np.ndarray:
    """C·F [m] with C = J_v Kj⁻¹ J_vᵀ (world-aligned linear Jacobian); with an active Cartesian
    stiffness K_a (3×3, world) [N/m], the total's: C = J_v (Kj + J_vᵀ K_a J_v)⁻¹ J_vᵀ.
    """
    from gcss_cli.model.kinematics import kinematics

    jv = kinematics(arm, q).jv
    if k_active is None:
        return np.asarray(jv @ ((jv.T @ f) / kj))
    return np.asarray(jv @ np.linalg.solve(np.diag(kj) + jv.T @ k_active @ jv, jv.T @ f))


def probe(sm: SimModel, inp: SimInputs) -> ProbeResult:
    """The static probe at `simulate.probe.waypoints` waypoints, in free space (no slot) with the
    URDF's joint friction and damping set aside, against C·F (`linear_deflection`).
    """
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
    ctl = Controller(sm, kj[0], sim.damping_ratio)
    max_steps = round(pr.max_settle / sim.timestep)
    check = SETTLE_CHECK_STEPS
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


def _probe_loop(sm: SimModel, which: np.ndarray, q_wp: np.ndarray, forces: np.ndarray, lin: np.ndarray,
                ctl: Controller, max_steps: int, check: int, dsim: np.ndarray, settle: np.ndarray, sim: Simulate,
                kj: np.ndarray, k_act: np.ndarray | None = None) -> None:
    """Push and settle at each waypoint of `which`; the deflection into dsim [m], the time into settle [s]."""
    d = sm.data
    for i in which:
        ctl.kj = kj[i]
        ctl.k_active = None if k_act is None else k_act[i]
        p0 = ee_position(sm, q_wp[i])
        reset(sm, q_wp[i])
        prev = p0.copy()
        k = 0
        while k < max_steps:
            for _ in range(check):
                ctl.step(q_wp[i], forces[i], p0)
            k += check
            p = d.site_xpos[sm.site]
            scale = max(float(np.linalg.norm(lin[i])), 1e-9)
            # settled: the end effector moved less than 1e-4 of the deflection in `check` steps
            if np.abs(d.qvel).max() < 1e-4 and np.linalg.norm(p - prev) < 1e-4 * scale:
                break
            prev = p.copy()
        dsim[i] = d.site_xpos[sm.site] - p0
        settle[i] = k * sim.timestep


def _probe_result(pr: Probe, forces: np.ndarray, dsim: np.ndarray, lin: np.ndarray, settle: np.ndarray,
                  n_wp: int) -> ProbeResult:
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
