"""ROS 2 executable ``lockstep_pair``: the sim graph's plant and controller in one process.

The sim graph's fast path. In sim mode the plant and the controller alternate strictly (state
out, command back), so every control period crosses the process boundary twice: a Fast DDS
shared-memory delivery and two thread wake-ups per hop. Composed in one process on one events
executor, Fast DDS delivers intra-process and the answer runs in the same thread: a shorter
lockstep period with the same nodes, topics, parameters, services and last words
(``scripts/bench.sh graph_lockstep``, docs/performance-log.md). ``ros2 param set /plant ...``
and ``/fuzzy_controller ...`` work as with separate processes; the load profile stays a node
of its own, and recorders see every message as before.

Sim mode only: in realtime mode the controller is the safety-relevant loop and runs in its own
process (its own scheduling, its own watchdog against a stalled plant or driver). Each node
gets its own parameter files: the packages' config files have ``/**`` sections, which in one
process would apply to both nodes, so a process-wide ``--params-file`` is refused. Run with::

    python -m ehas_bringup.lockstep_pair \\
        --fuzzy-controller-params-file ehas_ws/src/ehas_fuzzy_controller/config/fuzzy_controller_node.yaml \\
        --plant-params-file ehas_ws/src/ehas_plant/config/plant_node.yaml \\
        [--ros-args -r __ns:=/g1 -r /clock:=/g1/clock]

``ehas_bringup.launcher.start_graph(composed=True)``, ``scripts/run_sim.sh --composed`` and
``launch/sim_composed.launch.py`` start it; ``--help`` lists the options and both nodes'
parameters as they declare them (:mod:`ehas_graph.node_help`).
"""
import argparse
import functools
import sys
import textwrap

from ehas_fuzzy_controller import controller_node
from ehas_fuzzy_controller.errors import FuzzyControllerError
from ehas_graph import contract
from ehas_graph.node_help import help_context, help_requested, parameters_text
from ehas_graph.runtime import HostedNode, run_nodes
from ehas_plant import plant_node
from ehas_plant.errors import PlantError
from ehas_bringup.errors import BringupError
from ehas_bringup.launcher import GRAPH_NODES

PROG = 'lockstep_pair'
#: Node name -> (node class, its last words, its --help usage); the nodes are made in the order
#: of launcher.GRAPH_NODES (and say their last words in it: the controller's 0 V first).
NODE_TYPES = {
    contract.CONTROLLER: (controller_node.FuzzyControllerNode, controller_node.last_words,
                          controller_node.USAGE),
    contract.PLANT: (plant_node.PlantNode, plant_node.last_words, plant_node.USAGE)}
PAIR = tuple(node for node in GRAPH_NODES if node.lockstep)


def _parser():
    configs = '\n'.join(f'  {node.pair_option} {NODE_TYPES[node.name][2].config_path()}'
                        for node in PAIR)
    parser = argparse.ArgumentParser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
        usage=f'{PROG} [--help] ' + ' '.join(f'{node.pair_option} FILE' for node in PAIR)
        + ' [--ros-args -r __ns:=/NS -r /clock:=/NS/clock]',
        description=textwrap.fill(
            "The sim graph's plant and controller in one process (sim mode only): the same "
            'nodes, topics, parameters and services as in their own processes, a shorter '
            'lockstep period. Each node takes its parameter files through its own option (a '
            'process-wide --params-file would apply to both).', 100),
        epilog=f"Each node's config file first:\n{configs}\nDocumentation: docs/interfaces.md "
               '("The composed lockstep pair"), docs/launch.md (sim_composed.launch.py).')
    for node in PAIR:
        parser.add_argument(node.pair_option, dest=node.name, action='append', default=[],
                            metavar='FILE', help=f'parameter file of {node.name} (repeatable; '
                                                 f'later files win)')
    return parser


def print_help():
    """``--help``: the options, then each node's parameters as it declares them; return 0."""
    sections = [_parser().format_help().rstrip()]
    with help_context(PROG):
        for node in PAIR:
            node_type, _, usage = NODE_TYPES[node.name]
            config = usage.config_path()
            made = node_type(cli_args=['--ros-args', '--params-file', str(config)])
            try:
                sections.append(parameters_text(made, config))
            finally:
                made.destroy_node()
    print('\n\n'.join(sections))
    return 0


def process_wide_rule(argv):
    """The first ROS argument of command line ``argv`` that would apply to both nodes, or None.

    A ``--params-file``, a ``-p NAME:=VALUE`` without a node name and a ``__node:=`` remap apply
    to every node of the process.
    """
    for flag, rule in zip(argv, argv[1:] + ['']):
        if flag == '--params-file':
            return f'{flag} {rule}'
        if flag in ('-p', '--param') and ':' not in rule.split(':=', 1)[0]:
            return f'{flag} {rule}'
        if flag in ('-r', '--remap') and rule.split(':=', 1)[0] in ('__node', '__name'):
            return f'{flag} {rule}'
    return None


def make_sim_node(node_type, node_args):
    """``node_type(cli_args=node_args)``, refused unless it runs in sim mode.

    Raises
    ------
    BringupError
        If the node's ``time_mode`` is not ``'sim'``.
    """
    node = node_type(cli_args=node_args)
    if node.mode.time_mode != 'sim':
        name = node.get_name()
        node.destroy_node()
        raise BringupError(
            f'{name}: time_mode {node.mode.time_mode!r} is not allowed in the lockstep pair: it '
            f'runs sim mode only; start the nodes in their own processes for realtime mode '
            f'(scripts/run_sim.sh --mode realtime)')
    return node


def main(args=None):
    """Run the controller and the plant in this process until SIGINT/SIGTERM; return the exit
    status (0; 1 after a configuration error, one line on stderr; 2 for bad options)."""
    from rclpy.utilities import remove_ros_args
    argv = sys.argv if args is None else args
    if help_requested(list(argv)):
        return print_help()
    # Before rcl parses the ROS arguments: it would refuse a missing file with a traceback.
    shared = process_wide_rule(list(argv))
    if shared is not None:
        print(f'{PROG}: {shared} would apply to both nodes of the process: give each node its '
              f'files with ' + ' and '.join(node.pair_option for node in PAIR), file=sys.stderr)
        return 1
    options = _parser().parse_args(remove_ros_args(argv)[1:])
    hosted = []
    for node in PAIR:
        node_type, on_shutdown, _ = NODE_TYPES[node.name]
        node_args = ['--ros-args']
        for path in getattr(options, node.name):
            node_args += ['--params-file', path]
        hosted.append(HostedNode(functools.partial(make_sim_node, node_type, node_args),
                                 on_shutdown, node_args))
    return run_nodes(PROG, hosted, (FuzzyControllerError, PlantError, BringupError), args)


if __name__ == '__main__':
    sys.exit(main())
