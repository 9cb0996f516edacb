# A path from a CSV file (trajectory.file, relative to this file): columns t [s], x, y, z [m,
# world], optionally qx, qy, qz, qw (the orientation per waypoint). Each line after the
# header is one waypoint, at its time; here 30 cm along world y in 6 s, starting and
# stopping smoothly (the points are closer together near the ends).
# The Panda holds the gripper down and keeps the ellipse's major axis ALONG the motion.
name: panda-csv-path
robot:
  name: panda
  q0: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]   # rad
trajectory:
  type: csv
  file: paths/panda_line_smooth.csv
  orientation: {rpy_deg: [180, 0, 0]}  # for every waypoint (the CSV has no quaternion columns)
constraints:
  pose: [x, y, z, rx, ry]              # rotation about the tool axis is free
stiffness:
  mode: along
  alpha: 10
  space: xy
  joint: [1200, 20, 1200, 20, 250, 20, 20]   # the paper's Kj [N·m/rad]
