# bench/stress.py --seed 35, task 26 (ur5, position held, xz plane), with user-given controller limits:
# the whole-path result's first configuration is far from robot.q0, and the straight approach crosses the mounting plane
constraints:
  pose:
  - x
  - y
  - z
controller:
  acceleration_limit:
  - 10.0
  - 10.0
  - 10.0
  - 10.0
  - 10.0
  - 10.0
  jerk_limit:
  - 5000.0
  - 5000.0
  - 5000.0
  - 5000.0
  - 5000.0
  - 5000.0
name: stress-026-ur5
robot:
  name: ur5
stiffness:
  alpha: 10
  joint:
  - 82.8
  - 940.0
  - 64.4
  - 20.6
  - 20.6
  - 305.7
  mode: perpendicular
  space: xz
trajectory:
  duration: 1.951
  orientation:
    rpy_deg:
    - 49.635
    - -35.093
    - -5.852
  points:
  - - -0.0281
    - -0.4498
    - 0.628
  - - -0.0139
    - -0.4192
    - 0.5511
  - - -0.0699
    - -0.4906
    - 0.6218
  - - -0.0073
    - -0.4842
    - 0.57
  samples: 23
  type: polyline
verify:
  max_axis_error_deg: 1.0
