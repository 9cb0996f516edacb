# A joint stiffness schedule (variable-stiffness actuators, joint-impedance control): the
# planar three-joint arm of planar_3r_urdf.yaml holds the tool's position AND its heading
# (x, y, rz), so no null space is left to turn the stiffness ellipse, and the quarter arc
# turns the motion's direction by 90°. One constant Kj (Eq. 13, then the trajectory method)
# points the ellipse along the arc at one part of it only; Kj chosen at every waypoint
# within joint_bounds, changing at most 400 N·m/rad per second, follows the turn.
name: planar-3r-arc-schedule
robot:
  urdf: robots/planar_3r.urdf
  end_effector: tool
  q0: [-0.6, 1.2, 0.6]                 # rad
trajectory:
  type: circle
  center: [0.35, 0.0, 0.10]            # m, world: the arm's plane is z = 0.1
  radius: 0.08                         # m
  normal: [0, 0, 1]
  start_angle_deg: 90
  sweep_deg: 90
  orientation: {rpy_deg: [0, 0, 120]}  # the tool's heading, held
  samples: 30
  duration: 2.0                        # s
constraints:
  pose: [x, y, rz]
stiffness:
  mode: along
  alpha: 5
  space: xy
  joint_bounds: [10, 300]              # N·m/rad, every joint
  schedule:
    rate_limit: 400                    # N·m/rad per second, every joint (timed path)
verify:
  max_axis_error_deg: 1.0
