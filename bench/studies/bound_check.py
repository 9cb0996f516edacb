"""An independent check of the per-waypoint bound on the bolt path across the motion.

The task: `tasks/bolt_pulling.yaml` with `stiffness.mode: perpendicular` (the paper's Kj,
made for `along`). The TCP lies on joint 7's axis and rz is free, so joint 7 moves neither
the held pose nor J_v: each waypoint's self-motion is a curve in joints 1–6. This script
sweeps it with Pinocchio alone (none of gcss's code): joint 1 on a grid over its range,
Newton on joints 2–6 for the five held components from random seeds, every solution
inside the joint limits kept, and the axis error computed from Eq. 2 and 8 directly. It
prints that minimum next to the bound `gcss optimize` reports (its diagnose stage: the best
of multi-start and the global search's samples of the self-motion manifold, each waypoint
alone) at y = −0.2, −0.1, 0, 0.1 and 0.2 m.

Run: `.venv/bin/python bench/studies/bound_check.py [--grid 400] [--seeds 12]` (about 1 min).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import example_robot_data as erd
import numpy as np
import pinocchio as pin
import yaml

ROOT = Path(__file__).resolve().parents[2]


def panda():
    full = erd.load("panda").model
    lock = [full.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    model = pin.buildReducedModel(full, lock, pin.neutral(full))
    return model, model.createData(), model.getFrameId("panda_hand_tcp")


def sweep_minimum(model, data, fid, p, rd, kj, q7, grid, seeds, rng) -> tuple[float, float]:
    """Lowest axis error [deg] (perpendicular, xy) over the self-motion curve at pose (p, rd),
    and the stiffness ratio λmax/λmin where it was found."""
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    kinv = np.diag(1.0 / kj)

    def residual(q):
        pin.framesForwardKinematics(model, data, q)
        m = data.oMf[fid]
        return np.r_[m.translation - p, pin.log3(rd.T @ m.rotation)[:2]]

    def jacobian(q):
        j = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        r = data.oMf[fid].rotation
        jr = pin.Jlog3(rd.T @ r) @ (r.T @ j[3:])  # d log3(Rd^T R) / dq, R's angular velocity in world axes
        return np.r_[j[:3], jr[:2]]

    def axis_error(q):
        j = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:2]
        w, v = np.linalg.eigh(j @ kinv @ j.T)
        u = v[:, 0]  # the compliance's smallest eigenvalue: the stiffness's major axis
        theta = np.degrees(np.arcsin(min(1.0, abs(u[0]))))  # |u × (0, 1)|: the motion is along world y
        return 90.0 - theta, w[1] / w[0]

    best = (np.inf, np.nan)
    for j1 in np.linspace(lo[0], hi[0], grid):
        for _ in range(seeds):
            q = np.r_[j1, rng.uniform(lo[1:6], hi[1:6]), q7]
            for _ in range(40):
                f = residual(q)
                if np.abs(f).max() < 1e-10:
                    break
                q[1:6] += np.clip(np.linalg.lstsq(jacobian(q)[:, 1:6], -f, rcond=None)[0], -0.3, 0.3)
            if np.abs(residual(q)).max() < 1e-8 and np.all(q >= lo) and np.all(q <= hi):
                best = min(best, axis_error(q))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=400)
    ap.add_argument("--seeds", type=int, default=12)
    args = ap.parse_args()
    import tempfile

    from hard_tasks import waypoint_bound  # bench/ is the script's folder
    from method_runs import run_method

    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.core.baseline import track

    data = yaml.safe_load((ROOT / "tasks/bolt_pulling.yaml").read_text())
    data["stiffness"]["mode"] = "perpendicular"
    data["trajectory"]["samples"] = 101  # every 4 mm: waypoints 0, 25, …, 100 at y = −0.2, −0.1, …, 0.2 m
    data.pop("simulate", None)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bolt_perpendicular.yaml"
        path.write_text(yaml.safe_dump(data))
        _, _, res = load_and_resolve(path)
    base = track(res)
    bound, _ = waypoint_bound(res, res.kj, run_method(res, res.kj, base.q), base.q)
    model, pdata, fid = panda()
    rng = np.random.default_rng(0)
    print("| waypoint | y [m] | gcss bound [deg] | independent sweep [deg] | λmax/λmin there |")
    print("| ---: | ---: | ---: | ---: | ---: |")
    for i in range(0, res.path.n, 25):
        p = res.path.position[i]
        sweep, ratio = sweep_minimum(model, pdata, fid, p, res.path.rotation[i], res.kj, base.q[i][6], args.grid, args.seeds, rng)
        print(f"| {i} | {p[1]:+.2f} | {bound[i]:.2f} | {sweep:.2f} | {ratio:.2f} |", flush=True)


if __name__ == "__main__":
    main()
