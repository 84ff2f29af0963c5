"""Electro-hydraulic actuator plant (cylinder, servo valve, LuGre friction, Eryilmaz-Wilson internal leakage) and its ROS 2 simulation node."""
