"""The trajectory method: global search over the self-motion manifolds and the whole-path problem."""
