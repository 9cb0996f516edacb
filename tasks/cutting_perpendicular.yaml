# The same cut with the major axis PERPENDICULAR to it (paper Fig. 6 bottom, Fig. 7 orange).
# No Kj is given: the initial-stiffness stage (Sec. 2.3, Eq. 13) chooses one within the
# bounds, minimising f(first) + f(middle) + f(last) with the configurations free.
name: cutting-perpendicular
robot:
  name: panda
  q0: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
trajectory:
  type: line
  start: [0.40, -0.10, 0.30]
  offset: [0.0, 0.20, 0.0]
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 100
  duration: 5.0
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: perpendicular                  # major axis across the motion (Eq. 10)
  alpha: 10
  space: xy
  joint_bounds: [20, 1200]             # N·m/rad, the same range for every joint
verify:
  max_axis_error_deg: 1.0
# `gcss simulate DIR` (MuJoCo, paper Fig. 7): the tape resists the knife with ~10 N along
# the cut while it moves (from 0.5 s to the end of the 5 s cut), then it is cut through.
simulate:
  disturbances:
    - force: [-10.0, 0.0, 0.0]         # N in path axes (along, lateral, normal): against the motion
      frame: path
      start: 0.5                       # s
      end: 5.0
