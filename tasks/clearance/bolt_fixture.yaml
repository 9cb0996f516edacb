# The bolt pulling of tasks/bolt_pulling.yaml beside a fixture: an 8 cm block where the
# unconstrained optimum swings the elbow early in the pull (through the block). With the
# block in the scene the elbow passes it at the clearance margin, and the report names
# the pair that binds and what it costs in axis error.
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
      box: [0.08, 0.08, 0.08]  # m, full edge lengths
      position: [0.0, 0.25, 0.65]
verify:
  max_axis_error_deg: 1.0
