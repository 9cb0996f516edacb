"""The stress set: random tasks that no one tuned the method on, from a fixed seed.

Each task draws an arm of example-robot-data with 6 or more arm joints (`ARMS`), a set of
held pose components (`HELD`: the position; the position and the tool axis; the whole
pose), a stiffness space (xy, xz, yz, xyz), a mode (along, perpendicular), timed or
untimed, and a path shape (a line, a circle arc through three points, a polyline through
three or four) of 20–30 waypoints. The joint stiffness is either chosen by Eq. 13 within
[20, 1200] N·m/rad or drawn log-uniform in that range.

The path is placed where the arm reaches it: its centre and its held orientation are the
end-effector pose of a random joint configuration (within the joint limits, the tool at
least `MIN_HEIGHT` above the mounting plane), its size a fraction of the arm's reach. A
drawn task is kept only when gcss's baseline IK tracks every waypoint from the arm's q0
(the reach check of `gcss validate` and `gcss optimize`) and that baseline trajectory is
clear of the default scene (the plane z = 0 and the arm itself); otherwise it is redrawn,
so every task has at least one executable, collision-free answer to the held pose.

The task files use only what every gcss task schema since the `dp` strategy accepts
(robot.name, a line, circle or polyline trajectory with orientation, samples and
duration, constraints.pose, stiffness mode/alpha/space/joint or joint_bounds,
verify.max_axis_error_deg): no solver:, scene: or controller: section, so older
revisions run the same files with their own defaults.

Run: `.venv/bin/python bench/stress.py OUT_DIR [--count 60] [--seed 35]` writes
`OUT_DIR/stress-000-panda.yaml` … and prints one line per task; `--list` prints the
tasks' kinds without writing.
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import yaml
from feasible_tasks import _arc  # bench/ is the script's folder

ARMS = ("panda", "xarm7", "ur5", "ur10", "kinova", "z1")  # example-robot-data arms with ≥ 6 arm joints
HELD = (("x", "y", "z"), ("x", "y", "z", "rx", "ry"), ("x", "y", "z", "rx", "ry", "rz"))
SPACES = ("xy", "xz", "yz", "xyz")
MODES = ("along", "perpendicular")
SHAPES = ("line", "arc", "polyline")
KJ_RANGE = (20.0, 1200.0)  # N·m/rad: Eq. 13's bounds, and the range random Kj is drawn from
SAMPLES = (20, 30)  # waypoints, inclusive
SPEED = (0.05, 0.2)  # m/s along the path when timed
SIZE = (0.08, 0.25)  # path extent as a fraction of the arm's reach radius
MIN_HEIGHT = 0.12  # m: the tool centre of a drawn pose above the mounting plane z = 0
REDRAWS = 60  # draws of one task before giving up


def _kind(task: dict) -> dict:
    """The factors a stress task was drawn from (what the tables break results down by)."""
    held = task["constraints"]["pose"]
    st = task["stiffness"]
    return {"arm": task["robot"]["name"], "held": ",".join(held), "space": st["space"], "mode": st["mode"],
            "timed": "duration" in task["trajectory"], "shape": task["trajectory"]["type"],
            "kj": "eq13" if "joint_bounds" in st else "fixed", "samples": task["trajectory"]["samples"]}


def kind_label(task: dict) -> str:
    """One line naming a task's factors, e.g. `panda xyz+rx,ry xz along timed arc eq13 N=31`."""
    k = _kind(task)
    held = {"x,y,z": "xyz", "x,y,z,rx,ry": "xyz+rx,ry", "x,y,z,rx,ry,rz": "xyz+rx,ry,rz"}[k["held"]]
    return (f"{k['arm']} {held} {k['space']} {k['mode']} {'timed' if k['timed'] else 'untimed'} {k['shape']} "
            f"{k['kj']} N={k['samples']}")


def _pose_of_random_configuration(arm, rng: np.random.Generator) -> tuple[np.ndarray, list[float]] | None:
    """The end-effector position [m] and roll-pitch-yaw [deg] at a random configuration, or
    None when its tool lies lower than MIN_HEIGHT."""
    from scipy.spatial.transform import Rotation

    from gcss_cli.model.kinematics import kinematics

    lo, hi = arm.sampling_range
    q = rng.uniform(lo, hi)
    k = kinematics(arm, q)
    if k.position[2] < MIN_HEIGHT:
        return None
    rpy = Rotation.from_matrix(k.rotation).as_euler("xyz", degrees=True)
    return np.asarray(k.position, dtype=float), [float(round(v, 3)) for v in rpy]


def _path(rng: np.random.Generator, shape: str, centre: np.ndarray, size: float) -> tuple[dict, float]:
    """A path of `shape` within a cube of edge `size` [m] about `centre`: its trajectory
    fields and its length [m]."""
    count = int(rng.integers(3, 5)) if shape == "polyline" else 3
    pts = [centre + rng.uniform(-size / 2, size / 2, 3) for _ in range(count)]
    rounded = [[float(round(v, 4)) for v in p] for p in pts]
    if shape == "line":
        a, b = np.asarray(rounded[0]), np.asarray(rounded[-1])
        return {"type": "line", "start": rounded[0], "end": rounded[-1]}, float(np.linalg.norm(b - a))
    if shape == "arc":
        return _arc([np.asarray(p) for p in rounded])
    p = np.asarray(rounded)
    return {"type": "polyline", "points": rounded}, float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


@functools.cache
def _arm(name: str):  # an Arm, loaded once per name
    from gcss_cli.model.robots import load_arm

    return load_arm(name)


def draw(rng: np.random.Generator, arm_name: str, name: str) -> dict:
    """One random task for `arm_name` (its factors drawn from `rng`), not yet checked."""
    from gcss_cli.model.reach import reach

    arm = _arm(arm_name)
    ball = reach(arm)
    radius = ball[1] if ball is not None else 1.0
    pose = None
    while pose is None:
        pose = _pose_of_random_configuration(arm, rng)
    centre, rpy = pose
    shape = str(rng.choice(SHAPES))
    traj, length = _path(rng, shape, centre, float(rng.uniform(*SIZE)) * radius)
    traj.update({"orientation": {"rpy_deg": rpy}, "samples": int(rng.integers(SAMPLES[0], SAMPLES[1] + 1))})
    if rng.random() < 0.5:
        traj["duration"] = float(round(length / rng.uniform(*SPEED), 3))
    space = str(rng.choice(SPACES))
    stiffness: dict = {"mode": str(rng.choice(MODES)), "alpha": 5 if space == "xyz" else 10, "space": space}
    if rng.random() < 0.5:
        stiffness["joint_bounds"] = list(KJ_RANGE)
    else:
        kj = np.exp(rng.uniform(np.log(KJ_RANGE[0]), np.log(KJ_RANGE[1]), arm.n))
        stiffness["joint"] = [float(round(v, 1)) for v in kj]
    held = HELD[int(rng.integers(len(HELD)))]
    return {"name": name, "robot": {"name": arm_name}, "trajectory": traj, "constraints": {"pose": list(held)},
            "stiffness": stiffness, "verify": {"max_axis_error_deg": 1.0}}


def reachable(task: dict) -> bool:
    """Whether the baseline IK tracks every waypoint from q0 and stays clear of the default
    scene (the checks `gcss validate` and `gcss optimize` start with)."""
    from gcss_cli.api.pipeline import load_and_resolve
    from gcss_cli.core.baseline import track
    from gcss_cli.core.verify import clearance_check
    from gcss_cli.errors import GcssError

    try:
        _, _, res = load_and_resolve(task)
        base = track(res)
    except GcssError:
        return False
    return res.clearance is None or clearance_check(res, base.q).passed


def stress_tasks(count: int, seed: int) -> Iterator[tuple[str, dict]]:
    """(label, task) of the stress set, one at a time: task k on arm ARMS[k mod 6], every
    other factor drawn from one generator seeded `seed`; a task is redrawn until `reachable`."""
    rng = np.random.default_rng(seed)
    for k in range(count):
        arm = ARMS[k % len(ARMS)]
        name = f"stress-{k:03d}-{arm}"
        for tries in range(REDRAWS):
            task = draw(rng, arm, name)
            if reachable(task):
                break
            print(f"{name}: draw {tries} redrawn (not reachable or not clear)", file=sys.stderr)
        else:
            raise RuntimeError(f"{name}: no reachable task in {REDRAWS} draws")
        yield name, task


def write_tasks(folder: Path, count: int, seed: int) -> list[Path]:
    """The stress set's task files in `folder` (created), one YAML per task."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, task in stress_tasks(count, seed):
        path = folder / f"{name}.yaml"
        path.write_text(f"# {kind_label(task)}\n" + yaml.safe_dump(task, sort_keys=False))
        paths.append(path)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, nargs="?", default=None, help="where to write the task files")
    ap.add_argument("--count", type=int, default=60)
    ap.add_argument("--seed", type=int, default=35)
    ap.add_argument("--list", action="store_true", help="print the tasks' kinds, write nothing")
    a = ap.parse_args()
    if a.list or a.folder is None:
        for name, task in stress_tasks(a.count, a.seed):
            print(f"{name}: {kind_label(task)}")
        return
    for path in write_tasks(a.folder, a.count, a.seed):
        print(f"{path}: {yaml.safe_load(path.read_text())['name']}")


if __name__ == "__main__":
    main()
