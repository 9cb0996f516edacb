# A UR5 on the table it works on: a 40 cm line 30 cm above the table, tool pointing down,
# five pose components held (rz free), stiff along the motion. Without the scene the
# optimum puts the elbow below the table at every waypoint.
name: ur5-line-five
robot:
  name: ur5
trajectory:
  type: line
  start: [0.40, -0.20, 0.30]
  end: [0.40, 0.20, 0.30]
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 30
  duration: 4.0
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: along
  alpha: 5
  space: xy
  joint_bounds: [20, 1000]
verify:
  max_axis_error_deg: 1.0
