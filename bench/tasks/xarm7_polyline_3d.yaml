# Benchmark task (hard, issue 5): a timed 3-D polyline on the xArm7 with the full
# stiffness ellipsoid along the motion. Kj is the one Eq. 13 chose for it (bounds
# 20..1200), fixed here so every run compares the same problem.
name: xarm7-polyline-3d
robot:
  name: xarm7
trajectory:
  type: polyline
  points: [[0.3540, -0.0971, 0.3689], [0.2227, -0.0547, 0.4747], [0.2505, -0.1267, 0.5767]]
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 60
  duration: 3.0                        # s
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: along
  alpha: 5
  space: xyz
  joint: [150.9, 673.6, 59.8, 542.9, 101.8, 20.0, 383.2]
