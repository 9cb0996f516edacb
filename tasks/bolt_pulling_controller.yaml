# The bolt example (bolt_pulling.yaml) without a duration, played by a controller: gcss
# times the optimised waypoints itself (toppra, time-optimal under the Panda's limits, rest to
# rest), adds a move from q0 to the first waypoint, and writes controller.csv at 1 kHz.
# See docs/controller.md.
name: bolt-pulling-controller
robot:
  name: panda
  end_effector: panda_hand_tcp
  q0: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]   # rad: where the arm is; the approach starts here
trajectory:
  type: line
  start: [0.45, -0.20, 0.30]           # m, world
  end: [0.45, 0.20, 0.30]
  orientation: {rpy_deg: [180, 0, 0]}  # gripper pointing down
  samples: 100                         # untimed: no duration
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: along
  alpha: 10
  space: xy
  joint: [1200, 20, 1200, 20, 250, 20, 20]   # the paper's Kj [N·m/rad]
verify:
  max_axis_error_deg: 0.1
controller: {}                         # every default: 1000 Hz, libfranka's accelerations, URDF velocities
