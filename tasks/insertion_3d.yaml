# A 3-D task the paper leaves out: the full stiffness ELLIPSOID (space xyz).
# Inserting a peg along a slanted direction: the major axis of the 3-D ellipsoid must
# follow the motion, which leaves the arm compliant in the two lateral directions.
name: insertion-3d
robot:
  name: panda
  q0: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
trajectory:
  type: line
  start: [0.45, -0.05, 0.35]
  offset: [0.05, 0.10, -0.10]          # m: down and sideways
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 80
  duration: 4.0
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: along
  alpha: 5
  space: xyz                           # 3-D ellipsoid
  joint_bounds: [20, 1200]             # N·m/rad: Eq. 13 chooses Kj for the 3-D task
verify:
  max_axis_error_deg: 1.0
