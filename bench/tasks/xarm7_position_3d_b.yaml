# Benchmark task (issue 35): the xArm7 holding only the tool position (x, y, z: a 4-D
# self-motion manifold), the 3-D ellipsoid along a short timed line, Kj by Eq. 13.
# The sweep meets it; with OPENBLAS_NUM_THREADS=2, Eq. 13 chose another Kj before BLAS ran on one
# thread inside every run (joints up to 0.79 rad apart): the reproducibility case.
name: xarm7_position_3d_b
robot:
  name: xarm7
trajectory:
  type: line
  start: [0.1424, 0.3001, 0.3048]      # m
  offset: [0.1411, -0.0741, -0.0252]     # m
  samples: 60
  duration: 5.0                        # s
constraints:
  pose: [x, y, z]
stiffness:
  mode: along
  alpha: 5
  space: xyz
  joint_bounds: [20, 1200]             # N·m/rad: Eq. 13 chooses Kj
