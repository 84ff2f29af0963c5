"""Bringup of the EHA graph: launch files, the graph launcher, the run tools and the main job."""
