# Benchmark task (issue 5): a timed Panda polyline across the motion, position held, whose
# second leg nearly reverses the first: at the corner the desired axis (the path's
# central-difference tangent) turns by 19° for one waypoint and back. Each waypoint alone
# reaches the axis. With 30 starts around the trajectory the closest exact pair there
# looked 1.41 step bounds apart; 100 starts find one within a step bound, and dp's
# corner track through it meets the axis. Kj is what Eq. 13 chose for this path
# (bench/feasible_tasks.py, seed 5, --pose x,y,z, task 6), rounded.
name: panda-polyline-reversal
robot:
  name: panda
trajectory:
  type: polyline
  points: [[0.4942, -0.0145, 0.2944], [0.4838, -0.1572, 0.3884], [0.4825, -0.0494, 0.4097]]   # m
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 60
  duration: 2.177                      # s
constraints:
  pose: [x, y, z]
stiffness:
  mode: perpendicular
  alpha: 10
  space: xy
  joint: [296.5, 100.2, 28.9, 368.3, 26.4, 540.1, 20.6]   # N·m/rad
verify:
  max_axis_error_deg: 1.0
