# A robot from its own URDF (robot.urdf, relative to this file): a planar arm with three
# revolute joints about world z. Holding the tool's position in the plane (x, y) leaves
# one joint of null space to turn the stiffness ellipse; its major axis should point
# ALONG the motion.
name: planar-3r-urdf
robot:
  urdf: robots/planar_3r.urdf
  end_effector: tool                   # a frame of the URDF (a link or a joint)
  q0: [-0.6, 1.2, 0.6]                 # rad, one per joint in URDF order
trajectory:
  type: line
  start: [0.40, -0.10, 0.10]           # m, world: the arm's plane is z = 0.1
  end: [0.40, 0.10, 0.10]
  samples: 30
  duration: 2.0                        # s: joint steps stay within the URDF's velocity limits
constraints:
  pose: [x, y]                         # z is fixed by the arm; rotation about z is free
stiffness:
  mode: along
  alpha: 5
  space: xy
  joint_bounds: [10, 300]              # N·m/rad: the initial-stiffness stage (Eq. 13) chooses Kj
