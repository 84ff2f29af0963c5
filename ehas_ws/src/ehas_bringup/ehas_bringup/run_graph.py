"""Start the node graph (controller, load profile, plant), each in its own process, until Ctrl-C.

The command behind ``scripts/run_sim.sh`` (``ros2 run ehas_bringup run_graph``); it starts the
graph through :func:`ehas_bringup.launcher.start_graph`, as the tests and the demo do. Each
node's log goes to ``DIR/<node>_node.log`` (default :func:`default_log_dir`, printed) and to the
terminal, prefixed with the node name.
Ctrl-C (or SIGTERM) stops the controller first (it publishes 0 V), then the load profile and
the plant, each by its PID. ``--episode`` resets the graph, runs one episode, prints its result
and exits (status 0 if it completed); with ``--record FILE`` it also writes the episode's live
log to FILE (the MCAP recording the graph client takes, ``GraphEpisode.write_log``: what
``scripts/identify`` reads). ``--no-plant`` starts only the controller and the load
profile (realtime mode), for a real actuator driver (docs/driver.md). ``--pin-cpu`` runs the
plant and the controller on one CPU; ``auto`` does so in sim mode; the default, ``none``, pins
nothing (faster on the events executor, docs/performance-log.md). ``--composed`` (sim mode)
runs the plant and the controller in one ``lockstep_pair`` process, the sim graph's fast path.
"""
import argparse
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path

import yaml

from ehas_bringup import launcher
from ehas_bringup.errors import BringupError
from ehas_graph.errors import GraphSetupError
from ehas_graph.runtime import stop_signals
from ehas_pso_tuner.errors import GraphError, TunerError, check_real

PROG = 'run_graph'
#: Its line for each node it started, as a caller that follows its output reads it: name, pid.
STARTED = re.compile(rf'{PROG}: started (\w+) \(pid (\d+),')
EXIT_CODES = ('exit codes: 0 success, 1 the episode failed or a node stopped, 2 bad options (also '
              'a value a node refuses at start), 128 + N after signal N')
#: Exit code of a node that refused its configuration (ehas_graph.runtime.run_node).
NODE_REFUSED = 1
#: Longest wait for the graph's services and endpoints after the nodes started, s.
STARTUP_TIMEOUT = 60.0
#: Node names in start order.
NODE_NAMES = tuple(node.name for node in launcher.GRAPH_NODES)
#: Shortcut options: option -> (node, parameter).
SHORTCUTS = {'x0': ('plant', 'leakage_opening'), 'ki': ('fuzzy_controller', 'error_gain'),
             'kp': ('fuzzy_controller', 'error_rate_gain'),
             'ku': ('fuzzy_controller', 'output_gain')}


def default_log_dir():
    """A new per-user log directory, outside any checkout: ``<state>/ehas/run_graph/<time>-<pid>``.

    ``<state>`` is ``$XDG_STATE_HOME`` if it is an absolute path, else ``~/.local/state`` (the
    XDG base directory rules); the process id keeps two runs of one second apart.
    """
    state = os.environ.get('XDG_STATE_HOME', '')
    if not os.path.isabs(state):
        state = os.path.join(os.path.expanduser('~'), '.local', 'state')
    return Path(state) / 'ehas' / 'run_graph' / f"{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"


def _parser():
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0],
                                     epilog=EXIT_CODES)
    parser.add_argument('--mode', choices=('sim', 'realtime'), default='sim')
    for option, (node, name) in SHORTCUTS.items():
        parser.add_argument(f'--{option}', type=float, help=f'{node} {name}')
    parser.add_argument('--scenario', help="'excavator' or a CSV/YAML duty cycle")
    parser.add_argument('--duration', type=float, help='episode length (s)')
    parser.add_argument('--log-dir', type=Path, default=default_log_dir(),
                        help='node logs (default: a new directory under $XDG_STATE_HOME/ehas/'
                             'run_graph, ~/.local/state without it)')
    parser.add_argument('--namespace', default='')
    parser.add_argument('--episode', action='store_true', help='run one episode and exit')
    parser.add_argument('--record', type=Path, metavar='FILE',
                        help="with --episode: write the episode's MCAP log to FILE")
    parser.add_argument('--no-plant', action='store_true', help='a driver replaces the plant')
    parser.add_argument('--pin-cpu', default='none', help='CPU, auto or none (default)')
    parser.add_argument('--composed', action='store_true',
                        help='sim mode: plant and controller in one process (the fast path)')
    parser.add_argument('-p', dest='assignments', action='append', default=[],
                        metavar='NODE:NAME:=VALUE', help='a parameter of one node')
    return parser


def _pin_cpu(value):
    if value in ('auto', 'none'):
        return {'auto': 'auto', 'none': None}[value]
    if value.isdigit() and int(value) in os.sched_getaffinity(0):
        return int(value)
    raise BringupError(f'--pin-cpu {value}: use auto, none or a CPU number this machine allows '
                     f'(see nproc)')


def _overrides(args):
    overrides = {node: {} for node in NODE_NAMES}
    # A parameter file cannot hold a non-finite number; ranges are the nodes' to check.
    for option, (node, name) in SHORTCUTS.items():
        if getattr(args, option) is not None:
            overrides[node][name] = check_real(f'--{option}', getattr(args, option))
    if args.scenario is not None:
        overrides['load_profile']['scenario'] = args.scenario
    if args.duration is not None:
        overrides['load_profile' if args.no_plant else 'plant'][
            'duration' if args.no_plant else 'episode_duration'] = check_real('--duration',
                                                                              args.duration)
    for assignment in args.assignments:
        node, _, rest = assignment.partition(':')
        name, _, value = rest.partition(':=')
        if node not in NODE_NAMES or not name or not value:
            raise BringupError(f'-p {assignment}: use NODE:NAME:=VALUE with NODE one of '
                             f'{list(NODE_NAMES)}')
        # As rcl reads a value given on the command line: YAML.
        overrides[node][name] = yaml.safe_load(value)
    return overrides


def _follow(name, process, stop):
    """Copy ``process``'s log to stdout, each line prefixed with ``[name]``."""
    with open(process.log_path, 'r', errors='replace') as log:
        while True:
            line = log.readline()
            if line:
                print(f'[{name}] {line}', end='', flush=True)
            elif stop.is_set():
                return
            else:
                time.sleep(0.05)


class NodeStopped(BringupError):
    """A node of the graph ended while the graph should run; ``exit_code`` is run_graph's."""

    def __init__(self, message, exit_code):
        super().__init__(message)
        self.exit_code = exit_code


def _check_running(processes):
    """Raise :class:`NodeStopped` for the first of ``processes`` that has ended."""
    for process in processes:
        if not process.is_running():
            code = process.popen.returncode
            lines = process.read_log().strip().splitlines()
            refused = code == NODE_REFUSED
            raise NodeStopped(
                f'{process.description} stopped (exit status {code})'
                + (' refusing its configuration' if refused else '')
                + f': {lines[-1] if lines else "no output"}', 2 if refused else 1)


def _wait_for_graph(client, processes, timeout):
    # In short rounds, so that a node that refuses its configuration ends the wait at once.
    deadline = time.monotonic() + timeout
    while True:
        try:
            client.wait_for_graph(timeout=max(min(2.0, deadline - time.monotonic()), 0.1))
            return
        except GraphError:
            _check_running(processes)
            if time.monotonic() >= deadline:
                raise


def _write_record(result, path, argv):
    try:
        result.write_log(path, {'label': 'run_graph --episode',
                                'command_line': ' '.join([PROG] + list(argv))})
    except (GraphError, OSError) as exc:
        print(f'{PROG}: the episode log was not written: {exc}', file=sys.stderr, flush=True)
        return False
    print(f'{PROG}: episode log written to {path}', flush=True)
    return True


def _run_episode(namespace, with_plant, processes, record=None, argv=()):
    import rclpy
    from ehas_pso_tuner.graph.client import GraphClient
    rclpy.init()
    node = rclpy.create_node('run_graph_episode')
    try:
        client = GraphClient(node, namespace=namespace, with_plant=with_plant)
        _wait_for_graph(client, processes, STARTUP_TIMEOUT)
        result = client.run_episode()
        print(f'{PROG}: {result.summary()}', flush=True)
        if record is not None and not _write_record(result, record, argv):
            return 1
        return 0 if result.ok else 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv=None):
    """Start the graph; return the exit code (:data:`EXIT_CODES`)."""
    args = _parser().parse_args(argv)
    try:
        if args.record is not None and not args.episode:
            raise BringupError(f'--record {args.record}: only with --episode (the log of the '
                               f'one episode run)')
        pin_cpu = _pin_cpu(args.pin_cpu)
        overrides = _overrides(args)
        launcher.check_time_mode(args.mode, not args.no_plant, args.composed)
    except TunerError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    stop = threading.Event()
    processes, followers = [], []
    status = 0
    try:
        with stop_signals():
            if pin_cpu == 'auto':
                pin_cpu = launcher.lockstep_cpu() if args.mode == 'sim' else None
            if pin_cpu is not None:
                print(f'{PROG}: plant and fuzzy_controller on CPU {pin_cpu}', flush=True)
            # The caller's ROS environment (domain, discovery range): the graph is for its user.
            env = {key: value for key, value in os.environ.items()
                   if key != '_ROS_WHEELS_BOOTSTRAP_COMPLETE'}
            print(f'{PROG}: node logs in {args.log_dir}', flush=True)
            processes = launcher.start_graph(
                args.log_dir, args.namespace, env=env, time_mode=args.mode, pin_cpu=pin_cpu,
                with_plant=not args.no_plant, controller=overrides['fuzzy_controller'],
                load_profile=overrides['load_profile'], plant=overrides['plant'],
                composed=args.composed)
            names = NODE_NAMES if not args.composed else (
                *(node.name for node in launcher.GRAPH_NODES if not node.lockstep),
                launcher.LOCKSTEP_PAIR[1])
            for name, process in zip(names, processes):
                print(f'{PROG}: started {name} (pid {process.pid}, log {process.log_path})',
                      flush=True)
                followers.append(threading.Thread(target=_follow, args=(name, process, stop),
                                                  daemon=True))
                followers[-1].start()
            if args.episode:
                status = _run_episode(args.namespace, not args.no_plant, processes,
                                      args.record, sys.argv[1:] if argv is None else argv)
            else:
                print(f'{PROG}: graph running in {args.mode} mode; Ctrl-C stops it', flush=True)
                while all(process.is_running() for process in processes):
                    time.sleep(0.2)
                _check_running(processes)
    except KeyboardInterrupt as interrupt:
        signum = interrupt.args[0] if interrupt.args else signal.SIGINT
        status = 128 + signum
    except NodeStopped as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        status = exc.exit_code
    except (GraphError, GraphSetupError) as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        status = 1
    finally:
        # The nodes are stopped in order: a second Ctrl-C must not cut that short.
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)
        launcher.stop_all(processes)
        stop.set()
        for follower in followers:
            follower.join(timeout=2.0)
        print(f'{PROG}: all nodes stopped (logs in {args.log_dir})', flush=True)
    return status


if __name__ == '__main__':
    sys.exit(main())
