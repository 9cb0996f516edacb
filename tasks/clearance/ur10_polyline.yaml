# A UR10 on its table along a corner 30 cm above it, five pose components held, stiff
# across the motion. example-robot-data ships no UR10 SRDF: self-collision is not checked
# unless scene.srdf names one.
name: ur10-polyline
robot:
  name: ur10
trajectory:
  type: polyline
  points: [[0.60, -0.30, 0.30], [0.60, 0.10, 0.30], [0.85, 0.10, 0.30]]
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 30
  duration: 6.0
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: perpendicular
  alpha: 5
  space: xy
  joint_bounds: [20, 1000]
verify:
  max_axis_error_deg: 1.0
