"""Accelerated PSO tuner of the fuzzy PI scaling factors (ITAE), ROS-free closed-loop episodes, MCAP recording/replay/analysis and command-line tools."""
