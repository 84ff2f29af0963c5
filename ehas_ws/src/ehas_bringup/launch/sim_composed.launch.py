"""The sim-mode graph with its fast path: plant and controller composed in one process.

    ros2 launch ehas_bringup sim_composed.launch.py

The load profile runs as its own node; the plant and the controller run in one
``lockstep_pair`` process (:mod:`ehas_bringup.lockstep_pair`), each with its config file.
The nodes, topics, parameters and services are those of ``sim_graph.launch.py``.
"""
from launch import LaunchDescription
from launch_ros.actions import Node

from ehas_bringup.launcher import launch_nodes


def generate_launch_description():
    return LaunchDescription(launch_nodes(Node, 'sim', composed=True))
