"""Controller-rate trajectories from the optimised waypoints."""
