# The bolt pulling of tasks/bolt_pulling.yaml beside a fixture: a 10 cm block where the
# unconstrained optimum swings the elbow at the start of the pull (through it by 4 cm).
# With the block in the scene the elbow passes it at the clearance margin, and the
# report names the pair that binds (panda_link4–fixture).
name: bolt-fixture
robot:
  name: panda
  q0: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
trajectory:
  type: line
  start: [0.45, -0.20, 0.30]
  end: [0.45, 0.20, 0.30]
  orientation: {rpy_deg: [180, 0, 0]}
  samples: 100
  duration: 6.0
constraints:
  pose: [x, y, z, rx, ry]
stiffness:
  mode: along
  alpha: 10
  space: xy
  joint: [1200, 20, 1200, 20, 250, 20, 20]
scene:
  margin: 0.01                 # m
  obstacles:
    - name: fixture
      box: [0.10, 0.10, 0.10]  # m, full edge lengths
      position: [0.13, 0.22, 0.62]
verify:
  max_axis_error_deg: 1.0
