"""The robot model and the stiffness ellipse: Pinocchio, batched kinematics, Eq. 2-11."""
