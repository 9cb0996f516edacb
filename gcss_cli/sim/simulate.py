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

Modules: `inputs` (what is read from DIR), `mjcf` (the model), `control` (the controller),
`scenario`, `probe`, `results` (their dataclasses) and `write` (the files); this one runs
them in order and re-exports their public names.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from gcss_cli.sim.inputs import (
    DEFAULT_UNIFORM,
    SimInputs,
    active_world,
    load_inputs,
    path_frames,
    scheduled_kj,
    trajectory_times,
    uniform_bounds,
)
from gcss_cli.sim.mjcf import SimModel, SimulatorMissing, build_model, ee_position, require_mujoco
from gcss_cli.sim.probe import linear_deflection, probe
from gcss_cli.sim.results import Played, ProbeResult, ScenarioResult, Simulation
from gcss_cli.sim.scenario import RECORD_DT, run_scenario
from gcss_cli.sim.write import simulation_arrays, write_outputs, write_plots, write_recording

__all__ = ["DEFAULT_UNIFORM", "RECORD_DT", "Played", "ProbeResult", "ScenarioResult", "SimInputs", "SimModel",
           "Simulation", "SimulatorMissing", "active_world", "build_model", "ee_position", "linear_deflection",
           "load_inputs", "path_frames", "played_trajectories", "probe", "require_mujoco", "run_scenario",
           "scheduled_kj", "simulate", "simulation_arrays", "trajectory_times", "uniform_bounds", "verdicts",
           "write_outputs", "write_plots", "write_recording"]


def simulate(inp: SimInputs, progress: Callable[[str], None] | None = None) -> Simulation:
    """Every scenario of `simulate.scenarios`, then the probe; simulation.json's report."""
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
    results: list[ScenarioResult] = []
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


def verdicts(scenarios: dict[str, dict[str, Any]]) -> list[str]:
    """One line per comparison of gcss with another scenario: the along-path error (what the
    stiffness along the motion is for), the peak force the limit sees, and whether each
    reached the end; 'better' only when gcss is no worse on all three.
    """
    g = scenarios.get("gcss")
    if g is None:
        return []
    lines: list[str] = []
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
    settings and limits; None without a controller stage.
    """
    a, c = inp.arrays, inp.task.controller
    if c is None or "controller_t" not in a:
        return None
    from gcss_cli.control.limits import ControllerSettings
    from gcss_cli.control.planning import plan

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
    arm starts at rest at the first waypoint, as the approach leaves it.
    """
    on = np.flatnonzero(p.phase != 0)
    k = int(on[0]) if on.size else 0
    return Played(p.t[k:] - p.t[k], p.q[k:], p.waypoint[k:], p.phase[k:])
