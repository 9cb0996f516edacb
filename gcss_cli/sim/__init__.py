"""MuJoCo simulation of an output folder."""
