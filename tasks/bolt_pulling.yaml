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
  start: [0.45, -0.20, 0.30]           # m, world
  end: [0.45, 0.20, 0.30]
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
# `gcss simulate DIR` (MuJoCo, paper Fig. 5): the profile is a rigid slot along the first
# 2/3 of the path, rotated 7° about its start (the paper's disturbance); the bolt then
# leaves it into free space. Above 20 N of (10 ms low-passed) interaction force the robot
# stops like the Panda's collision reflex (libfranka's example threshold).
simulate:
  slot:
    angle_deg: 7
    clearance: 0.001                   # m each side of the 4 mm bolt
    friction: 0.3
  force_limit: 20                      # N
