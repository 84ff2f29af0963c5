"""Excavator scenario: reference trajectory and variable load profile (parametric or from a CSV/YAML duty cycle) and its ROS 2 node."""
