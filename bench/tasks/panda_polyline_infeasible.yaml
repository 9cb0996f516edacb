# Benchmark task (issue 5): a fast perpendicular polyline on the Panda with a Kj that
# cannot put the major axis across the motion everywhere (infeasible). Per waypoint the
# best reachable axis error averages about 33°, but the best waypoints lie on different
# null-space branches than their neighbours, and the velocity limits (2.3 s for 56 cm)
# keep the trajectory from switching freely. The greedy sweep drifts to 66°; `dp` links
# dense samples of each waypoint's self-motion manifold (sampled.py) over the whole path.
name: panda-polyline-infeasible
robot:
  name: panda
trajectory:
  type: polyline
  points: [[0.5382, 0.0529, 0.4121], [0.412, 0.0175, 0.2893], [0.5691, -0.1027, 0.3014]]  # m
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 60
  duration: 2.294                      # s: the joint velocity bounds bind
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: perpendicular
  alpha: 10
  space: xy
  joint: [57.5, 455.0, 348.3, 33.9, 93.3, 112.1, 304.4]   # N·m/rad
verify:
  max_axis_error_deg: 1.0
