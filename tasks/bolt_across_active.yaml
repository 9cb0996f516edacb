# The bolt path of tasks/bolt_pulling.yaml with the major axis ACROSS the motion, the paper's
# Kj (made for `along`) and no duration: the null space and this Kj alone cannot turn the
# ellipse (the passive shaping misses by about 30° on average). `stiffness.active` asks for
# the least Cartesian stiffness a Cartesian impedance controller would add at each waypoint
# so that the total (passive + active) has its major axis across the motion with
# λmax/λmin ≥ α (docs/method.md, "Active stiffness"); report.json compares the effort along
# the optimised trajectory with the effort along the baseline IK.
name: bolt-across-active
robot:
  name: panda
  end_effector: panda_hand_tcp
  q0: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]   # rad: start of the baseline IK
trajectory:
  type: line
  start: [0.45, -0.20, 0.30]           # m, world
  end: [0.45, 0.20, 0.30]
  orientation: {rpy_deg: [180, 0, 0]}  # gripper pointing down
  samples: 30                          # 100 in tasks/bolt_pulling.yaml; 30 keeps the example quick
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: perpendicular                  # major axis across the motion (Eq. 10)
  alpha: 10
  space: xy
  joint: [1200, 20, 1200, 20, 250, 20, 20]   # the paper's Kj [N·m/rad]
  active:
    kind: cartesian                    # a stiffness on the end-effector position [N/m]
    max_eigenvalue: 30000              # N/m: the most the controller may add in any direction
verify:
  max_axis_error_deg: 1.0
