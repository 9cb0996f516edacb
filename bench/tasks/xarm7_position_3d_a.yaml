# Benchmark task (issue 35): the xArm7 holding only the tool position (x, y, z: a 4-D
# self-motion manifold), the 3-D ellipsoid along a short timed line, Kj by Eq. 13.
# The sweep from the IK solution misses (1.6° at most); one started where the axis is held exactly at waypoint 0 meets it.
name: xarm7_position_3d_a
robot:
  name: xarm7
trajectory:
  type: line
  start: [0.1872, -0.2613, 0.2106]      # m
  offset: [0.0162, 0.136, 0.0911]     # m
  samples: 60
  duration: 5.0                        # s
constraints:
  pose: [x, y, z]
stiffness:
  mode: along
  alpha: 5
  space: xyz
  joint_bounds: [20, 1200]             # N·m/rad: Eq. 13 chooses Kj
