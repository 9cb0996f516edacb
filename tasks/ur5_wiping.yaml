# A non-Panda arm: the 6-joint UR5 wiping along a circular arc in a horizontal plane.
# Holding only the position (x, y, z) leaves 3 joints of null space to turn the
# stiffness ellipse; the major axis should stay ACROSS the motion (press sideways).
name: ur5-wiping
robot:
  name: ur5                            # end effector tool0, q0 from gcss's defaults
trajectory:
  type: circle
  center: [0.45, 0.10, 0.30]           # m
  radius: 0.08
  normal: [0, 0, 1]
  start_angle_deg: -60
  sweep_deg: 120
  samples: 60
  duration: 4.0
constraints:
  pose: [x, y, z]
solver:
  initial_stiffness_waypoints: 5       # Eq. 13 over 5 evenly spaced waypoints instead of 3:
                                       # on this arc 3 gave a Kj that misses the axis near the end
stiffness:
  mode: perpendicular
  alpha: 5
  space: xy
  joint_bounds: [20, 1000]             # N·m/rad: Eq. 13 chooses Kj
verify:
  max_axis_error_deg: 1.0
