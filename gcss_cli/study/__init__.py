"""Studies of many solves: where to place the workpiece (Dask)."""
