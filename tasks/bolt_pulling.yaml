# Pulling a bolt through an aluminium profile (paper Sec. 3.2, Fig. 3–5).
# The Panda moves the bolt along the profile (world y) in a horizontal plane; the
# stiffness ellipse in that plane (space xy) should have its major axis ALONG the
# motion, so the arm pushes the bolt through while staying soft sideways.
name: bolt-pulling
robot:
  name: panda                          # example-robot-data arm; fingers locked by default
  end_effector: panda_hand_tcp
  q0: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]   # rad: start of the baseline IK
trajectory:
  type: line
  start: [0.40, -0.20, 0.40]           # m, world
  end: [0.40, 0.20, 0.40]
  orientation: {rpy_deg: [180, 0, 0]}  # gripper pointing down
  samples: 100
  duration: 6.0                        # s: joint steps stay within the URDF velocity limits
constraints:
  pose: [x, y, z, rx, ry]              # 5 held components; rotation about the tool axis is free
stiffness:
  mode: along                          # major axis along the motion (Eq. 9)
  alpha: 10                            # wanted λmax/λmin (Eq. 11)
  space: xy                            # planar task: 2-D ellipse
  joint: [1200, 20, 1200, 20, 250, 20, 20]   # the paper's Kj [N·m/rad]
verify:
  max_axis_error_deg: 0.1              # the paper reports < 0.1° over the whole path
