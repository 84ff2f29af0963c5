"""The graph without the plant: controller and load profile for a real actuator driver
(docs/driver.md; realtime mode).

    ros2 launch ehas_bringup driver_graph.launch.py [namespace:=NS] [params_file:=FILE]
        [error_gain:=KI] [error_rate_gain:=KP] [output_gain:=KU] [scenario:=NAME_OR_FILE]
        [log_level:=LEVEL]

``--show-args`` describes the arguments (docs/launch.md); the nodes come from
:data:`ehas_bringup.launcher.GRAPH_NODES`.
"""
from ehas_bringup.graph_launch import graph_description


def generate_launch_description():
    return graph_description('realtime', with_plant=False)
