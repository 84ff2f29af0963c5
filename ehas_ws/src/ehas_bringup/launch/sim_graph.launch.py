"""The sim-mode graph (plant owns time, lockstep with the controller) in the root namespace.

    ros2 launch ehas_bringup sim_graph.launch.py

The nodes, their config files and parameters come from :mod:`ehas_bringup.launcher`, the
launcher ``scripts/run_sim.sh`` and the tests use.
"""
from launch import LaunchDescription
from launch_ros.actions import Node

from ehas_bringup.launcher import launch_nodes


def generate_launch_description():
    return LaunchDescription(launch_nodes(Node, 'sim', with_plant=True))
