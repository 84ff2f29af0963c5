"""Parameters of one graph node through rclpy's AsyncParameterClient (the standard services)."""
import time

from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from ehas_pso_tuner.errors import GraphError


#: Wait for the first answer before the request is sent again (s). A node on this machine class
#: answers within milliseconds; a lost request (5 of 26 first arm requests to a controller a
#: second old, in two runs of 2026-12-22) cost a whole second at the former 1 s.
FIRST_RESEND_S = 0.25


def answer(executor, send, timeout):
    """The response to an idempotent parameter request, or None if none came within ``timeout``.

    A request sent right after discovery can be lost: the server may not have matched the
    client's request writer or response reader yet, and the request or the answer is dropped.
    The parameter services are idempotent, so the request is sent again with a growing wait
    (:data:`FIRST_RESEND_S`, then twice each time) until the timeout is used up.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Spins the node of the client while the answer is awaited.
    send : callable
        Sends the request; returns its future (an ``AsyncParameterClient`` method).
    timeout : float
        Longest wait for an answer, s.
    """
    deadline = time.monotonic() + timeout
    wait = FIRST_RESEND_S
    while True:
        future = send()
        executor.spin_until_future_complete(
            future, timeout_sec=max(min(wait, deadline - time.monotonic()), 0.0))
        if future.done():
            return future.result()
        future.cancel()
        if time.monotonic() >= deadline:
            return None
        wait *= 2.0


class ParameterRefused(GraphError):
    """A graph node refused a SetParameters request (nothing changed); the message has why."""


class NodeParameters:
    """Get and set the parameters of one remote node, waiting at most ``timeout`` for each.

    Parameters
    ----------
    node : rclpy.node.Node
        Local node that owns the service clients.
    remote_node : str
        Full name of the remote node (``/<namespace>/<name>``).
    timeout : float
        Seconds to wait for the services and for each answer, s.
    executor : rclpy.executors.Executor
        Executor that spins ``node`` while an answer is awaited.

    rclpy's AsyncParameterClient has no way to destroy its service clients: they live as long
    as ``node``.
    """

    def __init__(self, node, remote_node, timeout, executor):
        self.remote_node = remote_node
        self.timeout = timeout
        self._executor = executor
        self._client = AsyncParameterClient(node, remote_node)

    def _answer(self, send, what):
        response = answer(self._executor, send, self.timeout)
        if response is None:
            raise GraphError(f'{self.remote_node} did not answer {what} within '
                             f'{self.timeout:g} s')
        return response

    def _ready(self):
        if not self._client.wait_for_services(timeout_sec=self.timeout):
            raise GraphError(f'the parameter services of {self.remote_node} are not available '
                             f'after {self.timeout:g} s: is the node running on this '
                             f'ROS_DOMAIN_ID?')

    def get(self, names):
        """``{name: value}`` of the parameters ``names``.

        Raises
        ------
        GraphError
            If the node does not answer or a parameter is not declared.
        """
        self._ready()
        names = list(names)
        values = self._answer(lambda: self._client.get_parameters(names), f'get {names}').values
        result = {}
        for name, value in zip(names, values):
            if value.type == ParameterType.PARAMETER_NOT_SET:
                raise GraphError(f'parameter {name!r} is not declared on {self.remote_node}')
            result[name] = parameter_value_to_python(value)
        return result

    def set_atomically(self, values):
        """Set ``values`` (name -> value) all or none; an int for a double is sent as a double.

        Raises
        ------
        ParameterRefused
            With the node's reason when it refuses the change (nothing changed then).
        GraphError
            If it does not answer.
        """
        self._ready()
        integers = [name for name, value in values.items()
                    if isinstance(value, int) and not isinstance(value, bool)]
        if integers:
            types = self._answer(lambda: self._client.get_parameter_types(integers),
                                 f'the types of {integers}').types
            doubles = {name for name, kind in zip(integers, types)
                       if kind == ParameterType.PARAMETER_DOUBLE}
            values = {name: float(value) if name in doubles else value
                      for name, value in values.items()}
        parameters = [Parameter(name, value=value) for name, value in values.items()]
        result = self._answer(lambda: self._client.set_parameters_atomically(parameters),
                              f'set {sorted(values)}').result
        if not result.successful:
            raise ParameterRefused(f'{self.remote_node} refused {values}: {result.reason}')
