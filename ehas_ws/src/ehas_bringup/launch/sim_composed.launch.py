"""The sim-mode graph with its fast path: the plant and the controller in one process.

    ros2 launch ehas_bringup sim_composed.launch.py [the arguments of sim_graph.launch.py]

The load profile runs as its own node; the plant and the controller run in one
``lockstep_pair`` process (:mod:`ehas_bringup.lockstep_pair`), each with its own parameter
files. The nodes, topics, parameters and services are those of ``sim_graph.launch.py``
(docs/launch.md).
"""
from ehas_bringup.graph_launch import graph_description


def generate_launch_description():
    return graph_description('sim', composed=True)
