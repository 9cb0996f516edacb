# Benchmark task (hard, issue 5): a timed tilted arc on the Panda, major axis across the
# motion. Greedy drifts onto a poor null-space branch; the per-waypoint bound lies on
# branches that only a switch between tracks reaches. Kj is the one Eq. 13 chose for it
# (bounds 20..1200), fixed here so every run compares the same problem.
name: panda-circle-perpendicular
robot:
  name: panda
trajectory:
  type: circle
  center: [0.467, 0.0893, 0.3884]      # m
  radius: 0.1184
  normal: [-0.0671, -0.3542, 0.9328]
  start_angle_deg: 133.76
  sweep_deg: 134.89
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 60
  duration: 2.658                      # s: the joint velocity bounds bind
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: perpendicular
  alpha: 10
  space: xy
  joint: [125.8, 20.0, 1200.0, 20.0, 1200.0, 1200.0, 363.4]
