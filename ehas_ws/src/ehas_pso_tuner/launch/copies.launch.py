"""N namespaced copies of the graph (copy1 ... copyN), each with its own /<copy>/clock.

    ros2 launch ehas_pso_tuner copies.launch.py copies:=3 time_mode:=sim

The tuner evaluates particles on several copies at once (graph evaluator, ``namespaces``).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ehas_pso_tuner.launcher import launch_nodes


def _copies(context):
    count = int(LaunchConfiguration('copies').perform(context))
    time_mode = LaunchConfiguration('time_mode').perform(context)
    return [action for k in range(1, count + 1)
            for action in launch_nodes(Node, time_mode, namespace=f'copy{k}')]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('copies', default_value='2', description='number of graph copies'),
        DeclareLaunchArgument('time_mode', default_value='sim', description="'sim' or 'realtime'"),
        OpaqueFunction(function=_copies),
    ])
