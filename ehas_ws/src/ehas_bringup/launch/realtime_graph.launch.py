"""The realtime graph (every node on its own wall-clock timer).

    ros2 launch ehas_bringup realtime_graph.launch.py [the arguments of sim_graph.launch.py]

``--show-args`` describes the arguments (docs/launch.md); the nodes come from
:data:`ehas_bringup.launcher.GRAPH_NODES`.
"""
from ehas_bringup.graph_launch import graph_description


def generate_launch_description():
    return graph_description('realtime')
