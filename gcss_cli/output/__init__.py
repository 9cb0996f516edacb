"""Writers and readers of the output folder: CSV/NPZ, report, plots, recording, ROS 2 export."""
