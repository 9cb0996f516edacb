"""Why a trajectory misses the axis threshold, and what would help."""
