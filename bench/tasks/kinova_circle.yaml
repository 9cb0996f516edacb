# A new user's task: a Kinova arm drawing a 3 cm circle with the pen's position held
# (3 joints of null space), the stiffness ellipse along the motion in the circle's plane.
name: kinova-circle
robot:
  name: kinova
trajectory:
  type: circle
  center: [0.085, -0.672, 0.499]       # m: 3 cm from where the end effector is at q0
  radius: 0.03
  normal: [0, 0, 1]
  start_angle_deg: -90
  sweep_deg: 360
  samples: 80
  duration: 8.0
constraints:
  pose: [x, y, z]
stiffness:
  mode: along
  alpha: 10
  space: xy
  joint: [400, 100, 400, 100, 50, 50]
