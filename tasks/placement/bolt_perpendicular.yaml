# Where to clamp the profile so that a perpendicular bolt task can be met: a placement
# study (`gcss place`) on the bolt pulling path of the paper (Sec. 3.2) with the stiffness
# ellipse's major axis ACROSS the motion and the paper's Kj, tuned for the along task.
# At the task's own placement no trajectory gets close (the paper's limitation); the study
# moves the path over 100 placements and reports which of them meet the threshold.
# It lives in tasks/placement/: at its own placement `gcss optimize` fails on purpose, and
# every tasks/*.yaml is expected to pass.
name: bolt-perpendicular
robot:
  name: panda
  end_effector: panda_hand_tcp
  q0: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]   # rad: start of the baseline IK
trajectory:
  type: line
  start: [0.45, -0.20, 0.30]           # m, world
  end: [0.45, 0.20, 0.30]
  orientation: {rpy_deg: [180, 0, 0]}  # gripper pointing down
  samples: 100
  duration: 6.0                        # s
constraints:
  pose: [x, y, z, rx, ry]              # rotation about the tool axis is free
stiffness:
  mode: perpendicular                  # major axis across the motion
  alpha: 10
  space: xy
  joint: [1200, 20, 1200, 20, 250, 20, 20]   # the paper's Kj [N·m/rad] (chosen for the along task)
verify:
  max_axis_error_deg: 0.1
placement:
  x: {min: -0.1, max: 0.1, step: 0.05}     # offsets [m], world
  y: {min: -0.1, max: 0.1, step: 0.05}
  rotation_deg: [0, 30, 60, 90]            # about the vertical through the path's centre [deg]
