"""Hard tasks shared by the strategy and diagnostics tests (plain task mappings).

They run one global search (`solver.searches: 1`): what they test does not depend on how
many run, and each further search costs as much again (tests/test_method.py tests two)."""


# A timed Panda polyline, gripper down (5 components held), with a gentle corner: the
# desired axis turns by 10.9° from waypoint 19 to 20, faster than the joints can turn it
GENTLE_CORNER_TASK = {
    "name": "gentle-corner", "robot": {"name": "panda"},
    "trajectory": {"type": "polyline", "points": [[0.4517, 0.0512, 0.3548], [0.4029, 0.0004, 0.322],
                                                  [0.3454, -0.1411, 0.2776]],
                   "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60, "duration": 1.681},
    "constraints": {"pose": ["x", "y", "z", "rx", "ry"]},
    "stiffness": {"mode": "perpendicular", "alpha": 10, "space": "xy",
                  "joint": [1200.0, 66.299, 405.321, 1200.0, 20.0, 1200.0, 62.205]},
    "verify": {"max_axis_error_deg": 1.0}, "solver": {"searches": 1}}


# A timed Panda polyline (position held, 1.05 s) whose desired axis turns by 53° from
# waypoint 30 to 31: `tracks` misses from the corner on, though each waypoint alone meets it
CORNER_TASK = {
    "name": "corner", "robot": {"name": "panda"},
    "trajectory": {"type": "polyline", "points": [[0.4998, -0.1995, 0.3507], [0.4348, -0.1187, 0.315],
                                                  [0.5235, -0.0734, 0.2798]],
                   "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60, "duration": 1.051},
    "constraints": {"pose": ["x", "y", "z"]},
    "stiffness": {"mode": "perpendicular", "alpha": 10, "space": "xy",
                  "joint": [1200.0, 942.91, 1200.0, 1200.0, 20.0, 1200.0, 891.518]},
    "verify": {"max_axis_error_deg": 1.0}, "solver": {"searches": 1}}


# A timed Panda line, gripper down (5 components held), 0.25 m/s: each waypoint alone holds
# the axis exactly, but near the end the configurations that do move faster than the joints
# may (no corner: the desired axis is the same all along)
FAST_LINE_TASK = {
    "name": "fast-line", "robot": {"name": "panda"},
    "trajectory": {"type": "line", "start": [0.5232, 0.1232, 0.3531], "end": [0.428, -0.1819, 0.2598],
                   "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60, "duration": 1.332},
    "constraints": {"pose": ["x", "y", "z", "rx", "ry"]},
    "stiffness": {"mode": "perpendicular", "alpha": 10, "space": "xy",
                  "joint": [1076.374, 388.428, 612.936, 1200.0, 20.15, 1199.797, 21.842]},
    "verify": {"max_axis_error_deg": 1.0}, "solver": {"searches": 1}}


# A fast Panda arc (position held, 0.14 m/s round 19 cm of a 7 cm radius): each waypoint
# alone holds the axis exactly; the velocity bounds bind over its last 20 waypoints
FAST_ARC_TASK = {
    "name": "fast-arc", "robot": {"name": "panda"},
    "trajectory": {"type": "circle", "center": [0.50636, -0.13543, 0.31532], "radius": 0.07349,
                   "normal": [-0.10626, -0.47189, -0.87523], "start_angle_deg": 95.1481, "sweep_deg": 188.4149,
                   "orientation": {"rpy_deg": [180, 0, 0]}, "samples": 60, "duration": 2.2},
    "constraints": {"pose": ["x", "y", "z"]},
    "stiffness": {"mode": "perpendicular", "alpha": 10, "space": "xy",
                  "joint": [515.331, 96.615, 1017.481, 350.162, 385.019, 20.069, 363.391]},
    "verify": {"max_axis_error_deg": 1.0}, "solver": {"searches": 1}}
