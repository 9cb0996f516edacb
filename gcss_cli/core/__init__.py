"""One waypoint's problem and solver, the sweep along the path, and the stages around it (baseline IK, Eq. 13, verify)."""
