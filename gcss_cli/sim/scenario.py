"""One scenario: the controller tracks the trajectory in MuJoCo, with the task's disturbances,
the optional slot and force limit; what it records and its summary.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcss_cli.errors import OutputError
from gcss_cli.sim.control import Controller
from gcss_cli.sim.inputs import SimInputs, path_frames, trajectory_times
from gcss_cli.sim.mjcf import SimModel, reset
from gcss_cli.sim.results import Played, ScenarioResult
from gcss_cli.task.simulate import Simulate

RECORD_DT = 0.01  # s between stored samples


@dataclass
class _Reference:
    """What the scenario tracks, against time: samples at t_wp (M,) [s] of the joint angles
    q_wp (M,n) [rad], the path's position and tangent (M,3), the stiffness schedule (M,n) and the
    active stiffness (M,9) where the scenario has them; approach_end [s] (−1 without an approach).
    """

    t_wp: np.ndarray
    q_wp: np.ndarray
    pos: np.ndarray
    tan: np.ndarray
    kj_wp: np.ndarray | None
    ka_wp: np.ndarray | None
    approach_end: float

    def at(self, tc: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_ref, position, path axes) interpolated linearly at the times tc [s]."""
        tc = np.atleast_1d(tc)
        qr = np.stack([np.interp(tc, self.t_wp, self.q_wp[:, j]) for j in range(self.q_wp.shape[1])], axis=1)
        rf = np.stack([np.interp(tc, self.t_wp, self.pos[:, j]) for j in range(3)], axis=1)
        tg = np.stack([np.interp(tc, self.t_wp, self.tan[:, j]) for j in range(3)], axis=1)
        return qr, rf, path_frames(tg)


def _reference(inp: SimInputs, q_wp: np.ndarray, kj: np.ndarray, played: Played | None,
               k_active: np.ndarray | None) -> _Reference:
    """The waypoints linear in time, or the played samples with the path target (and schedules)
    at each sample's fractional waypoint index.
    """
    a = inp.arrays
    kj_wp = kj if kj.ndim == 2 else None
    ka_wp = None if k_active is None else np.asarray(k_active, float).reshape(len(k_active), 9)
    pos = np.asarray(a["position"], float)
    tan = np.asarray(a["tangent"], float)
    if played is None:
        return _Reference(trajectory_times(a, inp.sim), q_wp, pos, tan, kj_wp, ka_wp, -1.0)
    idx = np.arange(len(pos), dtype=float)
    pos = np.stack([np.interp(played.waypoint, idx, pos[:, j]) for j in range(3)], axis=1)
    tan = np.stack([np.interp(played.waypoint, idx, tan[:, j]) for j in range(3)], axis=1)
    approach_end = float(played.t[played.phase == 0].max()) if (played.phase == 0).any() else -1.0
    if kj_wp is not None:  # the schedule at the played samples' (fractional) waypoint
        kj_wp = np.stack([np.interp(played.waypoint, idx, kj_wp[:, j]) for j in range(kj_wp.shape[1])], axis=1)
    if ka_wp is not None:
        ka_wp = np.stack([np.interp(played.waypoint, idx, ka_wp[:, j]) for j in range(9)], axis=1)
    return _Reference(played.t, played.q, pos, tan, kj_wp, ka_wp, approach_end)


@dataclass
class _Timed:
    """Everything that depends only on time, at every step (the reference freezes on a stop)."""

    t_all: np.ndarray
    q_ref: np.ndarray
    ref: np.ndarray
    frame: np.ndarray
    kj: np.ndarray | None
    ka: np.ndarray | None
    f_app: np.ndarray  # (steps+1, 3) the applied disturbance force [N, world]


def _timed(ref: _Reference, sim: Simulate, steps: int) -> _Timed:
    """The reference, the schedules and the disturbances at each of the steps + 1 instants."""
    t_end = ref.t_wp[-1]
    t_all = np.arange(steps + 1) * sim.timestep
    t_on = np.minimum(t_all, t_end)
    q_ref_all, ref_all, frame_all = ref.at(t_on)
    kj_all = None if ref.kj_wp is None else np.stack(
        [np.interp(t_on, ref.t_wp, ref.kj_wp[:, j]) for j in range(ref.kj_wp.shape[1])], axis=1)
    ka_all = None if ref.ka_wp is None else np.stack(
        [np.interp(t_on, ref.t_wp, ref.ka_wp[:, j]) for j in range(9)], axis=1).reshape(-1, 3, 3)
    f_app_all = np.zeros((steps + 1, 3))
    for dist in sim.disturbances:
        on = (t_all >= dist.start) & ((t_all < dist.end) if dist.end is not None else True)
        fv = np.asarray(dist.force, float)
        f_app_all[on] += np.einsum("tij,i->tj", frame_all[on], fv) if dist.frame == "path" else fv
    return _Timed(t_all, q_ref_all, ref_all, frame_all, kj_all, ka_all, f_app_all)


@dataclass
class _Record:
    """The samples stored every RECORD_DT, and the run's force peaks and stop."""

    t: list[float] = field(default_factory=list)
    ee: list[np.ndarray] = field(default_factory=list)
    ref: list[np.ndarray] = field(default_factory=list)
    force: list[np.ndarray] = field(default_factory=list)
    contact: list[np.ndarray] = field(default_factory=list)
    error: list[np.ndarray] = field(default_factory=list)
    filtered: list[np.ndarray] = field(default_factory=list)
    stopped_at: float | None = None
    peak: float = 0.0
    peak_raw: float = 0.0


def _play(sm: SimModel, ctl: Controller, ref: _Reference, tm: _Timed, sim: Simulate, name: str,
          steps: int) -> _Record:
    """Step MuJoCo through the scenario: the force limit checked on the low-passed interaction
    force, a stop freezing the reference where it is (a collision reflex).
    """
    d = sm.data
    t_end = ref.t_wp[-1]
    every = max(1, round(RECORD_DT / sim.timestep))
    rec = _Record()
    frozen = None
    f_contact = np.zeros(3)
    alpha = 1.0 if sim.force_filter <= 0 else min(1.0, sim.timestep / sim.force_filter)
    f_filt = np.zeros(3)
    has_slot = bool(sm.slot_geoms)
    has_force = bool(np.any(tm.f_app))
    for k in range(steps + 1):
        t = tm.t_all[k]
        q_ref, target, frame = (tm.q_ref[k], tm.ref[k], tm.frame[k]) if frozen is None else frozen
        f_app = tm.f_app[k]
        if has_slot:
            f_contact = ctl.contact_force()
        f_raw = f_contact + f_app
        f_filt = f_raw.copy() if k == 0 or alpha >= 1.0 else f_filt + alpha * (f_raw - f_filt)
        rec.peak_raw = max(rec.peak_raw, float(np.linalg.norm(f_raw)))
        fmag = float(np.linalg.norm(f_filt))
        rec.peak = max(rec.peak, fmag)
        if k % every == 0 or k == steps:
            p = d.site_xpos[sm.site].copy()
            rec.t.append(t)
            rec.ee.append(p)
            rec.ref.append(target)
            rec.force.append(f_contact + f_app)
            rec.contact.append(f_contact.copy())
            rec.error.append(frame @ (p - target))
            rec.filtered.append(f_filt.copy())
        if k == steps:
            break
        if sim.force_limit is not None and rec.stopped_at is None and fmag > sim.force_limit:
            rec.stopped_at = float(t)  # collision reflex: the reference freezes here
            qr, rf, fr = ref.at(min(t, t_end))
            frozen = (qr[0], rf[0], fr[0])
            q_ref = frozen[0]
        if tm.kj is not None and frozen is None:
            ctl.kj = tm.kj[k]
        if tm.ka is not None and frozen is None:
            ctl.k_active = tm.ka[k]
        ctl.step(q_ref, f_app if has_force else None, target)
        if k % 100 == 0 and not np.all(np.isfinite(d.qpos)):
            raise OutputError(f"scenario {name}: the simulation diverged at t={t:.3f} s (try a smaller simulate.timestep)",
                              field="simulate.timestep")
    return rec


def _summary(rec: _Record, ref: _Reference, kj: np.ndarray, sim: Simulate) -> dict[str, Any]:
    """simulation.json's numbers of one scenario: errors while on the path, forces, the end."""
    time_a, ee, err = np.array(rec.t), np.array(rec.ee), np.array(rec.error)
    end_dist = float(np.linalg.norm(ee[-1] - ref.pos[-1]))
    # on the path (not the approach from q0)
    moving = (time_a <= ref.t_wp[-1] + 1e-12) & (time_a > ref.approach_end)
    across = np.linalg.norm(err[:, 1:], axis=1)
    return {
        "kj": [float(v) for v in (kj if kj.ndim == 1 else kj.mean(axis=0))],
        **({"kj_scheduled": True, "kj_min": kj.min(axis=0).tolist(), "kj_max": kj.max(axis=0).tolist()}
           if kj.ndim == 2 else {}),
        "max_along_error_m": float(np.abs(err[moving, 0]).max()),
        "rms_along_error_m": float(np.sqrt(np.mean(err[moving, 0] ** 2))),
        "max_across_error_m": float(across[moving].max()),
        "rms_across_error_m": float(np.sqrt(np.mean(across[moving] ** 2))),
        "max_lateral_error_m": float(np.abs(err[moving, 1]).max()),
        "peak_force_N": float(rec.peak),
        "peak_force_raw_N": float(rec.peak_raw),
        "force_filter_s": sim.force_filter,
        "mean_contact_force_N": float(np.linalg.norm(np.array(rec.contact)[moving], axis=1).mean()),
        "force_limit_N": sim.force_limit,
        "force_limit_exceeded": rec.stopped_at is not None,
        "stopped_at_s": rec.stopped_at,
        "final_distance_to_end_m": end_dist,
        "reached_end": bool(end_dist <= sim.end_tolerance and rec.stopped_at is None),
        "approach_s": max(ref.approach_end, 0.0),
    }


def run_scenario(sm: SimModel, inp: SimInputs, name: str, q_wp: np.ndarray, kj: np.ndarray,
                 played: Played | None = None, k_active: np.ndarray | None = None) -> ScenarioResult:
    """One scenario: the joint-impedance controller tracks `played` (the controller-rate
    trajectory) or, without one, the waypoints q_wp linearly in time, with joint stiffness
    kj [N·m/rad]: constant (n,) or a schedule (N,n), one row per waypoint, interpolated
    between waypoints like the reference; with `k_active` (N,3,3) [N/m, world], an active
    Cartesian stiffness towards the path's position, interpolated the same way.
    """
    sim = inp.sim
    kj = np.asarray(kj, float)
    ref = _reference(inp, q_wp, kj, played, k_active)
    steps = round((ref.t_wp[-1] + sim.hold) / sim.timestep)
    ctl = Controller(sm, kj if ref.kj_wp is None else ref.kj_wp[0], sim.damping_ratio)
    reset(sm, ref.q_wp[0])
    rec = _play(sm, ctl, ref, _timed(ref, sim, steps), sim, name, steps)
    return ScenarioResult(name, kj, np.array(rec.t), np.array(rec.ee), np.array(rec.ref), np.array(rec.force),
                          np.array(rec.contact), np.array(rec.error), rec.stopped_at, _summary(rec, ref, kj, sim),
                          np.array(rec.filtered))
