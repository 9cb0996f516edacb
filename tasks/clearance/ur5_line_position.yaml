# A UR5 on its table: a 30 cm line 25 cm above it, only the position held (three joints
# of null space), stiff across the motion.
name: ur5-line-position
robot:
  name: ur5
trajectory:
  type: line
  start: [0.45, -0.15, 0.25]
  end: [0.45, 0.15, 0.25]
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 30
  duration: 4.0
constraints:
  pose: [x, y, z]
stiffness:
  mode: perpendicular
  alpha: 5
  space: xy
  joint_bounds: [20, 1000]
verify:
  max_axis_error_deg: 1.0
