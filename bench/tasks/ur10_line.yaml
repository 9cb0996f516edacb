# A new user's task: a UR10 pressing across a timed straight wipe, tool pointing down.
name: ur10-line
robot:
  name: ur10
trajectory:
  type: line
  start: [0.8, -0.2, 0.4]
  end: [0.8, 0.3, 0.4]
  orientation: {rpy_deg: [180, 0, -90]}
  samples: 60
  duration: 3.0
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: perpendicular
  alpha: 10
  space: xy
  joint: [800, 800, 400, 100, 100, 50]
