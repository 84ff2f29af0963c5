"""run_node: the ``main()`` of every graph node, with one shutdown path."""
import gc
import signal
import sys


def _raise_keyboard_interrupt(signum, frame):
    raise KeyboardInterrupt


def run_node(name, make_node, spin, errors, on_shutdown=None, args=None):
    """Run one node in its own executor until SIGINT/SIGTERM (the ``main()`` of every node).

    rclpy's own signal handlers would shut the context down at once, before the node could
    publish its last message (the controller's 0 V, the plant's ``aborted``), so SIGINT and
    SIGTERM raise KeyboardInterrupt instead and ``on_shutdown`` runs while the context is still
    valid.

    Parameters
    ----------
    name : str
        Prefix of the error printed on stderr.
    make_node : callable
        Returns the node (called after ``rclpy.init``).
    spin : callable
        ``spin(node, executor)``: runs until interrupted.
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
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
    node = None
    status = 0
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # Full collections scan every object numba, numpy and rclpy created at start-up (tens of
        # milliseconds each, a stalled control period); frozen objects are never scanned again.
        gc.collect()
        gc.freeze()
        spin(node, executor)
    except KeyboardInterrupt:
        pass
    except (*errors, ParameterException) as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        status = 1
    finally:
        if node is not None:
            try:
                if on_shutdown is not None:
                    on_shutdown(node)
            finally:
                node.destroy_node()
        rclpy.try_shutdown()
    return status
