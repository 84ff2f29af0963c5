"""The sim-mode graph (the plant owns time, lockstep with the controller).

    ros2 launch ehas_bringup sim_graph.launch.py [namespace:=NS] [params_file:=FILE]
        [error_gain:=KI] [error_rate_gain:=KP] [output_gain:=KU] [leakage_opening:=X0]
        [scenario:=NAME_OR_FILE] [log_level:=LEVEL]

``--show-args`` describes the arguments (docs/launch.md). The nodes, their config files and
parameters come from :data:`ehas_bringup.launcher.GRAPH_NODES`, the table that
``scripts/run_sim.sh`` and the tests start the graph from.
"""
from ehas_bringup.graph_launch import graph_description


def generate_launch_description():
    return graph_description('sim')
