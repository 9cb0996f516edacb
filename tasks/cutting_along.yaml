# Tape cutting, major axis ALONG the cut (paper Sec. 3.3, Fig. 6 top, Fig. 7 blue).
# The knife moves along world y on the table; a stiff cutting direction reaches the
# ~10 N cutting force sooner and deviates less from the cut line.
name: cutting-along
robot:
  name: panda
  q0: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]   # rad
trajectory:
  type: line
  start: [0.40, -0.10, 0.30]            # m, world
  offset: [0.0, 0.20, 0.0]             # cut 20 cm along +y
  orientation: {rpy_deg: [180, 0, 0]}  # tool pointing down
  samples: 100
  duration: 5.0                        # s
constraints:
  pose: [x, y, z, rx, ry]              # the knife may turn about its own axis
stiffness:
  mode: along
  alpha: 10
  space: xy
  joint: [1200, 20, 1200, 20, 250, 20, 20]   # N·m/rad, the paper's Kj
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
