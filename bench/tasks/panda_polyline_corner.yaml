# Benchmark task (issue 5): a timed Panda polyline across the motion, position held, with
# a 106° corner, at 0.25 m/s. Each waypoint alone reaches the axis (bound 0). The axis
# has to turn by 106° within two waypoints (27 ms each), faster than the joints may
# move on any elongated ellipse: a trajectory that meets it there makes the ellipse
# nearly round just before the corner (λmax/λmin down to 1.04) and turns the axis
# through it. Kj is what Eq. 13 chose for this path (bench/feasible_tasks.py, seed 5,
# --pose x,y,z, task 0), rounded.
name: panda-polyline-corner
robot:
  name: panda
trajectory:
  type: polyline
  points: [[0.5232, 0.1232, 0.3531], [0.3986, -0.1784, 0.3267], [0.428, -0.1819, 0.2598]]   # m
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 60
  duration: 1.603                      # s
constraints:
  pose: [x, y, z]
stiffness:
  mode: perpendicular
  alpha: 10
  space: xy
  joint: [328.1, 1200.0, 75.3, 1200.0, 20.0, 1200.0, 227.5]   # N·m/rad
verify:
  max_axis_error_deg: 1.0
