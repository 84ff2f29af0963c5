"""The executor of the graph nodes, run_node (every node's ``main()``) and run_nodes (several in
one process), the one signal helper and realtime scheduling; the command-line checks they run
first are in :mod:`ehas_graph.node_arguments`."""
import contextlib
import ctypes
import dataclasses
import gc
import os
import re
import signal
import sys
import tempfile

from ehas_graph.node_arguments import PARAMS_FILE_FORM, params_file_error, \
    undeclared_parameters_error
from ehas_graph.node_help import help_requested, print_help
from ehas_graph.parameters import FieldSpec, declare

#: Longest executor wait (s): bounds how late SIGINT/SIGTERM is seen while nothing arrives.
#: The controller's final 0 V must follow a stop within 0.1 s (docs/driver.md); with 0.1 s
#: slices the measured latency reached 97 ms. A return to Python every 50 ms costs nothing
#: measurable next to the thousands of events per second a slice dispatches.
SIGNAL_CHECK_INTERVAL = 0.05


def make_executor(context=None):
    """rclpy's events executor for ``context`` (default: the global one).

    The executor dispatches from C++: a lockstep message or a 1 kHz timer costs a few
    microseconds of executor time instead of the few hundred of
    ``rclpy.executors.SingleThreadedExecutor``, whose every pass rebuilds a wait set in Python
    (benchmark ``graph_lockstep``). Nodes run it with :func:`spin_slice`.
    """
    from rclpy.experimental.events_executor import EventsExecutor
    return EventsExecutor(context=context)


def spin_slice(executor, seconds):
    """Dispatch every event of ``executor`` (a :func:`make_executor`) for ``seconds`` (s).

    The node runtime's fast path. ``spin_once`` returns to Python after each event, and a
    lockstep step is several events per node (state or command, reference or load, /clock);
    the events executor's ``spin_until_future_complete`` on a future that nobody completes runs
    them all in C++ until the time is up: 30-50 us less CPU per step in the plant and the
    controller each; ``lockstep_realtime_factor`` 2.1x against 0.8x in the median of four
    interleaved pairs on a loaded machine (benchmark ``graph_lockstep``,
    docs/performance-log.md).
    """
    from rclpy.task import Future
    executor.spin_until_future_complete(Future(), timeout_sec=seconds)


@contextlib.contextmanager
def stop_signals(on_signal=None, ignore_after_signal=False):
    """Handle SIGINT and SIGTERM alike while the block runs; put the previous handlers back after
    (with ``ignore_after_signal``, once a signal came: ignore both from then on).

    Every program of the project that starts or talks to a graph stops on either signal the same
    way. Without ``on_signal`` a signal raises ``KeyboardInterrupt(signum)`` in the main thread,
    so the program's own cleanup runs (stop node processes by PID, keep the checkpoint).
    rclpy's C++ code turns a KeyboardInterrupt raised while it calls back into Python (e.g.
    deserialising a message) into pybind11's RuntimeError: an exception that leaves the block
    after a signal is raised as that ``KeyboardInterrupt`` instead. With ``on_signal``,
    ``on_signal(signum)`` is called and nothing is raised (a loop that checks a flag stops
    itself, e.g. after finishing the callback that runs).

    Parameters
    ----------
    on_signal : callable or None
        ``on_signal(signum)`` instead of raising.
    ignore_after_signal : bool
        For a process that ends on the signal (a node's main): a repeated signal during its
        teardown after the block is ignored, not raised into whatever runs then.

    Yields
    ------
    list of int
        The signals received so far.
    """
    received = []

    def handler(signum, frame):
        received.append(signum)
        if on_signal is None:
            raise KeyboardInterrupt(signum)
        on_signal(signum)

    previous = {signum: signal.signal(signum, handler)
                for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield received
    except KeyboardInterrupt:
        raise
    except Exception:
        if received and on_signal is None:
            raise KeyboardInterrupt(received[0]) from None
        raise
    finally:
        for signum, earlier in previous.items():
            signal.signal(signum, signal.SIG_IGN if received and ignore_after_signal
                          else earlier)


#: mlockall flags (sys/mman.h): lock what is mapped now and what will be.
_MCL_CURRENT, _MCL_FUTURE = 1, 2
#: How to grant what realtime_scheduling asks for, for its messages.
_GRANT = ('run as root, give the interpreter CAP_SYS_NICE (and CAP_IPC_LOCK) with setcap, or set '
          'rtprio/memlock in /etc/security/limits.conf (containers: --cap-add SYS_NICE '
          '--ulimit rtprio=99 --ulimit memlock=-1)')


#: Process settings of a realtime loop (read-only: they apply at start-up), shared by the nodes
#: that run a 1 kHz loop in realtime mode (controller, plant, reference driver).
SCHEDULING_PARAMETERS = (
    FieldSpec('realtime_priority', 'realtime mode: SCHED_FIFO priority of the process (1..99) '
              'where permitted, else normal scheduling with one warning; 0: normal '
              'scheduling (docs/interfaces.md, "Realtime mode timers")',
              '', 0, 99, read_only=True),
    FieldSpec('lock_memory', 'realtime mode: lock the process memory, current and future '
              '(mlockall) where permitted', read_only=True),
)
#: SCHED_FIFO by default: it keeps the loop's timing on a loaded machine, where at normal
#: priority two CPU burners cost the controller a p99 interval jitter of 3.1 ms and 10.8 % of its
#: periods (issue 21). The graph client that stopped getting answers from the realtime nodes at
#: SCHED_FIFO had itself to blame: it left its recorder untaken between episodes
#: (ehas_pso_tuner.graph.client; docs/performance-log.md, 2026-12-22). Memory locking stays
#: opt-in: with ``MCL_FUTURE`` every later allocation of the process is faulted in and locked at
#: once, a cost not measured here against its gain. Sim mode never applies either.
DEFAULT_SCHEDULING = {'realtime_priority': 50, 'lock_memory': False}


def declare_scheduling(node, defaults=DEFAULT_SCHEDULING):
    """Declare :data:`SCHEDULING_PARAMETERS` on ``node`` with ``defaults``; return
    ``{name: value}``."""
    return declare(node, SCHEDULING_PARAMETERS, defaults)


def apply_scheduling(node, scheduling):
    """:func:`realtime_scheduling` with the values of :func:`declare_scheduling`, logged.

    What is not permitted is one warning line (how to grant it; the node runs without it), and
    the policy the process got is one info line.

    Returns
    -------
    str
        The policy the process runs on, e.g. ``'SCHED_FIFO 50, memory locked'`` or
        ``'SCHED_OTHER, memory not locked'`` (for ``/diagnostics``).
    """
    problems = realtime_scheduling(scheduling['realtime_priority'], scheduling['lock_memory'])
    if problems:
        node.get_logger().warning(f'{"; ".join(problems)}: {_GRANT}; running without it')
    policy = scheduling_policy()
    node.get_logger().info(f'scheduling: {policy}')
    return policy


def scheduling_policy():
    """The calling thread's scheduling policy and whether memory is locked, as one phrase.

    Returns
    -------
    str
        ``'SCHED_FIFO <priority>'`` (or the policy's name) and ``'memory locked'`` or
        ``'memory not locked'`` (from ``VmLck`` in ``/proc/self/status``).
    """
    policy = os.sched_getscheduler(0)
    names = {os.SCHED_OTHER: 'SCHED_OTHER', os.SCHED_FIFO: 'SCHED_FIFO', os.SCHED_RR: 'SCHED_RR',
             os.SCHED_BATCH: 'SCHED_BATCH', os.SCHED_IDLE: 'SCHED_IDLE'}
    text = names.get(policy, f'policy {policy}')
    if policy in (os.SCHED_FIFO, os.SCHED_RR):
        text += f' {os.sched_getparam(0).sched_priority}'
    locked = False
    with contextlib.suppress(OSError):
        with open('/proc/self/status', encoding='ascii') as status:
            for line in status:
                if line.startswith('VmLck:'):
                    locked = int(line.split()[1]) > 0
    return f'{text}, memory {"locked" if locked else "not locked"}'


def realtime_scheduling(priority, lock_memory):
    """Run this process's threads on ``SCHED_FIFO`` and lock its memory, where permitted.

    Call it from the main thread before the executor exists: the threads made later (the
    executor's timer threads) inherit the main thread's policy; the threads that exist already
    (Fast DDS's receive, event and discovery threads) are switched one by one. The loop's
    publish and its receive path take Fast DDS locks that those threads hold too (the
    participant's send lock, each writer's and reader's). With those threads left at normal
    priority, where another process can preempt one that holds such a lock, the loop missed
    3.8-8.6 % of its periods against 1.4-5.6 % with every thread on SCHED_FIFO, in four
    interleaved pairs with two CPU burners (docs/performance-log.md, 2026-12-22). A 1 kHz
    loop under SCHED_FIFO runs before every normal process on its CPU, so a loaded machine no
    longer delays it (the kernel's realtime throttling still leaves 5 % of each CPU to normal
    processes); ``mlockall`` keeps its pages in memory, so no period waits for a page fault.

    Parameters
    ----------
    priority : int
        SCHED_FIFO priority 1..99; 0 leaves the scheduling as it is.
    lock_memory : bool
        Lock current and future memory (``mlockall``).

    Returns
    -------
    list of str
        What was not permitted and why (:func:`apply_scheduling` adds how to grant it); empty when
        everything took effect. The process then simply runs at normal priority (no error).
    """
    problems = []
    if priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            for task in os.listdir('/proc/self/task'):
                try:
                    os.sched_setscheduler(int(task), os.SCHED_FIFO, os.sched_param(priority))
                except ProcessLookupError:
                    pass   # the thread ended meanwhile
        except OSError as exc:
            problems.append(f'SCHED_FIFO priority {priority} is not permitted ({exc.strerror})')
    if lock_memory:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            problems.append(f'mlockall is not permitted ({os.strerror(ctypes.get_errno())})')
    return problems


def _init_quietly(rclpy, args):
    """``rclpy.init`` with rcl's own log of a refusal held back (it is reported in one line).

    rcl logs "Failed to parse global arguments" on stderr before it raises; on success whatever
    was held back is written to stderr after all.
    """
    from rclpy.signals import SignalHandlerOptions
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        held.seek(0)
        sys.stderr.buffer.write(held.read())
        sys.stderr.flush()


def _init_error(error):
    # rcl's message ends in source locations (", at /project/src/parse.c:806") a user cannot use.
    text = re.sub(r'(, at \S+:\d+)+$', '', ' '.join(str(error).split()))
    text = text.removeprefix('failed to initialize rcl: ')
    refused_file = re.fullmatch(r"Couldn't parse params file: '--params-file (.*)'\. Error: (.*)",
                                text)
    if refused_file:
        path, detail = refused_file.groups()
        return f'--params-file {path!r} is refused by rcl ({detail}): {PARAMS_FILE_FORM}'
    return f'ROS arguments refused: {text}'


@dataclasses.dataclass(frozen=True)
class HostedNode:
    """One node of a process run by :func:`run_nodes`.

    Attributes
    ----------
    make_node : callable
        Returns the node (called after ``rclpy.init``).
    on_shutdown : callable or None
        ``on_shutdown(node)``: the node's last words (see :func:`run_node`).
    args : list of str or None
        The node's own ROS arguments (its ``cli_args``: parameter files and ``-p`` rules), checked
        like a command line; None: the process's command line is the node's.
    """

    make_node: object
    on_shutdown: object = None
    args: list = None


def run_node(name, make_node, errors, on_shutdown=None, args=None, usage=None):
    """Run one node on its own :func:`make_executor` until SIGINT/SIGTERM.

    rclpy's own signal handlers would shut the context down at once, before the node could
    publish its last message (the controller's 0 V, the plant's ``aborted``), so SIGINT and
    SIGTERM only ask the loop to stop: the callback that runs meanwhile finishes (an exception
    raised inside it would stop it halfway), and ``on_shutdown`` runs while the context is still
    valid. The executor runs in slices of :data:`SIGNAL_CHECK_INTERVAL` (:func:`spin_slice`),
    so a stop is seen at most that much later.

    Parameters
    ----------
    name : str
        Prefix of the error printed on stderr.
    make_node : callable
        Returns the node (called after ``rclpy.init``). A node's ``ready_message`` attribute
        (str), if it has one, is logged once its command line is checked, so a node refused at
        start never logs that it is ready.
    errors : tuple of type
        Configuration errors of the package: printed on stderr, exit status 1 (rclpy's
        ParameterException is always included).
    on_shutdown : callable or None
        ``on_shutdown(node)``, once, while the context is valid: after SIGINT/SIGTERM (also
        one received during start-up), after an exception in a callback (which then
        propagates), or when code in the process shuts the context down.
    args : list of str or None
        Command line for ``rclpy.init``.
    usage : ehas_graph.node_help.NodeUsage or None
        What the node's ``--help`` says: with ``-h``/``--help`` among the program's arguments
        the usage and the parameters the node declares are printed instead of running it
        (:func:`ehas_graph.node_help.print_help`).

    Returns
    -------
    int
        Exit status: 0 (also after ``--help``), or 1 after a configuration error, one line on
        stderr (also a
        ``--params-file`` that is missing, not a regular file, not UTF-8, not a YAML mapping,
        refused by rcl, without a section for the node, with a name the node does not have or
        a value of the wrong type (in any of several files),
        and ROS arguments that rcl refuses).
    """
    if usage is not None and help_requested(sys.argv if args is None else args):
        return print_help(usage, make_node)
    return run_nodes(name, [HostedNode(make_node, on_shutdown)], errors, args)


def run_nodes(name, hosted, errors, args=None):
    """Run several nodes in one process on one :func:`make_executor`, as :func:`run_node` runs
    one (the composed lockstep pair, ``ehas_bringup.lockstep_pair``).

    The nodes are made in the order of ``hosted`` and say their last words in that order.

    Parameters
    ----------
    name : str
        Prefix of the error printed on stderr.
    hosted : sequence of HostedNode
        The nodes; each one's ``args`` are checked as :func:`run_node` checks the command line.
    errors : tuple of type
        Configuration errors (see :func:`run_node`).
    args : list of str or None
        Command line for ``rclpy.init`` (global ROS arguments: remappings, namespace).

    Returns
    -------
    int
        Exit status as :func:`run_node`.
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    argv = sys.argv if args is None else args
    node_args = [argv if each.args is None else each.args for each in hosted]
    for problem in map(params_file_error, [argv, *node_args]):
        if problem is not None:
            print(f'{name}: {problem}', file=sys.stderr)
            return 1
    # The loop checks the flag: the callback that runs when a signal comes finishes first. From
    # before rclpy.init: a signal during start-up also ends in on_shutdown, not a traceback.
    stop_requests = []
    # After a signal the process is ending on that request: a repeated one in its last
    # milliseconds (the terminal's SIGINT and ros2 launch's) must not raise a KeyboardInterrupt
    # into the interpreter's teardown.
    with stop_signals(on_signal=stop_requests.append, ignore_after_signal=True):
        try:
            _init_quietly(rclpy, args)
        except RuntimeError as error:
            print(f'{name}: {_init_error(error)}', file=sys.stderr)
            return 1
        nodes = []
        executor = None
        status = 0
        last_words = _LastWords()
        try:
            last_words.guard(rclpy.get_default_context())
            for each in hosted:
                nodes.append(each.make_node())
                last_words.add(nodes[-1], each.on_shutdown)
            for node, arguments in zip(nodes, node_args):
                problem = undeclared_parameters_error(node, arguments)
                if problem is not None:
                    print(f'{name}: {problem}', file=sys.stderr)
                    return 1
            # Only a node whose arguments all apply is ready: a refused one never says so.
            for node in nodes:
                if getattr(node, 'ready_message', None):
                    node.get_logger().info(node.ready_message)
            executor = make_executor()
            for node in nodes:
                executor.add_node(node)
            # Full collections scan every object numba, numpy and rclpy created at start-up (tens
            # of milliseconds each, a stalled control period); frozen objects are never scanned
            # again.
            gc.collect()
            gc.freeze()
            while executor.context.ok() and not stop_requests:
                spin_slice(executor, SIGNAL_CHECK_INTERVAL)
        except ExternalShutdownException:
            pass   # the context was shut down in this process: the nodes said their last words
        except RuntimeError:
            # rclpy's RCLError (a RuntimeError): a callback of the same slice, e.g. a timer,
            # published after code in this process shut the context down. That is the shutdown
            # (the nodes said their last words), not a fault of a node.
            if executor is None or executor.context.ok():
                raise
        except (*errors, ParameterException) as exc:
            print(f'{name}: {exc}', file=sys.stderr)
            status = 1
        finally:
            try:
                last_words()
            finally:
                for node in reversed(nodes):
                    if executor is not None:
                        executor.remove_node(node)
                    node.destroy_node()
                # Released here, under the stop handler: the events executor's destructor calls
                # back into Python, and a second SIGINT (a terminal's Ctrl-C reaches the whole
                # process group and ros2 launch sends its own) after the previous handler was
                # back raised KeyboardInterrupt inside it, which aborts the process (exit -6
                # under ros2 launch after the final 0 V; docs/performance-log.md).
                if executor is not None:
                    executor.shutdown()
                executor = None
                nodes.clear()
                rclpy.try_shutdown()
    return status


class _LastWords:
    """Runs each node's ``on_shutdown(node)`` once: at the end of run_nodes, or before the
    context shuts down.

    rclpy calls its own on-shutdown callbacks after the context is invalid, when nothing can be
    published any more; so the context's ``shutdown`` and ``try_shutdown`` are wrapped, and
    code in the process that shuts the context down (an embedding program, a callback calling
    ``rclpy.shutdown()``) lets the nodes say their last words (the controller's 0 V) first.
    """

    def __init__(self):
        self._pending = []

    def add(self, node, on_shutdown):
        """``on_shutdown(node)`` is among the last words (nothing if ``on_shutdown`` is None)."""
        if on_shutdown is not None:
            self._pending.append((node, on_shutdown))

    def __call__(self):
        pending, self._pending = self._pending, []
        failures = []
        for node, on_shutdown in pending:
            # A node whose last words fail must not keep the others from theirs.
            try:
                on_shutdown(node)
            except Exception as exc:
                failures.append(exc)
        if failures:
            raise failures[0]

    def guard(self, context):
        """Run first whenever ``context`` is shut down."""
        for method in ('shutdown', 'try_shutdown'):
            original = getattr(context, method)

            def wrapped(*args, original=original, **kwargs):
                try:
                    if context.ok():
                        self()
                finally:
                    original(*args, **kwargs)
            setattr(context, method, wrapped)
