"""N namespaced copies of the graph (copy1 ... copyN), each with its own /<copy>/clock.

    ros2 launch ehas_bringup copies.launch.py copies:=3 time_mode:=sim [composed:=true]
        [the arguments of sim_graph.launch.py; namespace:=NS gives /NS/copy1 ...]

The tuner evaluates particles on several copies at once (graph evaluator, ``namespaces``).
``composed:=true`` (sim mode) runs each copy's plant and controller in one ``lockstep_pair``
process, the sim graph's fast path. The arguments: ``--show-args``, docs/launch.md.
"""
from ehas_bringup.graph_launch import graph_description


def generate_launch_description():
    return graph_description(copies=True)
