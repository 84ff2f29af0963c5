"""The executor of the graph nodes and run_node, every node's ``main()`` (one shutdown path)."""
import gc
import os
import signal
import sys

import yaml

#: Longest executor wait (s): bounds how late SIGINT/SIGTERM is seen while nothing arrives.
SIGNAL_CHECK_INTERVAL = 0.1


def make_executor(context=None):
    """rclpy's events executor for ``context`` (default: the global one).

    The executor dispatches from C++: a lockstep message or a 1 kHz timer costs a few
    microseconds of executor time instead of the few hundred of
    ``rclpy.executors.SingleThreadedExecutor``, whose every pass rebuilds a wait set in Python
    (benchmark ``graph_lockstep``). ``spin_once`` runs every callback that is ready.
    """
    from rclpy.experimental.events_executor import EventsExecutor
    return EventsExecutor(context=context)


def params_file_error(args):
    """Why a ``--params-file`` of ``args`` cannot be loaded, or None if every one can.

    rcl refuses such a file inside ``rclpy.init`` with an ``RCLError`` traceback and log lines
    that name neither the problem nor what is allowed; this check comes first.

    Parameters
    ----------
    args : list of str
        Command line (``sys.argv``).

    Returns
    -------
    str or None
        One-line message naming the file, what is wrong and what is allowed.
    """
    for flag, path in zip(args, args[1:]):
        if flag != '--params-file':
            continue
        allowed = 'use a YAML file "<node>: {ros__parameters: {name: value}}"'
        if not os.path.isfile(path):
            problem = 'does not exist' if not os.path.exists(path) else 'is not a regular file'
            return f'--params-file {path!r} {problem}: {allowed}'
        try:
            with open(path, encoding='utf-8') as stream:
                document = yaml.safe_load(stream)
        except OSError as error:
            return f'--params-file {path!r} cannot be read: {error.strerror}'
        except UnicodeDecodeError:
            return f'--params-file {path!r} is not UTF-8 text: {allowed}'
        except yaml.YAMLError as error:
            detail = ' '.join(str(error).split())
            return f'--params-file {path!r} is not valid YAML ({detail}): {allowed}'
        if not isinstance(document, dict):
            return f'--params-file {path!r} holds a {type(document).__name__}: {allowed}'
    return None


def run_node(name, make_node, errors, on_shutdown=None, args=None):
    """Run one node on its own :func:`make_executor` until SIGINT/SIGTERM.

    rclpy's own signal handlers would shut the context down at once, before the node could
    publish its last message (the controller's 0 V, the plant's ``aborted``), so SIGINT and
    SIGTERM only ask the loop to stop: the callback that runs meanwhile finishes (an exception
    raised inside it would stop it halfway), and ``on_shutdown`` runs while the context is still
    valid. A stop is seen at most :data:`SIGNAL_CHECK_INTERVAL` later.

    Parameters
    ----------
    name : str
        Prefix of the error printed on stderr.
    make_node : callable
        Returns the node (called after ``rclpy.init``).
    errors : tuple of type
        Configuration errors of the package: printed on stderr, exit status 1 (rclpy's
        ParameterException is always included).
    on_shutdown : callable or None
        ``on_shutdown(node)`` before the node is destroyed.
    args : list of str or None
        Command line for ``rclpy.init``.

    Returns
    -------
    int
        Exit status: 0, or 1 after a configuration error (also a ``--params-file`` that is
        missing, not a regular file, not UTF-8 or not a YAML mapping: one line on stderr).
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.signals import SignalHandlerOptions
    stop_requests = []
    problem = params_file_error(sys.argv if args is None else args)
    if problem is not None:
        print(f'{name}: {problem}', file=sys.stderr)
        return 1
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda number, frame: stop_requests.append(number))
    node = executor = None
    status = 0
    try:
        node = make_node()
        executor = make_executor()
        executor.add_node(node)
        # Full collections scan every object numba, numpy and rclpy created at start-up (tens of
        # milliseconds each, a stalled control period); frozen objects are never scanned again.
        gc.collect()
        gc.freeze()
        while executor.context.ok() and not stop_requests:
            executor.spin_once(timeout_sec=SIGNAL_CHECK_INTERVAL)
    except (*errors, ParameterException) as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        status = 1
    finally:
        if node is not None:
            try:
                if on_shutdown is not None:
                    on_shutdown(node)
            finally:
                if executor is not None:
                    executor.remove_node(node)
                node.destroy_node()
        rclpy.try_shutdown()
    return status
