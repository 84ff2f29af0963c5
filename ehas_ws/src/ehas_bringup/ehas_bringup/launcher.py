"""The one launcher of the node graph: its nodes, and their start as isolated child processes.

:data:`GRAPH_NODES` and :func:`node_parameters` / :func:`ehas_graph.contract.clock_remappings`
say what a graph copy is; :func:`start_graph` starts it (the tests, ``demo``, the benchmarks and
``scripts/run_sim.sh`` through ``ehas_bringup.run_graph``), and the launch files in ``launch/``
build their launch_ros ``Node`` actions from the same table (:mod:`ehas_bringup.launch_arguments`).
Every process started here runs in an isolated ROS environment (its own ``ROS_DOMAIN_ID``,
discovery limited to localhost) so that parallel test runs and other ROS graphs on the machine
never see each other, and every process is stopped by its PID, never by name: other ROS processes
of other users may be running on the same host.
"""
import atexit
import dataclasses
import importlib
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from ehas_bringup.errors import BringupError
from ehas_graph import contract, parameter_files
from ehas_graph.contract import TIME_MODES, clock_remappings
from ehas_graph.ros_domain import isolated_ros_env, realtime_transport

_STARTED = []


def write_params_file(path, params, node_name='/**'):
    """Write a ROS 2 parameter file that ``--params-file`` loads.

    Parameters
    ----------
    path : str or Path
        File to write.
    params : mapping
        Parameter name -> value (bool, int, float, str or a list of one of these).
    node_name : str
        Node the parameters apply to (default the wildcard ``/**``).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    BringupError
        If a value is a non-finite float: the rcl YAML parser cannot read it back reliably.
    """
    for name, value in params.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise BringupError(f'parameter {name}={value!r} is not allowed in a parameter file: '
                             f'use a finite number')
    path = Path(path)
    path.write_text(parameter_files.dump(node_name, params))
    return path


class NodeProcess:
    """A ROS node running in a child process, stopped by its PID.

    Parameters
    ----------
    popen : subprocess.Popen
        The child process.
    log_path : Path
        File receiving the child's stdout and stderr.
    description : str
        Human-readable name used in error messages.
    """

    def __init__(self, popen, log_path, description):
        self.popen = popen
        self.log_path = Path(log_path)
        self.description = description

    @property
    def pid(self):
        """int: the child's process id."""
        return self.popen.pid

    def is_running(self):
        """Return True while the child has not exited."""
        return self.popen.poll() is None

    def read_log(self):
        """Return the child's output so far (stdout and stderr interleaved)."""
        try:
            return self.log_path.read_text(errors='replace')
        except FileNotFoundError:
            return ''

    def send_signal(self, signum):
        """Send ``signum`` to the child by PID if it is still running."""
        if self.is_running():
            os.kill(self.pid, signum)

    def stop(self, timeout=10.0):
        """Stop the child: SIGINT (ROS shutdown path), then SIGKILL after ``timeout`` seconds.

        Parameters
        ----------
        timeout : float
            Seconds to wait for a clean exit after SIGINT, s.

        Returns
        -------
        int
            The child's exit code (negative: killed by that signal).
        """
        if self.is_running():
            self.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        if self in _STARTED:
            _STARTED.remove(self)
        return self.popen.returncode

    def __repr__(self):
        state = 'running' if self.is_running() else f'exited {self.popen.returncode}'
        return f'<NodeProcess {self.description} pid={self.pid} {state} log={self.log_path}>'


def start_process(argv, log_path, env=None, description=None):
    """Start ``argv`` as a child process with output to ``log_path``.

    Parameters
    ----------
    argv : list of str
        Command line.
    log_path : str or Path
        File for the child's stdout and stderr (created, parents too).
    env : mapping, optional
        Environment (default: :func:`isolated_ros_env` of the current environment).
    description : str, optional
        Name for messages (default ``argv[-1]``).

    Returns
    -------
    NodeProcess
    """
    log_path = Path(log_path)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    env = isolated_ros_env() if env is None else dict(env)
    with open(log_path, 'wb') as log:
        # A new session: a Ctrl-C in the terminal reaches only the parent, which then stops its
        # children in order (the controller must see SIGINT itself to publish its 0 V).
        popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env,
                                 stdin=subprocess.DEVNULL, start_new_session=True)
    proc = NodeProcess(popen, log_path, description or ' '.join(argv[-1:]))
    _STARTED.append(proc)
    return proc


def pid_running(pid):
    """True if process ``pid`` exists and is not a zombie (a zombie runs nothing any more).

    For processes this one did not start itself (a script's nodes): :class:`NodeProcess`
    answers for its own.
    """
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f'/proc/{pid}/stat') as stat:
            return stat.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def lockstep_cpu():
    """CPU for a sim-mode graph's plant and controller with ``pin_cpu='auto'``, or None.

    The lockstep is a strict alternation of the two processes, so they never need two CPUs;
    the highest CPU this process may use is taken (the load profile and any recorder keep the
    others); with a single allowed CPU there is nothing to choose. With the events executor the
    pair is faster unpinned (docs/performance-log.md), so nothing pins by default.

    Returns
    -------
    int or None
    """
    allowed = os.sched_getaffinity(0)
    return max(allowed) if len(allowed) > 1 else None


def start_node(module, params=None, namespace='', log_path=None, env=None, node_name=None,
               params_files=(), ros_args=(), cpu=None, arguments=()):
    """Start ``python -m module --ros-args ...`` in a child process.

    Parameters
    ----------
    module : str
        Module with a ``main()`` run as ``__main__`` (e.g. ``ehas_plant.plant_node``).
    params : mapping, optional
        Parameter overrides, written to a parameter file next to the log and passed with
        ``--params-file`` after ``params_files`` (so they win).
    namespace : str
        Node namespace (``''`` for the root, e.g. ``'copy1'`` or ``'/copy1'``).
    log_path : str or Path, optional
        File for the output (default: a new file in the system temporary directory).
    env : mapping, optional
        Environment (default :func:`isolated_ros_env`; pass the same one to every node of a
        graph, they must share the domain id).
    node_name : str, optional
        Remap the node name (``__node:=``).
    params_files : sequence of str or Path
        Parameter files loaded first (e.g. :func:`config_file`).
    ros_args : sequence of str
        Further arguments after ``--ros-args``.
    cpu : int, optional
        Run the process (every thread it starts) on this CPU only (``taskset -c``).
    arguments : sequence of str
        Program arguments before ``--ros-args``.

    Returns
    -------
    NodeProcess
    """
    if log_path is None:
        fd, log_path = tempfile.mkstemp(prefix=module.rsplit('.', 1)[-1] + '-', suffix='.log')
        os.close(fd)
    log_path = Path(log_path)
    # taskset execs the interpreter, so the PID stays the node's.
    argv = [] if cpu is None else ['taskset', '-c', str(int(cpu))]
    argv += [sys.executable, '-m', module, *arguments, '--ros-args']
    if namespace:
        argv += ['-r', '__ns:=' + ('' if namespace.startswith('/') else '/') + namespace]
    if node_name:
        argv += ['-r', '__node:=' + node_name]
    for path in params_files:
        argv += ['--params-file', str(path)]
    if params:
        params_path = log_path.with_suffix('.params.yaml')
        log_path.parent.mkdir(parents=True, exist_ok=True)
        write_params_file(params_path, params)
        argv += ['--params-file', str(params_path)]
    argv += list(ros_args)
    description = f'{module} (namespace {namespace!r})' if namespace else module
    return start_process(argv, log_path, env=env, description=description)


@dataclasses.dataclass(frozen=True)
class GraphNode:
    """One node of a graph copy: where it lives and how it starts."""

    #: Node name (ehas_graph.contract).
    name: str
    #: ament package, console entry point (``ros2 run`` / launch_ros) and module (``python -m``).
    package: str
    executable: str
    module: str
    #: ``config/<config>.yaml`` of the package: the node's parameter file.
    config: str
    #: One of the lockstep pair (plant, controller): pinned to one CPU together in sim mode, or
    #: composed in one :data:`LOCKSTEP_PAIR` process.
    lockstep: bool

    @property
    def pair_option(self):
        """The :data:`LOCKSTEP_PAIR` program option that takes this node's parameter files."""
        return f"--{self.name.replace('_', '-')}-params-file"


#: The three nodes of a graph copy, in start order (the plant last: its first state waits for
#: the other two).
GRAPH_NODES = (
    GraphNode(contract.CONTROLLER, 'ehas_fuzzy_controller', 'fuzzy_controller_node',
              'ehas_fuzzy_controller.controller_node', 'fuzzy_controller_node', True),
    GraphNode(contract.LOAD_PROFILE, 'ehas_load_profile', 'load_profile_node',
              'ehas_load_profile.load_profile_node', 'load_profile_node', False),
    GraphNode(contract.PLANT, 'ehas_plant', 'plant_node', 'ehas_plant.plant_node', 'plant_node',
              True),
)
#: The sim graph's fast path: plant and controller composed in one process (sim mode only,
#: :mod:`ehas_bringup.lockstep_pair`), as (package, console entry point, module).
LOCKSTEP_PAIR = ('ehas_bringup', 'lockstep_pair', 'ehas_bringup.lockstep_pair')


def graph_nodes(with_plant=True):
    """:data:`GRAPH_NODES`, without the plant when a driver takes its place (docs/driver.md)."""
    return GRAPH_NODES if with_plant else tuple(
        node for node in GRAPH_NODES if node.package != 'ehas_plant')


def lockstep_pair_arguments(params_files):
    """Program arguments of the :data:`LOCKSTEP_PAIR`: ``params_files`` maps each lockstep
    :class:`GraphNode` to its parameter files (config file first, later files win)."""
    return [argument for node, paths in params_files.items() for path in paths
            for argument in (node.pair_option, str(path))]


def node_parameters(node, time_mode):
    """Parameters every graph node gets besides its config file: the time mode and sim time.

    The plant is the clock in sim mode; the other two follow it only in sim mode.
    """
    return {'time_mode': time_mode,
            'use_sim_time': time_mode == 'sim' and node.package != 'ehas_plant'}


def check_time_mode(time_mode, with_plant=True, composed=False):
    """Raise BringupError unless ``time_mode`` is allowed (without the plant: realtime only; the
    composed lockstep pair: sim only)."""
    if time_mode not in TIME_MODES:
        raise BringupError(f'time_mode={time_mode!r} is not allowed: use one of {list(TIME_MODES)}')
    if not with_plant and time_mode != 'realtime':
        raise BringupError('a graph without the plant needs time_mode realtime (a driver runs on '
                         'the wall clock)')
    if composed and time_mode != 'sim':
        raise BringupError('the composed lockstep pair needs time_mode sim (in realtime mode the '
                         'controller runs in its own process)')


def config_file(package, stem):
    """Return the path of ``<package>/config/<stem>.yaml``.

    The source tree's copy is preferred (an editable install, scripts/setup.sh, so an edited
    config applies without reinstalling); otherwise the installed ``share/<package>/config``
    (a colcon or pip install).

    Raises
    ------
    BringupError
        If neither exists.
    """
    module = importlib.import_module(package)
    source = Path(module.__file__).resolve().parent.parent / 'config' / f'{stem}.yaml'
    if source.is_file():
        return source
    try:
        installed = Path(get_package_share_directory(package)) / 'config' / f'{stem}.yaml'
    except PackageNotFoundError:
        installed = None
    if installed is not None and installed.is_file():
        return installed
    raise BringupError(f'config file {stem}.yaml of {package} not found in the source tree '
                     f'({source.parent}) nor in its installed share directory: install the '
                     f'packages (scripts/setup.sh or colcon build)')


def start_graph(log_dir, namespace='', env=None, time_mode='sim', controller=None,
                load_profile=None, plant=None, pin_cpu=None, with_plant=True, composed=False):
    """Start controller, load profile and plant with their config files (plus overrides).

    Parameters
    ----------
    log_dir : str or Path
        Folder for the logs (``<node>.log``) and override parameter files.
    namespace : str
        Namespace of this graph copy; a non-empty one also moves ``/clock`` to
        ``/<namespace>/clock`` (:func:`ehas_graph.contract.clock_remappings`).
    env : mapping, optional
        Environment shared by the nodes (default :func:`isolated_ros_env`); in realtime mode
        with :func:`ehas_graph.ros_domain.realtime_transport` added (no shared memory).
    time_mode : str
        ``'sim'`` or ``'realtime'``, given to all three nodes.
    controller, load_profile, plant : mapping, optional
        Parameter overrides per node.
    pin_cpu : 'auto', int or None
        CPU for the plant and the controller; None (default) pins nothing: on the events
        executor the lockstep is faster with both nodes free to use every CPU
        (docs/performance-log.md). ``'auto'`` is :func:`lockstep_cpu` in sim mode.
    with_plant : bool
        False: start only the controller and the load profile, for a driver (realtime only).
    composed : bool
        True: the controller and the plant run in one :data:`LOCKSTEP_PAIR` process, the sim
        graph's fast path (sim mode only); its log is ``lockstep_pair.log``.

    Returns
    -------
    list of NodeProcess
        In start order (controller, load profile[, plant]; composed: load profile, lockstep
        pair); stop them in reverse.
    """
    check_time_mode(time_mode, with_plant, composed)
    if pin_cpu == 'auto':
        pin_cpu = lockstep_cpu() if time_mode == 'sim' else None
    elif pin_cpu is not None and (isinstance(pin_cpu, bool) or not isinstance(pin_cpu, int)
                                  or pin_cpu not in os.sched_getaffinity(0)):
        raise BringupError(f'pin_cpu={pin_cpu!r} is not allowed: use \'auto\', None or one of '
                         f'the CPUs this process may use {sorted(os.sched_getaffinity(0))}')
    env = isolated_ros_env() if env is None else env
    if time_mode == 'realtime':
        env = dict(env, **realtime_transport(env))
    log_dir = Path(log_dir)
    overrides = {'ehas_fuzzy_controller': controller, 'ehas_load_profile': load_profile,
                 'ehas_plant': plant}
    remap = [arg for old, new in clock_remappings(namespace) for arg in ('-r', f'{old}:={new}')]
    procs = []
    pair_files = {}
    try:
        for node in graph_nodes(with_plant):
            params = dict(node_parameters(node, time_mode), **(overrides[node.package] or {}))
            if composed and node.lockstep:
                log_dir.mkdir(parents=True, exist_ok=True)
                pair_files[node] = [config_file(node.package, node.config), write_params_file(
                    log_dir / f'{node.config}.params.yaml', params)]
                continue
            procs.append(start_node(node.module, params, namespace, log_dir / f'{node.config}.log',
                                    env, params_files=[config_file(node.package, node.config)],
                                    ros_args=remap, cpu=pin_cpu if node.lockstep else None))
        if composed:
            procs.append(start_node(LOCKSTEP_PAIR[2], None, namespace,
                                    log_dir / f'{LOCKSTEP_PAIR[1]}.log', env, ros_args=remap,
                                    cpu=pin_cpu, arguments=lockstep_pair_arguments(pair_files)))
    except BaseException:
        stop_all(reversed(procs))
        raise
    return procs


def stop_all(processes, timeout=10.0):
    """Stop ``processes`` in order (by PID) and return their exit codes."""
    return [proc.stop(timeout) for proc in processes]


def _stop_leftovers():
    # Last line of defence when a test or script dies without its cleanup: never leave a node.
    for proc in list(_STARTED):
        proc.stop(timeout=3.0)


atexit.register(_stop_leftovers)


def wait_until(predicate, timeout, what, poll=0.05, processes=()):
    """Poll ``predicate()`` until true; raise naming ``what`` on timeout.

    Parameters
    ----------
    predicate : callable
        Returns a truthy value when the condition holds.
    timeout : float
        Seconds to wait, s.
    what : str
        What is awaited (for the error message).
    poll : float
        Seconds between polls, s.
    processes : sequence of NodeProcess
        Processes that must stay alive while waiting; one that exits aborts the wait with its log.

    Returns
    -------
    object
        The first truthy value of ``predicate()``.

    Raises
    ------
    BringupError
        On timeout, or if one of ``processes`` exited.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        for proc in processes:
            if not proc.is_running():
                raise BringupError(f'{proc.description} exited with code {proc.popen.returncode} '
                                 f'while waiting for {what}; its log {proc.log_path}:\n'
                                 f'{proc.read_log()[-4000:]}')
        if time.monotonic() > deadline:
            raise BringupError(f'timed out after {timeout} s waiting for {what}')
        time.sleep(poll)
