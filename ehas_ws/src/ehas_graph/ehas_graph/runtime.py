"""The executor of the graph nodes and run_node, the ``main()`` of every node (one shutdown path)."""
import gc
import signal
import sys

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
        Exit status: 0, or 1 after a configuration error.
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.signals import SignalHandlerOptions
    stop_requests = []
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
