# A new user's task: a Panda following a recorded 50-waypoint path (CSV: t, x, y, z), gripper
# down, the stiffness ellipse along the motion in the horizontal plane.
name: panda-csv
robot:
  name: panda
  q0: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
trajectory:
  type: csv
  file: panda_path.csv
  orientation: {rpy_deg: [180, 0, 0]}
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: along
  alpha: 10
  space: xy
  joint: [1200, 20, 1200, 20, 250, 20, 20]
