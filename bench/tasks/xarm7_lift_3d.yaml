# Benchmark task (issue 5): a timed 3-D lift on the xArm7, the full stiffness ellipsoid
# along the motion, Kj chosen by Eq. 13 over 5 waypoints. Each waypoint alone reaches the
# axis. The greedy sweep from the IK solution stays on a null-space branch that misses it
# by 21–22° all along; the multi-start of `tracks` (and so `dp`) picks one that meets it.
name: xarm7-lift-3d
robot:
  name: xarm7
trajectory:
  type: line
  start: [0.3611, 0.1417, 0.3438]      # m
  offset: [-0.0273, -0.0572, 0.2418]   # m: 25 cm, mostly up
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 60
  duration: 2.849                      # s
constraints:
  pose: [x, y, z, rx, ry]
solver:
  initial_stiffness_waypoints: 5
stiffness:
  mode: along
  alpha: 5
  space: xyz
  joint_bounds: [20, 1200]             # N·m/rad: Eq. 13 chooses Kj
