"""What the launch files share: their arguments and their nodes, made when the launch runs.

Each file in ``launch/`` is one call of :func:`graph_description`. It declares the arguments of
:func:`ehas_bringup.launch_arguments.declared_arguments` with their descriptions
(``ros2 launch ehas_bringup <file> --show-args``); when the launch runs, an ``OpaqueFunction``
checks the values (:func:`~ehas_bringup.launch_arguments.graph_plan`), writes each node's
parameter file into ``parameters/`` of the launch's log directory (beside its logs, so that a
run's parameters can be read afterwards) and returns the nodes. A value that cannot be used stops
the launch before any node starts, with the launch system's one line ``[ERROR] [launch]: Caught
exception in launch (see debug for traceback): <why>`` and exit code 1.

A node that exits while the launch runs stops the launch: the graph does not work without one of
its nodes (without its controller the plant would wait, without its plant the controller would
hold its last command). An exit with an error code is that one line naming the node (its own
refusal is in its output just above), exit code 1.
"""
from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.logging import launch_config
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ehas_bringup.errors import BringupError
from ehas_bringup.launch_arguments import declared_arguments, graph_plan


def graph_description(time_mode='sim', with_plant=True, composed=False, copies=False):
    """The launch description of a graph launch file.

    Parameters
    ----------
    time_mode : str
        ``'sim'`` or ``'realtime'`` (``copies``: the default of its ``time_mode`` argument).
    with_plant : bool
        False: the driver graph (a driver takes the plant's place; realtime mode only).
    composed : bool
        The plant and the controller in one ``lockstep_pair`` process (sim mode only).
    copies : bool
        ``copies.launch.py``: namespaced copies, with the arguments ``copies``, ``time_mode`` and
        ``composed``.

    Returns
    -------
    launch.LaunchDescription
    """
    arguments = declared_arguments(with_plant, copies)
    return LaunchDescription([
        *(DeclareLaunchArgument(argument.name, default_value=argument.default,
                                description=argument.description) for argument in arguments),
        OpaqueFunction(function=_start_graph, args=[[argument.name for argument in arguments],
                                                    time_mode, with_plant, composed])])


def _start_graph(context, names, time_mode, with_plant, composed):
    values = {name: LaunchConfiguration(name).perform(context) for name in names}
    plan = graph_plan(values, time_mode, with_plant, composed)
    files = plan.write_files(Path(launch_config.log_dir) / 'parameters')
    return plan.node_actions(Node, files, on_exit=_graph_node_exited)


def _graph_node_exited(event, context):
    """``on_exit`` of every graph node: a node that ends while the launch runs ends the launch."""
    if context.is_shutdown:
        return None
    if event.returncode != 0:
        raise BringupError(f'{event.action.name} exited with code {event.returncode}: the graph '
                           f'is stopped (the lines of {event.action.name} above say why)')
    return [Shutdown(reason=f'{event.action.name} ended: the graph is stopped')]
