"""The realtime graph (every node on its own wall-clock timer) in the root namespace.

    ros2 launch ehas_bringup realtime_graph.launch.py

The nodes, their config files and parameters come from :mod:`ehas_bringup.launcher`, the
launcher ``scripts/run_sim.sh`` and the tests use.
"""
from launch import LaunchDescription
from launch_ros.actions import Node

from ehas_bringup.launcher import launch_nodes


def generate_launch_description():
    return LaunchDescription(launch_nodes(Node, 'realtime', with_plant=True))
