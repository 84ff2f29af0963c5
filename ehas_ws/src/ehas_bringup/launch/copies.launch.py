"""N namespaced copies of the graph (copy1 ... copyN), each with its own /<copy>/clock.

    ros2 launch ehas_bringup copies.launch.py copies:=3 time_mode:=sim [composed:=true]

The tuner evaluates particles on several copies at once (graph evaluator, ``namespaces``).
``composed:=true`` (sim mode) runs each copy's plant and controller in one ``lockstep_pair``
process, the sim graph's fast path.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ehas_bringup.launcher import launch_nodes


def _copies(context):
    count = int(LaunchConfiguration('copies').perform(context))
    time_mode = LaunchConfiguration('time_mode').perform(context)
    composed = LaunchConfiguration('composed').perform(context).lower() == 'true'
    return [action for k in range(1, count + 1)
            for action in launch_nodes(Node, time_mode, namespace=f'copy{k}', composed=composed)]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('copies', default_value='2', description='number of graph copies'),
        DeclareLaunchArgument('time_mode', default_value='sim', description="'sim' or 'realtime'"),
        DeclareLaunchArgument('composed', default_value='false',
                              description="'true': plant and controller of each copy in one "
                                          "process (sim mode only)"),
        OpaqueFunction(function=_copies),
    ])
