"""Random timed tasks with Kj by Eq. 13: where each waypoint alone reaches the axis, does
the trajectory method meet it along the whole path within the velocity limits?

Each task is a timed path through 3 random points (gripper down, 60 waypoints, 0.10–0.25
m/s; a polyline with its corner at the middle point unless `--shape` says otherwise) with
`stiffness.joint_bounds: [20, 1200]`, so the initial-stiffness stage chooses Kj for the
first, middle and last waypoints. Per task: the per-waypoint bound that the diagnose stage
reports (each waypoint alone; the trajectory's own error where it passes), the largest and
mean axis error of the greedy and of the global strategy, the global one's time and its
largest joint step against v_max·Δt. The summary counts the tasks whose bound is below
0.01° everywhere ("feasible per waypoint") and how many of them each strategy meets to 1°
at every waypoint. The same seed gives the same tasks.

A task can be feasible per waypoint and still not continuously: where the configurations
that meet the axis move faster than the joints may (at a polyline's corner the desired
axis turns within one waypoint), no executable trajectory meets it there. `--untimed`
runs the same paths without durations, to show what the velocity limits cost.

Run: `.venv/bin/python bench/feasible_tasks.py [--count 10] [--seed 5] [--robot panda]
[--mode perpendicular] [--space xy] [--pose x,y,z,rx,ry] [--untimed] [--max-turn-deg 180] [--dense]
[--shape polyline|line|arc] [--eq13-waypoints 3]`
`--max-turn-deg` redraws a task until its corner turns by at most that
much (the corner column: 0° is straight on), to tell corners apart from the rest.
Where the method misses next to the corner although each waypoint alone meets the axis,
the last column is the report's corner check (`reachable.corner_near_misses`): how far apart, in step
bounds, the closest configurations that hold the axis exactly at two neighbouring
waypoints are. Above 1, no executable trajectory holds it exactly there. Where no corner
explains the misses, it is the report's exact-axis branch check instead
(`reachable.exact_branch_speed`, marked "branch"): the largest step, in step bounds, of
the configurations that hold the axis exactly over the misses, each the nearest to the one
before.
`--dense` runs the method a second time with about 3× denser null-space sampling in the
global search (`hard_tasks.DENSE`): where the two agree, a miss is not the sampling's.
"""

from __future__ import annotations

import numpy as np
from hard_tasks import dense_global, resolved_tasks, task_arguments, waypoint_bound  # bench/ is the script's folder
from method_runs import run_method

from gcss_cli.core.baseline import track
from gcss_cli.core.initial_stiffness import choose_stiffness
from gcss_cli.task.path import _circle_basis

CENTRE = {"panda": [0.45, 0.0, 0.35], "xarm7": [0.3, 0.0, 0.45]}  # m: the middle of the sampled box
FEASIBLE_DEG = 0.01  # a bound below this at every waypoint: each waypoint alone reaches the axis


def turn_deg(pts) -> float:
    """The angle between a 3-point polyline's two legs [deg]: 0 is straight on."""
    u, v = pts[1] - pts[0], pts[2] - pts[1]
    return float(np.rad2deg(np.arccos(np.clip(u @ v / (np.linalg.norm(u) * np.linalg.norm(v)), -1.0, 1.0))))


def _arc(pts) -> tuple[dict, float]:
    """The circle arc from pts[0] through pts[1] to pts[2]: its trajectory fields and length [m]."""
    a, b, c = (np.asarray(p, dtype=float) for p in pts)
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal)
    # circumcentre: equidistant from a, b, c, in their plane
    m = np.array([b - a, c - a, normal])
    centre = np.linalg.solve(m, [0.5 * (b @ b - a @ a), 0.5 * (c @ c - a @ a), normal @ a])
    radius = float(np.linalg.norm(a - centre))
    u = (a - centre) / radius
    v = np.cross(normal, u)

    def angle(p):
        return float(np.arctan2((p - centre) @ v, (p - centre) @ u)) % (2 * np.pi)

    sweep = angle(c)  # counter-clockwise about the normal, so through b (b's angle is below c's)
    e1, e2 = _circle_basis(normal)  # the start angle is measured in gcss's own circle basis
    start = float(np.rad2deg(np.arctan2((a - centre) @ e2, (a - centre) @ e1)))
    return {"type": "circle", "center": [float(round(x, 5)) for x in centre], "radius": round(radius, 5),
            "normal": [float(round(x, 5)) for x in normal], "start_angle_deg": round(start, 4),
            "sweep_deg": round(float(np.rad2deg(sweep)), 4)}, radius * sweep


def random_task(rng, robot: str, mode: str, space: str, pose: list[str], name: str, timed: bool,
                max_turn_deg: float = 180.0, shape: str = "polyline", eq13_waypoints: int = 3) -> dict:
    c = np.array(CENTRE.get(robot, CENTRE["panda"]))
    while True:  # redrawn until the corner is no sharper than max_turn_deg (always true by default)
        pts = [c + rng.uniform([-0.12, -0.2, -0.1], [0.12, 0.2, 0.1]) for _ in range(3)]
        if turn_deg(pts) <= max_turn_deg:
            break
    if shape == "line":
        traj = {"type": "line", "start": [float(round(v, 4)) for v in pts[0]],
                "end": [float(round(v, 4)) for v in pts[2]]}
        length = float(np.linalg.norm(pts[2] - pts[0]))
    elif shape == "arc":
        traj, length = _arc(pts)
    else:
        traj = {"type": "polyline", "points": [[float(round(v, 4)) for v in p] for p in pts]}
        length = sum(np.linalg.norm(pts[i + 1] - pts[i]) for i in range(2))
    duration = float(round(length / rng.uniform(0.1, 0.25), 3))  # drawn either way: same tasks untimed
    traj.update({"orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60})
    if timed:
        traj["duration"] = duration
    return {"name": name, "robot": {"name": robot}, "trajectory": traj, "constraints": {"pose": pose},
            "stiffness": {"mode": mode, "alpha": 5 if space == "xyz" else 10, "space": space,
                          "joint_bounds": [20, 1200]},
            "solver": {"initial_stiffness_waypoints": eq13_waypoints},
            "verify": {"max_axis_error_deg": 1.0}}


def main() -> None:
    ap = task_arguments(__doc__.splitlines()[0], count=10, seed=5)
    ap.add_argument("--pose", default="x,y,z,rx,ry", help="held pose components, comma-separated")
    ap.add_argument("--max-turn-deg", type=float, default=180.0,
                    help="only polylines whose corner turns by at most this [deg] (default: any)")
    ap.add_argument("--dense", action="store_true", help="also run the method with about 3× denser null-space sampling")
    ap.add_argument("--shape", default="polyline", choices=["polyline", "line", "arc"],
                    help="the path through the 3 random points: a polyline (a corner at the middle one), the line "
                         "from the first to the last, or the circle arc through all three (smooth)")
    ap.add_argument("--eq13-waypoints", type=int, default=3,
                    help="waypoints the initial-stiffness stage (Eq. 13) chooses Kj for (solver.initial_stiffness_waypoints)")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    feasible, met, met_greedy, timings = 0, 0, 0, []
    extra = " global, denser sampling: max [deg] |" if args.dense else ""
    print(f"| task | corner [deg] | bound max [deg] | greedy max [deg] | greedy mean [deg] | global max [deg] | "
          f"global mean [deg] | global [s] | result from | largest step / bound | "
          f"closest exact pair at the corner, or exact-axis branch [step bounds] |{extra}")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: |" + (" ---: |" if args.dense else ""))
    tasks = [random_task(rng, args.robot, args.mode, args.space, args.pose.split(","), f"random-{k}",
                         timed=not args.untimed, max_turn_deg=args.max_turn_deg, shape=args.shape,
                         eq13_waypoints=args.eq13_waypoints)
             for k in range(args.count)]
    for k, res in resolved_tasks(tasks):
        base = track(res)
        kj = choose_stiffness(res, base.q).kj
        greedy = run_method(res, kj, base.q, strategy="greedy").axis_error_deg
        r = run_method(res, kj, base.q, strategy="global")
        e = r.axis_error_deg
        bound, d = waypoint_bound(res, kj, r, base.q)
        limit = res.verify.max_axis_error_deg  # 1°, as random_task sets it
        if bound.max() < FEASIBLE_DEG:
            feasible += 1
            met += e.max() <= limit
            met_greedy += greedy.max() <= limit
            timings.append(r.seconds)
        corner = turn_deg(np.asarray(tasks[k]["trajectory"]["points"], dtype=float)) if args.shape == "polyline" else 0.0
        # the report's checks (diagnose stage): where no corner explains the misses, the exact-axis branch
        pair = ""
        if d is not None and d.axis_turn is not None and d.axis_turn.pair_step_bounds is not None:
            pair = f"{d.axis_turn.pair_step_bounds:.2f}"
        elif d is not None and d.exact_branch is not None:
            pair = f"branch {d.exact_branch.times_bound:.2f}"
        dense = ""
        if args.dense:
            dense = f" {dense_global(res, kj, base.q).max():.3g} |"
        print(f"| {k} | {corner:.0f} | {bound.max():.3g} | {greedy.max():.3g} | {greedy.mean():.3g} | {e.max():.3g} | "
              f"{e.mean():.3g} | {r.seconds:.1f} | {r.opt.chosen} | {r.largest_step:.3f} | {pair} |{dense}", flush=True)
    print(f"\n{feasible} of {args.count} tasks feasible per waypoint; global meets 1° "
          f"at every waypoint on {met} of them, greedy on {met_greedy}"
          + (f"; global {np.mean(timings):.1f} s a task on those" if timings else ""))


if __name__ == "__main__":
    main()
