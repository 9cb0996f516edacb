"""An independent bound for *executable* trajectories on infeasible Panda tasks across the motion.

The per-waypoint bound (`bench/studies/bound_check.py`) ignores continuity. This script asks what
any trajectory within the velocity limits (timed) or the jump threshold (untimed) can
reach on average, with Pinocchio alone (none of gcss's code beyond reading the task):

- The task: `tasks/bolt_pulling.yaml` with `stiffness.mode: perpendicular` (the paper's
  Kj, made for `along`), or `--task FILE`, a Panda task in a plane with x, y, z, rx, ry
  held. The TCP lies on joint 7's axis and rz is free, so each waypoint's
  self-motion (the 5 held components) is a curve in joints 1–6.
- Each curve is sampled densely: joint 1 on a grid with Newton on joints 2–6 from random
  seeds (new branches), the previous waypoint's samples carried over by Newton on joints
  1–6, and every sample walked both ways along the curve's tangent and projected back,
  until neighbours are a fraction of the step bound apart. Samples inside the joint limits.
- Dynamic programming over all samples finds the least mean axis error of a path whose
  every step (joints 1–6) is within `--slack` × the step bound (v_max·Δt from the URDF,
  or the 0.5 rad jump threshold with `--untimed`). A slack above 1 makes it optimistic:
  the samples are discrete, and a continuous trajectory could pass between them.

It prints that mean next to the per-waypoint minimum over the same samples (what
continuity costs) and the mean that `gcss optimize` reaches (the default strategy, global). `--hard COUNT`
runs it on the first COUNT random tasks of `make bench-hard` (`bench/hard_tasks.py`, seed
1: timed Panda polylines, gripper down, random Kj) instead of the bolt path.

Run: `.venv/bin/python bench/studies/continuous_bound.py [--untimed] [--slack 1.05] [--grid 800]
[--task FILE] [--hard 20]` (about 1 min a task).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml
from bound_check import ROOT, panda  # the script's folder
from scipy.spatial import cKDTree

JOINTS = slice(0, 6)  # joint 7 moves neither the held pose nor J_v
CELL = 0.15  # samples thinned to one per cell of this fraction of the step bound
WALK = 0.4  # tangent walk [step bounds] when densifying
WALK_ROUNDS = 60  # walks from the newest samples, at most
# Where the walk closed, a point of the curve is at most COVER step bounds (largest joint)
# from a sample: neighbours along it are at most WALK + CELL apart
COVER = (WALK + CELL) / 2


def pose_error(model, data, fid, q, p, rd):
    """The five held components' residual (x, y, z, rx, ry) at q and its Jacobian (5, 7)."""
    pin.framesForwardKinematics(model, data, q)
    m = data.oMf[fid]
    f = np.r_[m.translation - p, pin.log3(rd.T @ m.rotation)[:2]]
    j = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
    jr = pin.Jlog3(rd.T @ m.rotation) @ (m.rotation.T @ j[3:])  # d log3(Rd^T R) / dq
    return f, np.r_[j[:3], jr[:2]]


def newton(model, data, fid, q, p, rd, free):
    """Newton on the joints `free` for the five held components; the configuration on the
    pose (inside the limits), or None."""
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    q = q.copy()
    for _ in range(30):
        f, a = pose_error(model, data, fid, q, p, rd)
        if np.abs(f).max() < 1e-10:
            break
        q[free] += np.clip(np.linalg.lstsq(a[:, free], -f, rcond=None)[0], -0.3, 0.3)
    f, _ = pose_error(model, data, fid, q, p, rd)
    if np.abs(f).max() > 1e-8 or np.any(q < lo) or np.any(q > hi):
        return None
    return q


def tangent(model, data, fid, q, p, rd):
    """The unit tangent of the self-motion curve in joints 1–6 at q."""
    return np.linalg.svd(pose_error(model, data, fid, q, p, rd)[1][:, JOINTS])[2][-1]


def axis_error(model, data, fid, q, kj, rows, desired, mode):
    """Axis error [deg] in the plane of world axes `rows` (e.g. [0, 1] for xy) against the
    desired direction `desired` (2,), from Eq. 2 and 8: θ along, 90° − θ across."""
    j = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[rows]
    _, v = np.linalg.eigh(j @ np.diag(1.0 / kj) @ j.T)  # v[:, 0]: the stiffness's major axis
    theta = np.degrees(np.arccos(min(1.0, abs(float(v[:, 0] @ desired)))))
    return theta if mode == "along" else 90.0 - theta


def thin(qs, step):
    """One sample per cell of CELL × the step bound (joints 1–6), the first in each."""
    cells = np.floor(qs[:, JOINTS] / (CELL * step[JOINTS]))
    _, first = np.unique(cells, axis=0, return_index=True)
    return qs[np.sort(first)]


def sample_curve(model, data, fid, p, rd, q7, carried, step, grid, rng):
    """Dense samples (M, 7) of the self-motion curve at pose (p, rd), and whether the walk
    along it closed (every sample's walk both ways ended in a cell that has a sample)."""
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    found = [q for q in (newton(model, data, fid, c, p, rd, JOINTS) for c in carried) if q is not None]
    for j1 in np.linspace(lo[0], hi[0], grid):
        seed = np.r_[j1, rng.uniform(lo[1:6], hi[1:6]), q7]
        q = newton(model, data, fid, seed, p, rd, slice(1, 6))
        if q is not None:
            found.append(q)
    qs = thin(np.array(found), step)
    frontier = qs
    closed = False
    for _ in range(WALK_ROUNDS):  # walk along the curve from the newest samples until no new cell is reached
        new = []
        for q in frontier:
            t = tangent(model, data, fid, q, p, rd)
            t = t / np.abs(t / step[JOINTS]).max()  # one step bound on the largest joint
            for sign in (1.0, -1.0):
                walked = q.copy()
                walked[JOINTS] += sign * WALK * t
                walked = newton(model, data, fid, walked, p, rd, JOINTS)
                if walked is not None:
                    new.append(walked)
        if not new:
            closed = True
            break
        cells = {tuple(c) for c in np.floor(qs[:, JOINTS] / (CELL * step[JOINTS]))}
        fresh = thin(np.array(new), step)
        fresh = fresh[[tuple(c) not in cells for c in np.floor(fresh[:, JOINTS] / (CELL * step[JOINTS]))]]
        if not len(fresh):
            closed = True
            break
        qs, frontier = np.vstack([qs, fresh]), fresh
    return qs, closed


def best_executable(res, kj: np.ndarray, slack: float, grid: int, q7: float = 0.785, seed: int = 0,
                    lower: bool = False):
    """(per-waypoint minimum over the samples, mean [deg]; the best executable path's mean
    [deg]; samples per waypoint; whether every waypoint's walk closed) for a Panda task
    with x, y, z, rx, ry held in a plane (`res` gives the path, the desired axes and the
    step bounds).

    With `lower`, a lower bound instead of the best path through the samples: any
    executable trajectory's configuration at a waypoint is within COVER step bounds of a
    sample (where the walk closed and every branch was found), so its steps map to steps
    between samples within (1 + 2·COVER) step bounds, and its axis error is at least the
    least error of the samples within 2·COVER of that sample (the two samples either side
    of it along the curve are, and the error between two neighbours that close lies
    between theirs unless it has an extremum there). The DP over those errors and steps
    cannot be above the mean of any executable trajectory."""
    model, pdata, fid = panda()
    n_wp = res.path.n
    rows = np.argmax(res.sel, axis=1)
    rng = np.random.default_rng(seed)
    samples, errors = [], []
    carried = np.empty((0, 7))
    all_closed = True
    if lower:
        slack = max(slack, 1.0 + 2.0 * COVER)
    for i in range(n_wp):
        step = (model.velocityLimit * (res.path.t[max(i, 1)] - res.path.t[max(i, 1) - 1]) if res.path.timed
                else np.full(7, res.solver.jump_threshold_rad))
        qs, closed = sample_curve(model, pdata, fid, res.path.position[i], res.path.rotation[i], q7, carried, step,
                                  grid if i % 10 == 0 else grid // 10, rng)
        all_closed &= closed
        samples.append(qs)
        err = np.array([axis_error(model, pdata, fid, q, kj, rows, res.desired[i], res.mode) for q in qs])
        if lower:  # the least error within 2·COVER step bounds: what a point between samples can have
            tree = cKDTree(qs[:, JOINTS] / step[JOINTS])
            err = np.array([err[nb].min() for nb in tree.query_ball_point(tree.data, 2 * COVER, p=np.inf)])
        errors.append(err)
        carried = qs
    # dp: least summed error with every step (joints 1–6) within slack × the step bound
    cost = errors[0].copy()
    for i in range(1, n_wp):
        lim = slack * (model.velocityLimit[JOINTS] * (res.path.t[i] - res.path.t[i - 1]) if res.path.timed
                       else np.full(6, res.solver.jump_threshold_rad))
        pairs = cKDTree(samples[i - 1][:, JOINTS] / lim).sparse_distance_matrix(
            cKDTree(samples[i][:, JOINTS] / lim), 1.0, p=np.inf, output_type="coo_matrix")
        best = np.full(len(samples[i]), np.inf)
        np.minimum.at(best, pairs.col, cost[pairs.row])
        cost = best + errors[i]
    return (float(np.mean([e.min() for e in errors])), float(cost.min() / n_wp),
            float(np.mean([len(s) for s in samples])), all_closed)


def gcss_mean(res) -> float:
    """The mean axis error [deg] that gcss's trajectory method (strategy global) reaches on the task."""
    from method_runs import run_method

    from gcss_cli.core.baseline import track

    return float(run_method(res, res.kj, track(res).q, strategy="global").axis_error_deg.mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--untimed", action="store_true", help="steps within the 0.5 rad jump threshold instead")
    ap.add_argument("--slack", type=float, default=1.0, help="steps allowed up to this × the step bound")
    ap.add_argument("--grid", type=int, default=800, help="joint-1 grid for new branches, each waypoint")
    ap.add_argument("--lower", action="store_true",
                    help="a lower bound on any executable trajectory's mean instead (see best_executable)")
    ap.add_argument("--task", type=Path, help="a Panda task file (x, y, z, rx, ry held, a plane) instead of the bolt path")
    ap.add_argument("--hard", type=int, default=0, metavar="COUNT",
                    help="instead of the bolt path, the first COUNT random tasks of bench/hard_tasks.py (seed 1)")
    args = ap.parse_args()
    from gcss_cli.api.pipeline import load_and_resolve

    path_column = "lower bound on any executable path" if args.lower else "best executable path"
    print("| task | steps within | slack | samples per waypoint | walks closed | per-waypoint minimum, mean [deg] | "
          f"{path_column}, mean [deg] | gcss mean [deg] | sampling and dp [s] |")
    print("| --- | --- | ---: | ---: | --- | ---: | ---: | ---: | ---: |")
    slack = max(args.slack, 1.0 + 2.0 * COVER) if args.lower else args.slack
    steps = "untimed, jump threshold" if args.untimed else "timed, v_max·Δt"
    if args.hard:
        from hard_tasks import random_task, resolved_tasks

        rng = np.random.default_rng(1)
        tasks = (random_task(rng, "panda", "perpendicular", "xy", f"random-{k}", timed=not args.untimed)
                 for k in range(args.hard))
        for k, res in resolved_tasks(tasks):
            t0 = time.perf_counter()
            per, best, count, closed = best_executable(res, res.kj, args.slack, args.grid, lower=args.lower)
            t = time.perf_counter() - t0
            print(f"| {k} | {steps} | {slack:g} | {count:.0f} | {'yes' if closed else 'no'} | {per:.2f} | {best:.2f} | {gcss_mean(res):.2f} | "
                  f"{t:.0f} |", flush=True)
        return
    data = yaml.safe_load(((args.task or ROOT / "tasks/bolt_pulling.yaml")).read_text())
    if args.task is None:
        data["stiffness"]["mode"] = "perpendicular"
    data.pop("simulate", None)
    if args.untimed:
        del data["trajectory"]["duration"]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bolt_perpendicular.yaml"
        path.write_text(yaml.safe_dump(data))
        _, _, res = load_and_resolve(path)
    t0 = time.perf_counter()
    per, best, count, closed = best_executable(res, res.kj, args.slack, args.grid, lower=args.lower)
    t = time.perf_counter() - t0
    print(f"| {args.task.stem if args.task else 'bolt'} | {steps} | {slack:g} | {count:.0f} | "
          f"{'yes' if closed else 'no'} | {per:.2f} | {best:.2f} | {gcss_mean(res):.2f} | {t:.0f} |")


if __name__ == "__main__":
    main()
